# Two commands for a newcomer: `make serve` (dashboard) and `make test` (whole test suite).
# Each creates .venv and installs the pinned dependencies (requirements.lock) on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PORT ?= 5006

.PHONY: serve test test-unit test-browser venv bench docs clean mutation

$(BIN)/.installed: requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	touch $@

venv: $(BIN)/.installed

serve: venv
	$(BIN)/panel serve app --port $(PORT) --show

# Browser tests run in their own pytest process (Playwright's sync API and asyncio tests don't mix).
test: venv
	$(BIN)/python -m pytest -m "not browser" -q -n 2
	$(BIN)/python -m pytest -m browser -q -p no:randomly

# Mutation score of the physics modules (about an hour per module group; docs/testing.md).
mutation: venv
	$(BIN)/python benchmarks/mutation.py

bench: venv
	$(BIN)/python benchmarks/bench_solver.py
	$(BIN)/python benchmarks/bench_sweep.py
	$(BIN)/python benchmarks/bench_dashboard.py

docs: venv
	$(BIN)/python -c "from wispsim.scenario import scenario_docs_markdown as m; print(m(), end='')" > docs/scenario.md
	$(BIN)/python benchmarks/validation_report.py

clean:
	rm -rf $(VENV) .pytest_cache
