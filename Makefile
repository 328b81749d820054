# heli: set-up, build, test, demo and benchmarks. `make demo` and `make test` do all the
# set-up themselves: .venv from requirements.txt (once), then colcon build into install/
# (again only when a package's files changed).
SHELL := /bin/bash
.SHELLFLAGS := -eo pipefail -c
PYTHON ?= python3
VENV := $(CURDIR)/.venv
# DDS discovery stays on this machine unless the user has said otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
PACKAGES := heli_msgs heli_common heli_plant heli_hardware heli_control heli_estimator heli_joystick \
  heli_bag heli_record heli_analysis heli_scope heli_foxglove heli_offline heli_grade heli_bringup \
  heli_bench heli_doctor
SOURCES := $(shell find $(PACKAGES) config -type f -not -path '*/__pycache__/*' 2>/dev/null)
PYTEST_ARGS ?=
# The Foxglove protocol's reference client for the bridge's tests and make bench, pinned
# in its package-lock.json; installed where npm exists (the tests skip, saying why, where not).
FOXGLOVE_CLIENT := test/foxglove_client

.PHONY: all setup build test lint demo bench clean distclean foxglove-client

all: build

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.txt
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --disable-pip-version-check -q -r requirements.txt
	@touch $@

build: install/.built

# The wheels install a ROS prefix into the venv: colcon/CMake find it there.
install/.built: $(VENV)/.installed $(SOURCES)
	source $(VENV)/bin/activate && \
	  flock $(CURDIR)/.build.lock env CMAKE_PREFIX_PATH=$(VENV) AMENT_PREFIX_PATH=$(VENV) \
	  colcon --log-base log build --symlink-install --event-handlers console_cohesion- \
	    --cmake-args -DPython3_EXECUTABLE=$(VENV)/bin/python -DBUILD_TESTING=OFF
	@touch $@

test: build lint foxglove-client
	source ./env.sh && python -m pytest test $(PYTEST_ARGS)

foxglove-client: $(FOXGLOVE_CLIENT)/node_modules/.installed

$(FOXGLOVE_CLIENT)/node_modules/.installed: $(FOXGLOVE_CLIENT)/package-lock.json
	@if command -v npm >/dev/null; then \
	  npm ci --prefix $(FOXGLOVE_CLIENT) --no-audit --no-fund --loglevel=error && touch $@; \
	else echo "make: npm not found: the Foxglove bridge's client tests will be skipped"; fi

# ruff: the linter; `make test` stops here unless the tree is clean.
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .

demo: build
	source ./env.sh && heli demo

bench: build foxglove-client
	source ./env.sh && python -m heli_bench

clean:
	rm -rf build install log

distclean: clean
	rm -rf $(VENV)
