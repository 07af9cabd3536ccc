# Two entry points for a fresh machine (Python 3.11+, make, pip):
#   make demo   set up .venv, then analyze a bundled recording (reports/ee_hand_dsec_t000/)
#   make test   set up .venv, then lint (ruff), type-check (mypy) and run the whole test suite
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup demo test bench fixtures clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)
	@$(BYTECODE)

# Byte-compile the package before it runs: pip byte-compiles what it installs, but not an
# editable install's sources, and where PYTHONDONTWRITEBYTECODE is set (many container images)
# Python never writes them on import: every command compiled the package's ~130 modules again
# (guidance analyze: 5 % of its wall time, docs/performance.md, stop 17). Only what changed is
# compiled again (0.07 s when nothing did); where the files cannot be written (a read-only
# tree) compileall's errors are discarded and the commands run from source, as before.
BYTECODE := $(PY) -m compileall -q dsec_replay cli > /dev/null || true

# The main job on a bundled recording: physics per critical pair, counterfactual replays under
# fixed impedance, BEC and DSEC-Aware, tables, metrics and figures in reports/ee_hand_dsec_t000/.
DEMO_RECORDING := fixtures/ee_hand_dsec_t000.bag
demo: $(STAMP)
	@$(BYTECODE)
	$(VENV)/bin/dsec-replay analyze $(DEMO_RECORDING) --out reports/ee_hand_dsec_t000 --force

# ruff and mypy first (their versions pinned in pyproject.toml's test extra), then the suite on
# every CPU this process may use, up to 4 (pytest-xdist; 12.9 -> 8.2 min on 2 cores; one CPU: -n 0,
# no worker);
# `make test PYTEST_ARGS=` runs it in one process.
TEST_WORKERS ?= $(shell $(PYTHON) -c "import os; n = min(4, len(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else os.cpu_count() or 1); print(n if n > 1 else 0)")
PYTEST_ARGS ?= -n $(TEST_WORKERS)
test: $(STAMP)
	@$(BYTECODE)
	$(VENV)/bin/ruff check dsec_replay cli tests bench
	$(VENV)/bin/mypy
	$(PY) -m pytest $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) bench/bench_physics.py

# Regenerate the bundled recordings (every scenario under BEC and DSEC-Aware, trial 0, seed 0,
# spread over the three formats). Deterministic: same inputs, same files.
FIXTURE_RUNS := ee_hand:bag elbow_body:ros2 platform_foot:mcap unexpected_obstacle:bag guidance:mcap wall_slide:ros2
fixtures: $(STAMP)
	@for run in $(FIXTURE_RUNS); do \
	  sc=$${run%%:*}; fmt=$${run##*:}; \
	  $(VENV)/bin/dsec-replay simulate $$sc --controller bec,dsec --trials 1 --seed 0 --format $$fmt --out fixtures --force || exit 1; \
	done

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .hypothesis
