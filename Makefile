# Two commands for a fresh machine: `make demo` and `make test`. Both build .venv first.
# `make docs` builds doc/ (Sphinx + MyST, warnings are errors) into build/doc/html.
SHELL := /bin/bash
VENV ?= .venv
PY := $(VENV)/bin/python
PYTHON ?= python3
OUT ?= out
REPORT ?= report
# The ament index (package share dirs, message definitions) lives in the venv prefix.
export AMENT_PREFIX_PATH := $(abspath $(VENV))
# DDS discovery stays on this host unless the caller widened it deliberately.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1

SOURCES := $(shell find vr_uav_control vr_uav_sim vr_uav_msgs_py config launch -type f \
             -not -name '*.pyc' 2>/dev/null) setup.py setup.cfg package.xml

.PHONY: setup install demo test docs lint bench clean

setup: $(VENV)/.deps

# Dependencies once; the package itself is reinstalled whenever a source changes.
$(VENV)/.deps: setup.py
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade 'pip>=24' 'setuptools>=69' wheel
	$(PY) -m pip install -q '.[test,docs]'
	touch $@

install: $(VENV)/.installed

# A plain (non-editable) install: it also installs data_files (share/, lib/<pkg>/ executables).
$(VENV)/.installed: $(VENV)/.deps $(SOURCES)
	$(PY) -m pip install -q --no-deps --no-build-isolation --force-reinstall .
	touch $@

demo: install
	$(PY) -m vr_uav_control.demo --out $(OUT) --report $(REPORT)

test: install
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q test

# -W: every warning is an error; -n: nitpicky (every cross-reference must resolve). The parameter
# page is checked against vr_uav_msgs_py/parameters.py while it builds (doc/_ext).
docs: install
	rm -rf build/doc
	$(PY) -m sphinx -W -n --keep-going -b html doc build/doc/html

lint: setup
	$(VENV)/bin/ruff check .

bench: install
	$(PY) bench/offline_speed.py

clean:
	rm -rf $(VENV) build *.egg-info $(OUT) $(REPORT)
