# Set-up and the two jobs of the README. Everything installs into .venv; nothing global.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test bench lint clean

$(VENV)/.main: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.test: $(VENV)/.main
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $@

$(VENV)/.bench: $(VENV)/.test
	$(BIN)/python -m pip install -q -e ".[bench]"
	touch $@

# The main job: today, the paper's Trælen round drilled by the controller against the simulated
# rig over CAN (one process), with its reachability check first and its accuracy report after.
run: $(VENV)/.main
	$(BIN)/jumbo plan check plans/traelen.json
	mkdir -p var
	$(BIN)/jumbo round plans/traelen.json --face rough --in-process --report var/traelen-report.html

lint: $(VENV)/.test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

# Every test: lint, type check, then pytest.
test: lint
	$(BIN)/python -m pytest

bench: $(VENV)/.bench
	$(BIN)/python bench/bench_ik.py
	$(BIN)/python bench/bench_round.py

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache .mypy_cache .ruff_cache .hypothesis
	find . -name __pycache__ -prune -exec rm -rf {} +
