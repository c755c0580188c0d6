# One command sets up and runs each job. `make` needs only python3 (>= 3.11).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out/demo

.PHONY: setup demo test lint bench clean

$(VENV)/.installed: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "coopnav needs Python >= 3.11, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	@touch $@

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/coopnav-sim demo --out $(OUT)

lint: setup
	$(PY) -m ruff check .

test: setup lint
	$(PY) -m pytest -q

bench: setup
	$(PY) benchmarks/fuzzy_vs_skfuzzy.py
	$(PY) benchmarks/controller_step.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/transport_latency.py
	$(PY) benchmarks/mavlink_path.py
	$(PY) benchmarks/executor_scaling.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis
