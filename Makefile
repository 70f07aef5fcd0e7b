# robosalmon_ros: set-up, demo, tests and lint.
#
#   make setup   system packages (cmake, g++, python3-dev, python3-venv), .venv from requirements.txt,
#                msg_defs/ (robosalmon_msgs) built with CMake into .venv, robosalmon_ros installed into
#                .venv (editable) and built with colcon into install/, its bytecode and numba kernels
#                compiled. Idempotent: every step has a stamp and re-runs only when its inputs change.
#   make demo    setup, then the main job: the default square mission on the ROS 2 node graph
#                (robosalmon mission) into runs/demo
#   make test    setup, then pytest (2 xdist workers) with a loopback-only ROS environment
#                (config/fastdds.xml: shared memory and UDP on 127.0.0.1)
#   make test-quick  the edit loop's tier: the tests that start no node process and no Dask
#                cluster, plus one graph smoke test (markers in pyproject.toml)
#   make lint    ruff + mypy --strict
#   make check-generated  the generated files (config/sim.yaml, the README's reference, ...)
#                against their one home: tools/generate_config.py --check
#   make clean   build/, install/, log/ and caches (keeps .venv); `make distclean` also removes .venv
#
# Variables: PYTHON (interpreter for the venv, default python3), VENV (default .venv), JOBS,
# PYTEST_ARGS (extra pytest arguments, e.g. PYTEST_ARGS='-k install').

SHELL := /bin/bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := setup
.DELETE_ON_ERROR:

PYTHON ?= python3
VENV ?= .venv
JOBS ?= 2
PYTEST_ARGS ?=

VENV_ABS := $(abspath $(VENV))
VPY := $(VENV_ABS)/bin/python
STAMPS := $(VENV_ABS)/.stamps
MSGS_BUILD := $(CURDIR)/build/msgs
COLCON_STAMP := $(CURDIR)/install/.robosalmon_setup.stamp

# Build steps never inherit a sourced ROS environment or a foreign PYTHONPATH.
CLEAN_ENV := env -u PYTHONPATH -u PYTHONHOME -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH \
	-u COLCON_PREFIX_PATH -u ROS_DISTRO -u ROS_VERSION -u ROS_PYTHON_VERSION -u VIRTUAL_ENV
VENV_ENV := $(CLEAN_ENV) PATH="$(VENV_ABS)/bin:$$PATH" VIRTUAL_ENV="$(VENV_ABS)" \
	PIP_DISABLE_PIP_VERSION_CHECK=1

# Inputs of each step (paths without spaces; __pycache__ and numba caches excluded).
find_files = $(shell find $(1) -path '*/__pycache__' -prune -o -type f -print 2>/dev/null)
MSG_SRCS := $(call find_files,msg_defs)
PKG_META := setup.py setup.cfg package.xml resource/robosalmon_ros
PKG_SRCS := $(PKG_META) $(call find_files,robosalmon_ros config launch resource)

# ---------------------------------------------------------------------------------------------------
.PHONY: setup demo test test-quick lint check-generated clean distclean check-sysdeps

setup: $(STAMPS)/warmup

# System packages. Cheap, so it runs every time (order-only: it never forces a rebuild by itself).
HAS_PYTHON_H := import os, sys, sysconfig; \
	sys.exit(not os.path.isfile(os.path.join(sysconfig.get_paths()['include'], 'Python.h')))

check-sysdeps:
	@missing=""; \
	command -v cmake >/dev/null 2>&1 || missing="$$missing cmake"; \
	command -v g++ >/dev/null 2>&1 || missing="$$missing g++"; \
	if ! command -v "$(PYTHON)" >/dev/null 2>&1; then \
	  missing="$$missing python3-dev python3-venv"; \
	else \
	  "$(PYTHON)" -c "$(HAS_PYTHON_H)" || missing="$$missing python3-dev"; \
	  "$(PYTHON)" -c 'import ensurepip, venv' >/dev/null 2>&1 || missing="$$missing python3-venv"; \
	fi; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "setup: installing system packages:$$missing"; \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get update && apt-get install -y --no-install-recommends $$missing; \
	  else \
	    echo "setup: missing system packages:$$missing" >&2; \
	    echo "setup: install them (sudo apt-get install -y$$missing) and re-run make setup" >&2; \
	    exit 1; \
	  fi; \
	  "$(PYTHON)" -c "$(HAS_PYTHON_H)" || { \
	    echo "setup: Python.h of $(PYTHON) still missing (install this interpreter's headers)" >&2; \
	    exit 1; }; \
	fi

$(VPY): | check-sysdeps
	$(CLEAN_ENV) "$(PYTHON)" -m venv "$(VENV_ABS)"
	@rm -rf "$(STAMPS)"; mkdir -p "$(STAMPS)"

# Pinned dependencies; the ROS wheels' exported CMake files are then pointed at this interpreter.
$(STAMPS)/requirements: requirements.txt tools/fix_ros_wheel_cmake.sh $(VPY) | check-sysdeps
	$(VENV_ENV) "$(VPY)" -m pip install -r requirements.txt
	$(VENV_ENV) "$(VPY)" -m pip check
	$(VENV_ENV) bash tools/fix_ros_wheel_cmake.sh "$(VPY)"
	@mkdir -p "$(STAMPS)"; touch "$@"

# robosalmon_msgs (msg_defs/): plain CMake into the venv (no sourcing needed afterwards). The build dir
# is wiped when it was configured for another interpreter/venv.
$(STAMPS)/msgs: $(STAMPS)/requirements $(MSG_SRCS) | check-sysdeps
	@key="$$("$(VPY)" -c 'import sys, sysconfig; print(sys.prefix, sys.version, sysconfig.get_paths()["include"])')"; \
	if [ -f "$(MSGS_BUILD)/.venv-key" ] && [ "$$(cat "$(MSGS_BUILD)/.venv-key")" != "$$key" ]; then \
	  echo "setup: interpreter changed, reconfiguring $(MSGS_BUILD)"; rm -rf "$(MSGS_BUILD)"; fi; \
	mkdir -p "$(MSGS_BUILD)"; echo "$$key" > "$(MSGS_BUILD)/.venv-key"
	$(VENV_ENV) cmake -S msg_defs -B "$(MSGS_BUILD)" -DCMAKE_INSTALL_PREFIX="$(VENV_ABS)" \
	  -DCMAKE_PREFIX_PATH="$(VENV_ABS)" -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$(VPY)" \
	  -DCMAKE_BUILD_TYPE=Release
	$(VENV_ENV) cmake --build "$(MSGS_BUILD)" -j $(JOBS)
	$(VENV_ENV) cmake --install "$(MSGS_BUILD)"
	$(CLEAN_ENV) env -i PATH=/usr/bin:/bin HOME="$${HOME:-/tmp}" "$(VPY)" -c \
	  'from robosalmon_msgs.msg import TailState; from robosalmon_msgs.action import FollowWaypoints'
	@touch "$@"

# robosalmon_ros into the venv, editable (PEP 660 via --use-pep517: pip writes .venv/bin/<exe>;
# the legacy `setup.py develop` path would obey setup.cfg and put them in .venv/lib/robosalmon_ros).
# --no-build-isolation: build with the venv's pinned setuptools/wheel, no index access.
$(STAMPS)/pkg: $(STAMPS)/msgs $(PKG_META)
	rm -rf "$(VENV_ABS)/lib/robosalmon_ros"
	$(VENV_ENV) "$(VPY)" -m pip install --no-deps --no-build-isolation --use-pep517 -e .
	test -x "$(VENV_ABS)/bin/robosalmon"
	@touch "$@"

# The venv gets local_setup.{sh,bash} so that colcon chains it: `source install/setup.bash` then puts
# the venv (ROS wheels' share/, robosalmon_msgs) on AMENT_PREFIX_PATH/CMAKE_PREFIX_PATH as well.
define VENV_LOCAL_SETUP
# generated by robosalmon_ros's Makefile: this venv as an underlay of the colcon workspace
_rs_prefix='$(VENV_ABS)'
case ":$${AMENT_PREFIX_PATH:-}:" in *":$$_rs_prefix:"*) ;;
  *) export AMENT_PREFIX_PATH="$$_rs_prefix$${AMENT_PREFIX_PATH:+:$$AMENT_PREFIX_PATH}" ;; esac
case ":$${CMAKE_PREFIX_PATH:-}:" in *":$$_rs_prefix:"*) ;;
  *) export CMAKE_PREFIX_PATH="$$_rs_prefix$${CMAKE_PREFIX_PATH:+:$$CMAKE_PREFIX_PATH}" ;; esac
unset _rs_prefix
endef

# colcon workspace build into install/ (robosalmon_ros only: colcon does not look inside a package,
# so msg_defs/ is not picked up; it comes from the venv via CMAKE_PREFIX_PATH/AMENT_PREFIX_PATH).
$(COLCON_STAMP): $(STAMPS)/pkg $(PKG_SRCS)
	$(file >$(VENV_ABS)/local_setup.sh,$(VENV_LOCAL_SETUP))
	$(file >$(VENV_ABS)/local_setup.bash,$(VENV_LOCAL_SETUP))
	$(VENV_ENV) CMAKE_PREFIX_PATH="$(VENV_ABS)" AMENT_PREFIX_PATH="$(VENV_ABS)" \
	  "$(VENV_ABS)/bin/colcon" build --base-paths .
	test -x install/robosalmon_ros/lib/robosalmon_ros/robosalmon
	@touch "$@"

# The package's bytecode, written here: in an environment with PYTHONDONTWRITEBYTECODE set (this machine's
# shell sets it) every process would compile its modules again (0.1-0.3 s a command). Then the numba
# kernels, once the core provides robosalmon_ros/core/warmup.py.
# numba keys a cached kernel on its own file alone, so one that calls a kernel of another file
# (the loop, the fit's replay: kernel.py's derivative) would keep running that one's old code:
# a change in core/ drops the caches before they are made again.
$(STAMPS)/warmup: $(COLCON_STAMP) $(PKG_SRCS)
	@if [ ! -f "$@" ] || [ -n "$$(find robosalmon_ros/core -name '*.py' -newer "$@")" ]; then \
	  echo 'rm -f robosalmon_ros/core/__pycache__/*.nb[ic]'; \
	  rm -f robosalmon_ros/core/__pycache__/*.nbi robosalmon_ros/core/__pycache__/*.nbc; fi
	$(CLEAN_ENV) "$(VPY)" -m compileall -q robosalmon_ros install/robosalmon_ros/lib
	@if test -f robosalmon_ros/core/warmup.py; then \
	  echo '$(VPY) -m robosalmon_ros.core.warmup'; \
	  $(CLEAN_ENV) MPLBACKEND=Agg "$(VPY)" -m robosalmon_ros.core.warmup; \
	fi
	@touch "$@"

# ---------------------------------------------------------------------------------------------------
demo: setup
	$(CLEAN_ENV) MPLBACKEND=Agg "$(VENV_ABS)/bin/robosalmon" mission --out runs/demo --overwrite

TEST_HOME := $(if $(HOME),$(HOME),$(CURDIR)/build/home)
TEST_ENV := $(CLEAN_ENV) -u RMW_IMPLEMENTATION \
	ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
	ROS_LOG_DIR="$(CURDIR)/log/ros" \
	FASTDDS_DEFAULT_PROFILES_FILE="$(CURDIR)/config/fastdds.xml" \
	HOME="$(TEST_HOME)" \
	MPLBACKEND=Agg

PYTEST := $(TEST_ENV) "$(VPY)" -m pytest -p no:cacheprovider -W ignore::DeprecationWarning

test: setup
	@mkdir -p "$(CURDIR)/log/ros" "$(TEST_HOME)"
	$(PYTEST) -n 2 --dist loadgroup --durations=25 $(PYTEST_ARGS) test

test-quick: setup
	@mkdir -p "$(CURDIR)/log/ros" "$(TEST_HOME)"
	ROBOSALMON_TEST_TIER=quick $(PYTEST) -n 2 --dist loadgroup \
	  -m 'not graph and not cluster or smoke' --durations=10 $(PYTEST_ARGS) test

# Both tools always run; the target fails if either reports a problem.
lint: $(STAMPS)/pkg
	@rc=0; \
	echo '$(VENV)/bin/ruff check .'; "$(VENV_ABS)/bin/ruff" check . || rc=1; \
	echo '$(VENV)/bin/mypy --strict robosalmon_ros'; \
	$(CLEAN_ENV) "$(VENV_ABS)/bin/mypy" --strict robosalmon_ros || rc=1; \
	exit $$rc

check-generated: $(STAMPS)/pkg
	$(CLEAN_ENV) "$(VPY)" tools/generate_config.py --check

clean:
	rm -rf build install log .mypy_cache .ruff_cache .pytest_cache *.egg-info
	find . -path ./.venv -prune -o -path ./.git -prune -o -name __pycache__ -type d -print0 \
	  | xargs -0 rm -rf
	rm -f "$(STAMPS)/warmup"

distclean: clean
	rm -rf "$(VENV_ABS)"
