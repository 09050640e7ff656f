# cloud2grid — `make demo` runs the main job on the packaged sample, `make test` runs the checks.
# Where Debian's ROS 1 (rospy) is installed, the venv is made from /usr/bin/python3 with the
# system site-packages so the ROS tests and `cloud2grid ros1` can import rospy (GUIDE §5);
# everywhere else from the first python3 on PATH.
ROS_PYTHON := $(shell /usr/bin/python3 -c "import rospy" >/dev/null 2>&1 && echo /usr/bin/python3)
PYTHON ?= $(if $(ROS_PYTHON),$(ROS_PYTHON),python3)
VENV_FLAGS ?= $(if $(ROS_PYTHON),--system-site-packages,)
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# The live ROS 2 node needs a venv of its own: the ros-jazzy-* wheels (cp311) install std_msgs,
# sensor_msgs, rosgraph_msgs ... that shadow Debian's ROS 1 packages, and then rospy cannot import.
# Its tests run from the main venv's pytest and start the node and probe with this venv's Python.
ROS2_BASE_PYTHON ?= $(shell command -v python3.11 || echo python3)
ROS2_VENV ?= .venv-ros2
ROS2_STAMP := $(ROS2_VENV)/.installed

.PHONY: demo test lint pytest bench bench-readme clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV_FLAGS) $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/cloud2grid warmup --quiet  # compile every numba kernel now: no command waits for it later
	touch $(STAMP)

$(ROS2_STAMP): pyproject.toml
	$(ROS2_BASE_PYTHON) -m venv $(ROS2_VENV)
	$(ROS2_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(ROS2_VENV)/bin/python -m pip install --quiet -e '.[ros2,dev]'
	$(ROS2_VENV)/bin/cloud2grid ros2 --build-tf2-msgs
	touch $(ROS2_STAMP)

demo: $(STAMP)
	$(BIN)/cloud2grid demo -o out/demo

test: lint pytest

lint: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench
	$(BIN)/mypy

pytest: $(STAMP) $(ROS2_STAMP)
	CLOUD2GRID_ROS2_PYTHON=$(ROS2_VENV)/bin/python $(BIN)/python -m pytest -q

# Peers (Open3D, pypatchworkpp) are the optional `bench` extra; Open3D's wheel needs libusb-1.0
# (Debian: apt-get install libusb-1.0-0). Each script says which peers it could not import.
bench: $(STAMP) $(ROS2_STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]' || echo "bench peers could not be installed; timing cloud2grid alone"
	$(BIN)/python bench/run_all.py --runs 40
	mkdir -p bench/out
	for b in bench/bench_*.py; do case $$b in *coldstart*) continue;; esac; echo "## $$b"; $(BIN)/python $$b --markdown bench/out/$$(basename $$b .py).md || exit 1; done

# The README's benchmark tables, regenerated on purpose (make bench writes bench/out/ only, untracked).
bench-readme: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]' || echo "bench peers could not be installed; timing cloud2grid alone"
	$(BIN)/python bench/run_all.py --runs 40 --readme

clean:
	rm -rf $(VENV) $(ROS2_VENV) out build *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
