# Every target creates the virtual environment and installs the project first:
# on a fresh machine `make demo` and `make test` are all there is to type.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-slow test-lowest lint bench clean

# pyproject.toml declares ranges for users; the Makefile installs the exact versions of
# constraints.txt, with every extra (Ray for the grid, python-tsp, Stable-Baselines3) and the test tools.
# pip installs uv, and uv the rest: the same packages, in about two thirds of pip's time. uv reads
# no pip configuration: the find-links in PIP_FIND_LINKS (where a machine keeps wheels, e.g. torch's
# CPU build) are passed on as UV_FIND_LINKS (comma-separated); pip.conf's other settings are not.
# Bytecode is compiled at install, as pip does: where PYTHONDONTWRITEBYTECODE is set, nothing else
# would cache it, and every process of the suite would compile torch again.
comma := ,
space := $(subst ,, )
ifdef PIP_FIND_LINKS
export UV_FIND_LINKS ?= $(subst $(space),$(comma),$(strip $(PIP_FIND_LINKS)))
endif
UV_INSTALL = $(1)/bin/uv pip install --quiet --compile-bytecode --python $(1)/bin/python

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet uv -c constraints.txt
	# torch first and pinned: the CPU wheel on this machine's disk, not a CUDA download.
	$(call UV_INSTALL,$(VENV)) torch==2.13.0
	$(call UV_INSTALL,$(VENV)) -e '.[all,test]' -c constraints.txt
	@$(BIN)/python -c "import numpy; assert numpy.__version__.startswith('2.'), numpy.__version__"
	touch $(STAMP)

# The main job: best-known scores of the 3 x 100 evaluation maps (plan, certified bound, drive),
# the evaluation suite for the training-free baseline and a random policy, and its report.
demo: $(STAMP)
	$(BIN)/combrl solve --task all --instances eval
	$(BIN)/combrl evaluate --policy scripted --task all
	$(BIN)/combrl evaluate --policy random --task all
	$(BIN)/combrl demo
	$(BIN)/combrl report --out results/report

# Lint first (seconds), so that style slips fail fast; then the suite (slow tests excluded), one
# pytest-xdist worker per core.
test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n auto

# ruff (lint and format check) and the type checker over the package. mypy cannot follow the
# editable install's folder mapping, so it reads a tree of links laid out as the wheel is.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	rm -rf build/typecheck && mkdir -p build/typecheck/combrl
	ln -s $(CURDIR)/combrl/*.py $(CURDIR)/combrl/py.typed build/typecheck/combrl/
	for layer in envs planners rl evaluation; do ln -s $(CURDIR)/$$layer build/typecheck/combrl/$$layer; done
	cd build/typecheck && $(CURDIR)/$(BIN)/mypy --config-file $(CURDIR)/pyproject.toml -p combrl

# The suite with every direct dependency at the bottom of its declared range, in a venv of its own.
LOWEST := .venv-lowest
test-lowest:
	$(PYTHON) -m venv $(LOWEST)
	$(LOWEST)/bin/pip install --quiet uv -c constraints.txt
	$(call UV_INSTALL,$(LOWEST)) torch==2.13.0
	$(call UV_INSTALL,$(LOWEST)) -e '.[all,test]' -c constraints-lowest.txt
	$(LOWEST)/bin/python -m pytest -q -n auto -p no:cacheprovider

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	$(BIN)/python benchmarks/env_throughput.py --out benchmarks/results/env_throughput.json
	$(BIN)/python benchmarks/planner_speed.py --out benchmarks/results/planners.json
	$(BIN)/python benchmarks/scripted_scores.py --out benchmarks/results/scripted.json
	$(BIN)/python benchmarks/tsptw_exact.py --out benchmarks/results/tsptw_exact.json
	$(BIN)/python benchmarks/evaluation_speed.py --out benchmarks/results/evaluation.json
	$(BIN)/python benchmarks/training.py --updates 2 --out benchmarks/results/training.json
	$(BIN)/python benchmarks/training.py --updates 2 --methods ppo-0.99 fixed-skills diayn options \
		xy-goals zone-goals tsp-solver --out benchmarks/results/training_hrl.json

clean:
	rm -rf $(VENV) $(LOWEST) build *.egg-info
