# One command sets up and runs each job. `make` needs only python3 (>= 3.11).
#
# The environment comes from uv.lock (every package pinned, for every platform), installed
# by uv, which resolves and downloads in parallel. uv itself is installed by pip into
# $(TOOLS) the first time. `make demo` installs what the simulation needs ([sim]);
# `make setup`, `make test` and `make bench` everything ([dev]). `uv sync --locked`
# refuses a uv.lock that no longer matches pyproject.toml: CI runs `make test`, so the
# lock is checked there. After changing pyproject.toml: `make lock`.
PYTHON ?= python3
VENV ?= .venv
TOOLS ?= .tools
OUT ?= out/demo
PY := $(VENV)/bin/python
UV := $(TOOLS)/bin/uv
# uv makes and fills $(VENV) with $(PYTHON); it never downloads an interpreter. It compiles
# every module's bytecode as it installs (as pip does): otherwise each process compiles
# what it imports, every start (pymavlink's dialects take seconds), and a bridge or an
# agent stalls when it first imports one.
SYNC := UV_PROJECT_ENVIRONMENT=$(VENV) UV_PYTHON_DOWNLOADS=never $(UV) sync --locked --quiet \
	--compile-bytecode --python $(PYTHON)

.PHONY: setup setup-sim demo test test-fast lint lua-tools bench lock clean

$(UV):
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "coopnav needs Python >= 3.11, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(TOOLS)
	$(TOOLS)/bin/pip install --quiet 'uv>=0.9,<1'

# [sim] only; --inexact keeps what a full setup installed beside it.
$(VENV)/.installed-sim: pyproject.toml uv.lock | $(UV)
	$(SYNC) --inexact --extra sim
	@touch $@

$(VENV)/.installed: pyproject.toml uv.lock | $(UV)
	$(SYNC) --extra dev
	@touch $@ $(VENV)/.installed-sim

setup-sim: $(VENV)/.installed-sim
setup: $(VENV)/.installed

demo: setup-sim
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
	$(PY) -m pytest -q tests/core tests/agent tests/hal tests/process tests/test_layout.py \
	    tests/ardupilot/test_script.py tests/mavlink/test_contract.py \
	    tests/mavlink/test_hostile_input.py tests/transport/test_messages.py \
	    tests/transport/test_memory_bus.py tests/transport/test_mac_spec.py \
	    tests/transport/test_hostile_decoders.py tests/sim/test_scaled_arenas.py \
	    tests/sim/test_compare.py tests/sim/test_runs_log.py

bench: setup
	$(PY) benchmarks/fuzzy_vs_skfuzzy.py
	$(PY) benchmarks/controller_step.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/transport_latency.py
	$(PY) benchmarks/mavlink_path.py
	$(PY) benchmarks/executor_scaling.py

# A new uv.lock after pyproject.toml changed (the pins it had are kept where they fit).
lock: | $(UV)
	UV_PYTHON_DOWNLOADS=never $(UV) lock --python $(PYTHON)

clean:
	rm -rf $(VENV) $(TOOLS) out .pytest_cache .ruff_cache .hypothesis
