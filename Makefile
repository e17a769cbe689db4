# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SPEC   ?= paper
# The uv that installs the lock: the one on PATH, else one pip installs into .tools/ (a small venv of its own).
UV_VERSION := 0.13.15
UV     ?= $(or $(shell command -v uv 2>/dev/null),.tools/bin/uv)
# make test: one pytest-xdist worker per core, a test file on one worker (its module fixtures built once;
# tests/conftest.py shares the session's builds between the workers).
TEST_WORKERS ?= auto
# Python keeps the modules it compiles (.pyc) in the venv and the source tree (git-ignored), even where the
# environment says not to (PYTHONDONTWRITEBYTECODE, set on some CI images): without them every command, test
# and worker process compiles numpy, pandas, scikit-learn, scipy and Prefect from source again, which was
# more than half of each command's CPU time (docs/operations.md#installing).
unexport PYTHONDONTWRITEBYTECODE

.PHONY: run test test-fast lock upgrade bench clean-data

# The venv is exactly uv.lock (every dependency's version, for Python 3.11 and newer), with rplan installed
# editable; `uv sync --locked` refuses a lock that no longer matches pyproject.toml (`make lock` then).
# Prefect's database is migrated when the Prefect engine first starts its server (pipeline/temp_server.py),
# not here. numba compiles the nearest-prototype and search kernels into its cache (rplan/lattice/__pycache__,
# rplan/lattice/search/__pycache__) here, the two side by side, so that the first build or test session does
# not compile them in every worker; a failure there only costs that time later.
$(STAMP): pyproject.toml uv.lock | $(UV)
	$(UV) sync -q --locked --extra dev --python $(PYTHON)
	-$(BIN)/python -c 'from rplan.lattice.nearest_kernel import warm; warm()' & \
	 $(BIN)/python -c 'from rplan.lattice.search import warm; warm()'; wait
	@touch $(STAMP)

.tools/bin/uv:
	$(PYTHON) -m venv .tools
	.tools/bin/python -m pip install -q --disable-pip-version-check uv==$(UV_VERSION)

## Re-resolve uv.lock after editing pyproject.toml (the other pins stay); `make upgrade`: every
## dependency to its newest version that pyproject.toml allows. Then `make test`.
lock: | $(UV)
	$(UV) lock

upgrade: | $(UV)
	$(UV) lock --upgrade

## Build the transitions, plan, validation and dashboard of the paper preset.
run: $(STAMP)
	$(BIN)/rplan build --spec $(SPEC)

## The whole test suite (what CI runs).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile -m "not slow"

## Benchmarks (quiet machine, ~15 min): every script adds its section to bench/results.json and
## bench/results.md (which the README quotes): the dataset stage and search peers, plan and policy,
## physics episodes per minute, a cold `make run` in a fresh clone with its warm re-run, and the reactive
## rung's decision latency and validation episodes per minute (on the paper plan `make run` left in data/),
## the dashboard page of that build drawn cold and warm, the commands a user types (--help, read-only commands, the
## dataset command beside the bare solve, a no-op build), the dataset stage's CPU step by step and its Parquet
## encoding before and now, and the growth stage's training episodes per minute,
## `rplan grow` rule by rule on the paper-size plan (~15 min more).
## 'make bench-growth' the 35 / 63 / 117-point growth table (~15 min more).
bench: $(STAMP)
	$(BIN)/python bench/bench_search.py --repeat 3 --command
	$(BIN)/python bench/bench_policy.py
	$(BIN)/python bench/bench_simulation.py
	$(BIN)/python bench/bench_make.py
	$(BIN)/python bench/bench_reactive.py
	$(BIN)/python bench/bench_dashboard.py
	$(BIN)/python bench/bench_cli.py
	$(BIN)/python bench/bench_stage_phases.py
	$(BIN)/python bench/bench_parquet.py
	$(BIN)/python bench/bench_grow_plan.py

bench-growth: $(STAMP)
	$(BIN)/python bench/bench_growth.py

PREFECT_PORT ?= 4200
.PHONY: server serve bench-build bench-growth
## Local Prefect server (UI + API), loopback only.
server: $(STAMP)
	PREFECT_SERVER_ANALYTICS_ENABLED=false $(BIN)/prefect server start --host 127.0.0.1 --port $(PREFECT_PORT)

## Serve the nightly deployments against it.
serve: $(STAMP)
	PREFECT_API_URL=http://127.0.0.1:$(PREFECT_PORT)/api $(BIN)/rplan serve

bench-build: $(STAMP)
	$(BIN)/python bench/bench_build.py --spec $(SPEC)
