# Set-up is two commands on a fresh machine: `make demo` and `make test`. Both create .venv first.
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup test test-all demo lint format clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	# torch first, pinned: a CPU build of 2.13.0 is what this project is tested with.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

# The fast tier: every unit test and one real episode per path (in process, served, learned).
test: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

# Everything, the slow end-to-end tests included (what CI runs), with the 25 longest tests listed.
test-all: $(STAMP)
	$(PY) -m pytest -q --durations=25

demo: $(STAMP)
	$(VENV)/bin/skillpoint demo

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks
	$(VENV)/bin/ruff format --check src tests benchmarks

format: $(STAMP)
	$(VENV)/bin/ruff format src tests benchmarks
	$(VENV)/bin/ruff check --fix src tests benchmarks

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
