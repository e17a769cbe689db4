# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SPEC   ?= paper

.PHONY: run test test-fast bench clean-data

# The install also migrates Prefect's SQLite database (prefect.db under PREFECT_HOME, ~/.prefect), so the first
# run's temporary server does not migrate under its start-up deadline (on 2 loaded cores that start
# took 10.9 s on a new database, 5.8 s on a migrated one). A failure there only costs that time.
# It also compiles the nearest-prototype and search kernels into numba's cache (rplan/lattice/__pycache__ and
# rplan/lattice/search/__pycache__), so that the first build does not compile them in every worker; again
# a failure only costs that time.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	-PREFECT_SERVER_ANALYTICS_ENABLED=false $(BIN)/prefect server database upgrade -y > /dev/null
	-$(BIN)/python -c 'from rplan.lattice.nearest_kernel import warm; warm()'
	-$(BIN)/python -c 'from rplan.lattice.search import warm; warm()'
	@touch $(STAMP)

## Build the transitions, plan, validation and dashboard of the paper preset.
run: $(STAMP)
	$(BIN)/rplan build --spec $(SPEC)

## The whole test suite (what CI runs).
test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

## Benchmarks (quiet machine, ~15 min): every script adds its section to bench/results.json and
## bench/results.md (which the README quotes): the dataset stage and search peers, plan and policy,
## physics episodes per minute, a cold `make run` in a fresh clone with its warm re-run, and the reactive
## rung's decision latency and validation episodes per minute (on the paper plan `make run` left in data/),
## and the commands a user types (--help, read-only commands, the dataset command beside the bare solve, a no-op build).
## 'make bench-growth' the 35 / 63 / 117-point growth table (~15 min more).
bench: $(STAMP)
	$(BIN)/python bench/bench_search.py --repeat 3 --command
	$(BIN)/python bench/bench_policy.py
	$(BIN)/python bench/bench_simulation.py
	$(BIN)/python bench/bench_make.py
	$(BIN)/python bench/bench_reactive.py
	$(BIN)/python bench/bench_cli.py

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
