# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
SPEC   ?= paper

.PHONY: run test test-fast bench clean-data

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $(STAMP)

## Build the transitions, plan, validation and dashboard of the paper preset.
run: $(STAMP)
	$(BIN)/rplan build --spec $(SPEC)

## The whole test suite (what CI runs).
test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python bench/bench_search.py

PREFECT_PORT ?= 4200
.PHONY: server serve bench-build
## Local Prefect server (UI + API), loopback only.
server: $(STAMP)
	PREFECT_SERVER_ANALYTICS_ENABLED=false $(BIN)/prefect server start --host 127.0.0.1 --port $(PREFECT_PORT)

## Serve the nightly deployments against it.
serve: $(STAMP)
	PREFECT_API_URL=http://127.0.0.1:$(PREFECT_PORT)/api $(BIN)/rplan serve

bench-build: $(STAMP)
	$(BIN)/python bench/bench_build.py --spec $(SPEC)
