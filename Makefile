# cloud2grid — `make demo` runs the main job on the packaged sample, `make test` runs the checks.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint pytest bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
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
	for b in bench/bench_*.py; do echo "## $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) out build *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
