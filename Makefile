# Two entry points (README): `make demo` sets up and runs the main job; `make test` sets up and tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-all lint clean

setup: $(STAMP)

$(STAMP): requirements.lock pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet --no-deps -r requirements.lock
	$(BIN)/pip install --quiet --no-deps -e .
	@touch $(STAMP)

demo: setup
	$(BIN)/needle-pickup run configs/default.yaml --out results/default

test: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -m "not slow"

test-all: setup
	$(BIN)/pip install --quiet "ray==2.61.0"  # the optional Ray backend, so its test runs instead of skipping
	$(BIN)/ruff check .
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) results .pytest_cache
