# `make test` builds .venv from nothing, installs the project (the CPU build of torch first
# where this machine has one on disk) and runs the linter and the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH_CPU := torch==2.13.0

.PHONY: venv demo test lint format bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

venv: $(BIN)/.installed

$(BIN)/.installed: $(BIN)/python pyproject.toml
	# The local CPU wheel (seconds, no network); elsewhere fall back to the normal resolver.
	$(BIN)/pip install --quiet $(TORCH_CPU) || echo "no local $(TORCH_CPU); torch comes from the index"
	$(BIN)/pip install --quiet -e ".[dev,sim]"
	touch $@

# The laptop matrix on a local Ray (127.0.0.1): data, four training cells, 30 evaluation
# jobs, then the success table. A second `make demo` executes nothing and prints the same table.
demo: venv
	MUJOCO_GL=egl RAY_USAGE_STATS_ENABLED=0 MLFLOW_DISABLE_TELEMETRY=true $(BIN)/intact run matrices/laptop.yaml

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	MUJOCO_GL=egl $(BIN)/python -m pytest -q

# The planner latencies (every planner, ratios to Direct) and the shape of the code.
bench: venv
	MUJOCO_GL=egl $(BIN)/python -m benchmarks.planner_latency --pairs 20 --scaling
	MUJOCO_GL=egl $(BIN)/python -m benchmarks.code_shape

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
