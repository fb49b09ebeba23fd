# Set-up and the two jobs of the README. Everything installs into .venv; nothing global.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run round test test-deploy bench lint clean
.DELETE_ON_ERROR:  # a rig file half written by a failed calibration is not kept as made

$(VENV)/.main: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e .
	touch $@

$(VENV)/.test: $(VENV)/.main
	$(BIN)/python -m pip install -q -e ".[test]"
	touch $@

# From Debian: chromium for the browser tests (Playwright cannot download its own here) and
# PostgreSQL, which the tests start and stop themselves (tests/postgres.py).
$(VENV)/.system: $(VENV)/.test
	{ command -v chromium >/dev/null && ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; } || { \
	  SUDO=$$(command -v sudo || true); $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq chromium postgresql >/dev/null; }
	touch $@

$(VENV)/.bench: $(VENV)/.test
	$(BIN)/python -m pip install -q -e ".[bench]"
	touch $@

# The main job: the whole system on the simulated rig (server, controller, simulator, CAN hub);
# open the URL it prints, log in with the one-time password it prints. Ctrl-C stops everything.
# The controller runs the rig calibrated, as a commissioned rig does: on the first run the
# simulated machine is calibrated (about 90 s) into var/calibrated-rig.toml.
run: var/calibrated-rig.toml
	$(BIN)/jumbo up --data var/up --rig var/calibrated-rig.toml

var/calibrated-rig.toml: $(VENV)/.main controller/rigs/zeta_x.toml sim/params.toml
	mkdir -p var
	$(BIN)/jumbo calibrate --in-process --out $@

# Headless: the simulated machine calibrated, then the paper's Trælen round checked, drilled in
# simulated time with the calibrated rig file and the face scanned first, reported.
round: var/calibrated-rig.toml
	$(BIN)/jumbo plan check plans/traelen.json
	$(BIN)/jumbo round plans/traelen.json --face rough --in-process --face-scan --rig var/calibrated-rig.toml --report var/traelen-report.html

lint: $(VENV)/.test
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/hadolint docker/Dockerfile

# Every test: lint, type check, then pytest on two workers; the rig-side loops of the real-time
# system tests run at SCHED_FIFO (controller/rt_priority.py), so the CPU-bound tests beside them do
# not make them miss their timeouts; those system tests (marked realtime) run one at a time, all
# on one worker (--dist loadgroup; tests/scheduling.py), the other worker running the rest.
test: lint $(VENV)/.system
	$(BIN)/python -m pytest -n 2 --dist loadgroup --durations=30

# Outside CI (minutes, and it needs podman): the images built, the compose stack run with TLS and
# access control, checked as an attacker would, e-stops timed, stopped (docker/deploy.py).
$(VENV)/.deploy: $(VENV)/.test
	$(BIN)/python -m pip install -q -e ".[deploy]"
	command -v podman >/dev/null && command -v mmdebstrap >/dev/null && command -v runc >/dev/null || { \
	  SUDO=$$(command -v sudo || true); $$SUDO apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq podman runc mmdebstrap >/dev/null; }
	touch $@

test-deploy: $(VENV)/.deploy
	$(BIN)/python docker/deploy.py

bench: $(VENV)/.bench
	$(BIN)/python bench/bench_ik.py
	$(BIN)/python bench/bench_round.py
	$(BIN)/python bench/bench_estop.py

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache .mypy_cache .ruff_cache .hypothesis
	find . -name __pycache__ -prune -exec rm -rf {} +
