# One command sets up and runs each job. `make` needs only python3 (>= 3.11).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
OUT ?= out/demo

.PHONY: setup demo test test-fast lint lua-tools bench clean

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

# luacheck lints the ArduPilot script (tests/ardupilot): Debian's lua-check, installed
# here when missing and apt-get can (as root on CI); elsewhere install it yourself.
lua-tools:
	@command -v luacheck >/dev/null 2>&1 || { \
	  if command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ]; then \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq lua-check >/dev/null; \
	  else echo "luacheck not found: install it (Debian: apt-get install lua-check) for the Lua lint test"; fi; }

test: setup lint lua-tools
	$(PY) -m pytest -q

# The fast subset for a developer's loop: no team runs, no processes.
test-fast: setup
	$(PY) -m pytest -q tests/core tests/agent tests/hal tests/ardupilot/test_script.py \
	    tests/mavlink/test_contract.py tests/mavlink/test_hostile_input.py \
	    tests/transport/test_messages.py tests/transport/test_memory_bus.py \
	    tests/transport/test_mac_spec.py tests/transport/test_hostile_decoders.py

bench: setup
	$(PY) benchmarks/fuzzy_vs_skfuzzy.py
	$(PY) benchmarks/controller_step.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/transport_latency.py
	$(PY) benchmarks/mavlink_path.py
	$(PY) benchmarks/executor_scaling.py

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis
