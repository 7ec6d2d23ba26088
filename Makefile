# Quick start: `make run` (set up, then run the main job) and `make test` (set up, then run the tests).
# `make run` is `tavi run` with its defaults (tavi.learner.config.TrainConfig); `make run-paper` with the paper's
# DrQ-v2 learner.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
TASK ?= sponge_flipping
# Installed before the package so that its `torch>=2.1` requirement is already met. Where a CPU wheel of 2.13.0
# lies in pip's local index (as on the project's machines) pip takes it; elsewhere pip takes PyPI's default build
# (CUDA on Linux). Override for another build, e.g. make setup TORCH_SPEC="torch==2.14.1".
TORCH_SPEC ?= torch==2.13.0
export MUJOCO_GL ?= egl

.PHONY: setup run run-paper test bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q "$(TORCH_SPEC)"
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

setup: $(VENV)/.installed

run: setup
	$(VENV)/bin/tavi run --task $(TASK) --out runs/$(TASK)

run-paper: setup
	$(VENV)/bin/tavi run --task $(TASK) --out runs/$(TASK)_paper --learner drqv2 --arm-offset-window episode

test: setup
	$(PY) -m pytest

bench: setup
	$(VENV)/bin/tavi bench sim --task sponge_flipping --json
	$(VENV)/bin/tavi bench sim --task peg_insertion --json
	$(VENV)/bin/tavi bench preprocess --json
	$(VENV)/bin/tavi encoder bench --json
	$(VENV)/bin/tavi bench learner --env Pendulum-v1 --steps 20000 --json

clean:
	rm -rf $(VENV) runs
