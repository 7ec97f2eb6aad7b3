# gpc_ros developer commands. `make demo` runs the main job, `make test` everything CI checks.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export AMENT_PREFIX_PATH ?= $(abspath $(VENV))

.PHONY: venv lint types unit test bench clean

$(STAMP): setup.py
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[ros,test]'
	touch $(STAMP)

venv: $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

types: $(STAMP)
	$(VENV)/bin/mypy

# The suite runs in a private network namespace where one can be made (root), so DDS traffic
# cannot leave the machine whatever a test does; elsewhere DDS is held to loopback by
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
unit: $(STAMP)
	bash test/run_isolated.sh $(PY) -m pytest -q -n 1 test

test: lint types unit

bench: $(STAMP)
	$(PY) benchmarks/run.py

# `make demo`: the default scenario on the node stack (one process per node), ending with the
# results table, the bag path and a plot. DEMO names another scenario in params/.
DEMO ?= demo_stirred_tank
.PHONY: demo
demo: $(STAMP)
	mkdir -p bags
	$(VENV)/bin/gpc-ros run $(DEMO) --plot bags/$(DEMO).png

clean:
	rm -rf build install log .pytest_cache .mypy_cache .ruff_cache

# `make soak` (issue 7): 2 million in-process samples of self-tuning GPC on every plant (2
# workers) and 20 minutes of the real-time stack at 10 Hz (RSS of every node sampled); a table,
# and soak/results.json. Shorter: GPC_SOAK_SAMPLES=20000 GPC_SOAK_REALTIME_S=60 make soak.
.PHONY: soak
soak: $(STAMP)
	bash test/run_isolated.sh $(PY) -m soak.run
