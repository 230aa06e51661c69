# decel_drag_ros: every target does its own set-up on a fresh machine.
#   make demo   replay a bundled drop, print its estimate beside the truth, write the report
#   make test   the whole test suite (unit, integration, system: colcon build, live DDS, bench)
#   make test-unit  the fast part: the tests marked unit (no DDS, no colcon, no bench)
#   make bags   regenerate bags/*.mcap and config/*.yaml from the simulator presets
#   make report the paper's figures and Table 3 for every bag, in out/report
#   make bench  performance benchmarks (ratios against rclpy and mcap measured in the same run)
#   make mutate mutations of the physics and estimates on a scratch copy, each must fail a test
#               (slow, not part of make test; see docs/mutations.md)
PYTHON ?= python3
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
SOURCES := setup.py setup.cfg package.xml $(wildcard decel_drag_ros/*.py) \
	$(wildcard decel_drag_ros/*/*.py) $(wildcard decel_drag_ros/*/*.c) \
	$(wildcard config/*.yaml) $(wildcard launch/*.py) $(wildcard layouts/*.json)

# DDS discovery stays on loopback; the installed package's share/ is on the ament index.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(VENV)
export PYTHONDONTWRITEBYTECODE := 1

.PHONY: demo test test-unit bags bench report mutate clean

$(VENV)/.deps: requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# Non-editable install, so data_files (ament index marker, package.xml, config/) land in .venv/share.
$(VENV)/.installed: $(VENV)/.deps $(SOURCES)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --force-reinstall .
	rm -rf build decel_drag_ros.egg-info
	touch $@

demo: $(VENV)/.installed
	$(VENV)/bin/decel-drag demo

test: $(VENV)/.installed
	cd test && $(PY) -m pytest -q -p no:cacheprovider $(PYTEST_ARGS)

test-unit: $(VENV)/.installed
	cd test && $(PY) -m pytest -q -p no:cacheprovider -m unit $(PYTEST_ARGS)

bags: $(VENV)/.installed
	$(VENV)/bin/decel-drag simulate --all-presets --bags-dir bags --config-dir config

bench: $(VENV)/.installed
	$(VENV)/bin/decel-drag bench $(BENCH_ARGS)

report: $(VENV)/.installed
	$(VENV)/bin/decel-drag report bags/*.mcap -o out/report --jobs 0 --config-dir config

mutate: $(VENV)/.deps
	$(PY) test/mutate.py $(MUTATE_ARGS)

clean:
	rm -rf $(VENV) build install log decel_drag_ros.egg-info out
