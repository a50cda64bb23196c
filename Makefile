# Quick start: `make fly` (set up, then fly the default mission on the bundled stub)
#              `make test` (set up, then lint, type-check and run the whole test suite)
PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
MISSION ?= missions/line_formation.yaml
STAMP := $(VENV)/.installed

.PHONY: setup fly simulate test lint bench clean

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null 2>&1 || { echo "error: $(PY) not found; install Python 3.11 or run 'make PY=/path/to/python3.11'"; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

setup: $(STAMP)

fly: $(STAMP)
	$(BIN)/swarm-ctl fly $(MISSION)

simulate: $(STAMP)
	$(BIN)/swarm-ctl simulate $(MISSION) --out runs/simulate

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test: $(STAMP) lint
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
