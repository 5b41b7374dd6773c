# `make test` builds .venv from nothing, installs the project (the CPU build of torch first
# where this machine has one on disk) and runs the linter and the tests.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
TORCH_CPU := torch==2.13.0
# the local wheel folders pip is configured with (PIP_FIND_LINKS or pip.conf's find-links)
WHEELS ?= $(or $(PIP_FIND_LINKS),$(shell $(PY) -m pip config get global.find-links 2>/dev/null))

# Every target's command line is run at its cheapest setting by tests/test_makefile.py; the
# variables below are the knobs it turns (and a user may too: `make demo DEMO_CMD=plan`).
ENV := MUJOCO_GL=egl RAY_USAGE_STATS_ENABLED=0 MLFLOW_DISABLE_TELEMETRY=true
DEMO_CMD ?= run
DEMO_MATRIX ?= matrices/laptop.yaml
# after a run, the paired tests behind the demo's claim (`DEMO_COMPARE=` for a matrix
# without these cells): goal-INTACT's Direct against LeWM's CEM and against the random floor
DEMO_COMPARE ?= yes
DEMO_DIRECT := --a objective=goal_intact --a planner=direct
PYTEST_ARGS ?=
# pytest-xdist: the tests on every core; `loadgroup` keeps a group (the separate hosts'
# cluster) on one worker and hands out every other test as `load` does
PYTEST_WORKERS ?= auto
BENCH_PAIRS ?= 20
BENCH_LATENCY_ARGS ?= --scaling
DOCS_ARGS ?= --strict

.PHONY: venv demo test lint format bench docs docs-serve clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip uv

venv: $(BIN)/.installed

$(BIN)/.installed: $(BIN)/python pyproject.toml
	# The CPU build of torch first, from the wheel folders pip is configured with (uv reads no
	# pip.conf, so they are passed on): seconds, no network, and the project's torch range is
	# then met without a multi-GB CUDA build. Where no folder has it, torch comes from the
	# index. uv then installs the rest in parallel, keeping that torch.
	test -x $(BIN)/uv || $(BIN)/pip install --quiet uv  # a .venv made before uv was used
	$(BIN)/uv pip install --quiet --python $(BIN)/python \
	  $(foreach d,$(WHEELS),--find-links $(d)) $(TORCH_CPU) \
	  || echo "no local $(TORCH_CPU); torch comes from the index"
	$(BIN)/uv pip install --quiet --python $(BIN)/python -e ".[dev,sim]"
	touch $@

# The laptop matrix on a local Ray (127.0.0.1): data, four training cells, 18 evaluations
# (36 jobs of 25 episodes), the success table, then two exact McNemar tests on matched episodes. A second `make
# demo` executes nothing and prints the same table and tests.
demo: venv
	$(ENV) $(BIN)/intact $(DEMO_CMD) $(DEMO_MATRIX)
ifeq ($(DEMO_CMD)$(DEMO_COMPARE),runyes)
	$(ENV) $(BIN)/intact results compare $(DEMO_MATRIX) $(DEMO_DIRECT) --b objective=lewm --b planner=pure_cem
	$(ENV) $(BIN)/intact results compare $(DEMO_MATRIX) $(DEMO_DIRECT) --b objective=goal_intact --b planner=random
endif

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	$(ENV) $(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

# The planner latencies (every planner, ratios to Direct) and the shape of the code.
bench: venv
	$(ENV) $(BIN)/python -m benchmarks.planner_latency --pairs $(BENCH_PAIRS) $(BENCH_LATENCY_ARGS)
	$(ENV) $(BIN)/python -m benchmarks.code_shape

# The documentation site (docs/, mkdocs.yml) into site/; `make docs-serve` on 127.0.0.1:8000.
docs: venv
	$(BIN)/mkdocs build $(DOCS_ARGS)

docs-serve: venv
	$(BIN)/mkdocs serve --dev-addr 127.0.0.1:8000

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache site
