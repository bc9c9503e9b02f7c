# catheter_control — virtual environment, demo, tests, benchmark.
#
#   make venv    create .venv from requirements.txt and install the package
#   make demo    run the simulated demo (catheter_demo)
#   make test    run the test suite (fails if a test fails)
#   make lint    run the linter (ruff check: pycodestyle E/W, pyflakes F; ruff format --check; rules in ruff.toml)
#   make test-fast  run the linter, then the unit tests only (no ROS, no processes; < 30 s)
#   make wheelhouse  fetch the wheels test_package_install.py's clean venv installs offline (needs the registry)
#   make test-stress  run the ros and system tests beside two CPU-bound processes (a busy machine)
#   make faults  run every kind of the fault-injection suite (test/faults) and print its table
#   make bench   run the model benchmark
#   make bench-ros  run the node-suite benchmark (latency, slack_estimator rate, sim real-time factor)
#   make bench-sensing  run the shape-fit benchmark (accuracy, speed, beside a naive fit)
#   make bench-cosserat  run the Cosserat-rod benchmark (solve times beside the linear model; linear inverse's tip error)
#   make bench-slack  run the slack-solver fallback benchmark (OSQP failures with and without equilibration)
#   make bench-recorder  run the recorder benchmark (the suite + 1 kHz goals: published / received / in the bag, before/after)
#   make bench-recorder-profiles  MB per minute of each record profile (full, control, compact) on the simulated suite
#   make bench-canopen  CANopen SYNC rate and jitter at 250 Hz and 1 kHz (simulated slaves) beside the sim loop
#   make bench-control  run the closed-loop benchmark (controller step per measurement beside eq. 9 and the constrained inverse)
#   make bench-identify  run the identification benchmark (batch FK per sample beside the loop; a whole fit)
#   make bench-identify-suite  identify a simulated catheter unlike the nominal one from a bag recorded through the suite
#   make bench-servo  run the spool-servo benchmark (droop with tension feed-forward on/off, linear and Cosserat)
#   make clean   remove build artefacts (keeps .venv); distclean also removes .venv
#
# Every recipe runs with DDS discovery restricted to loopback and a ROS domain
# chosen for this run (see docs/architecture.md §6). Override with
#   make test ROS_DOMAIN_ID=42
# or by exporting ROS_DOMAIN_ID beforehand.

SHELL := /bin/bash
.DEFAULT_GOAL := help

PYTHON ?= python3
VENV := .venv
VENV_ABS := $(abspath $(VENV))
VPY := $(VENV)/bin/python
PIP := $(VPY) -m pip
PYTEST_ARGS ?=
DEMO_ARGS ?=
BENCH_ARGS ?=

# --- network hygiene and ament environment ---------------------------------
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# A domain id for this run unless the caller chose one: derived from the PID
# of this make process ($PPID of the $(shell)), mapped into 10..99.
ifeq ($(strip $(ROS_DOMAIN_ID)),)
ROS_DOMAIN_ID := $(shell echo $$(( 10 + PPID % 90 )))
endif
export ROS_DOMAIN_ID
# The venv is an ament prefix (the ROS wheels and this package install their
# share/ament_index there); prepend it unless it is listed already.
ifeq ($(filter $(VENV_ABS),$(subst :, ,$(AMENT_PREFIX_PATH))),)
AMENT_PREFIX_PATH := $(VENV_ABS)$(if $(strip $(AMENT_PREFIX_PATH)),:$(AMENT_PREFIX_PATH))
endif
export AMENT_PREFIX_PATH

# --- virtual environment ------------------------------------------------------
REQ_STAMP := $(VENV)/.requirements-stamp
INSTALL_STAMP := $(VENV)/.installed-stamp
# Everything that ends up in the installed package: a change reinstalls it.
PKG_SOURCES := $(shell find catheter_control config launch resource -type f \
                 -not -path '*/__pycache__/*' -not -name '*.py[co]' 2>/dev/null)
# setuptools' build/ and egg-info go here instead of into the source tree, so
# no stale build/lib can leak deleted modules into the installed package.
PKG_BUILD := $(VENV)/.pkg-build
PKG_BUILD_CFG := $(VENV)/.pkg-build.cfg

.PHONY: help venv demo test lint test-fast wheelhouse test-stress faults bench bench-ros bench-sensing bench-cosserat bench-slack bench-recorder bench-recorder-profiles bench-canopen bench-servo bench-control bench-identify bench-identify-suite clean distclean

help:
	@grep -E '^#   make [a-z-]+  ' $(firstword $(MAKEFILE_LIST)) | sed 's/^#   //'

venv: $(INSTALL_STAMP)

$(VPY):
	$(PYTHON) -m venv $(VENV)

$(REQ_STAMP): requirements.txt | $(VPY)
	$(PIP) install -r requirements.txt
	@touch $@

# Non-editable install: setuptools' PEP 660 editable install does not install
# data_files, and the share/ tree (ament marker, package.xml, config/, launch/)
# is what get_package_share_directory() needs. --no-build-isolation uses the
# pinned setuptools from requirements.txt (works offline, reproducible).
$(INSTALL_STAMP): $(REQ_STAMP) setup.py setup.cfg package.xml $(PKG_SOURCES)
	rm -rf $(PKG_BUILD)
	@mkdir -p $(PKG_BUILD)
	@printf '[build]\nbuild_base = %s\n[egg_info]\negg_base = %s\n' \
	    '$(abspath $(PKG_BUILD))' '$(abspath $(PKG_BUILD))' > $(PKG_BUILD_CFG)
	DIST_EXTRA_CONFIG='$(abspath $(PKG_BUILD_CFG))' \
	    $(PIP) install --no-deps --no-build-isolation .
	@touch $@

# --- running --------------------------------------------------------------------
demo: venv
	$(VENV)/bin/catheter_demo $(DEMO_ARGS)

test: venv
	$(VPY) -m pytest -p no:cacheprovider test $(PYTEST_ARGS)

# ruff only needs the requirements, not the installed package.
lint: $(REQ_STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The clean-venv test's wheels (once per requirements.txt and install_requires), fetched while the
# registry is at hand: the tests may run in a network namespace.
wheelhouse: venv
	$(VPY) test/system/test_package_install.py

# lint first: prerequisites are made left to right.
test-fast: lint venv
	$(VPY) -m pytest -p no:cacheprovider -m unit test/unit $(PYTEST_ARGS)

# The load processes are started and stopped by test/stress.py (also on failure, Ctrl-C or SIGTERM).
test-stress: venv
	$(VPY) test/stress.py --load 2 test/ros test/system $(PYTEST_ARGS)

faults: venv
	$(VPY) -m pytest -p no:cacheprovider test/faults --all-faults $(PYTEST_ARGS)

bench: venv
	$(VPY) benchmarks/model.py $(BENCH_ARGS)

bench-ros: venv
	$(VPY) benchmarks/ros.py $(BENCH_ARGS)

bench-sensing: venv
	$(VPY) benchmarks/sensing.py $(BENCH_ARGS)

bench-cosserat: venv
	$(VPY) benchmarks/cosserat.py $(BENCH_ARGS)

bench-slack: venv
	$(VPY) benchmarks/slack_fallback.py $(BENCH_ARGS)

bench-recorder: venv
	$(VPY) benchmarks/recorder.py $(BENCH_ARGS)

bench-recorder-profiles: venv
	$(VPY) benchmarks/recorder.py --profiles --seconds 45 $(BENCH_ARGS)

bench-canopen: venv
	$(VPY) benchmarks/canopen.py $(BENCH_ARGS)

bench-servo: venv
	$(VPY) benchmarks/servo.py $(BENCH_ARGS)

bench-control: venv
	$(VPY) benchmarks/control.py $(BENCH_ARGS)

bench-identify: venv
	$(VPY) benchmarks/identify.py $(BENCH_ARGS)

bench-identify-suite: venv
	$(VPY) benchmarks/identify_suite.py $(BENCH_ARGS)

clean:
	rm -rf build install log $(PKG_BUILD) $(PKG_BUILD_CFG) *.egg-info .hypothesis .pytest_cache
	find catheter_control test -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
