# Every target creates the virtual environment and installs the project first:
# on a fresh machine `make demo` and `make test` are all there is to type.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	# torch first and pinned: the CPU wheel on this machine's disk, not a CUDA download.
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e '.[test]'
	@$(BIN)/python -c "import numpy; assert numpy.__version__.startswith('2.'), numpy.__version__"
	touch $(STAMP)

# The main job: best-known scores of the 3 x 100 evaluation maps (plan, certified bound, drive),
# the evaluation suite for the training-free baseline and a random policy, and its report.
demo: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/combrl solve --task all --instances eval
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/combrl evaluate --policy scripted --task all
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/combrl evaluate --policy random --task all
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/combrl demo
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/combrl report --out results/report

# Lint first (seconds), so that style slips fail fast; then the suite (slow tests excluded).
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q

# ruff (lint and format check) and the type checker over the four packages and the CLI.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

test-slow: $(STAMP)
	MUJOCO_GL=$${MUJOCO_GL:-egl} $(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/env_throughput.py --out benchmarks/results/env_throughput.json
	$(BIN)/python benchmarks/planner_speed.py --out benchmarks/results/planners.json
	$(BIN)/python benchmarks/tsptw_exact.py --out benchmarks/results/tsptw_exact.json
	$(BIN)/python benchmarks/evaluation_speed.py --out benchmarks/results/evaluation.json
	$(BIN)/python benchmarks/training.py --updates 2 --out benchmarks/results/training.json
	$(BIN)/python benchmarks/training.py --updates 2 --methods ppo-0.99 fixed-skills diayn options \
		xy-goals zone-goals tsp-solver --out benchmarks/results/training_hrl.json

clean:
	rm -rf $(VENV) build *.egg-info
