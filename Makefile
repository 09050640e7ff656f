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

.PHONY: demo test lint pytest bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV_FLAGS) $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/cloud2grid demo -o out/demo

test: lint pytest

lint: $(STAMP)
	$(BIN)/ruff check src tests bench
	$(BIN)/ruff format --check src tests bench
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/python -m pytest -q

# Peers (Open3D, pypatchworkpp) are the optional `bench` extra; Open3D's wheel needs libusb-1.0
# (Debian: apt-get install libusb-1.0-0). Each script says which peers it could not import.
bench: $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,bench]' || echo "bench peers could not be installed; timing cloud2grid alone"
	$(BIN)/python bench/run_all.py --runs 20
	for b in bench/bench_*.py; do echo "## $$b"; $(BIN)/python $$b --markdown bench/results/$$(basename $$b .py).md || exit 1; done

clean:
	rm -rf $(VENV) out build *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
