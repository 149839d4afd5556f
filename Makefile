# One command each: `make train` (the main job) and `make test`. Both build the environment first.
# A plain `torch` requirement would pull a multi-GB CUDA build: torch 2.13.0 (CPU) is installed first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup train demo bench paper paper-report test test-slow lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0  # the CPU build; a plain `torch` requirement would pull CUDA
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

setup: $(STAMP)

train: $(STAMP)
	$(BIN)/qnav train $(ARGS)

demo: $(STAMP)
	$(BIN)/qnav demo $(ARGS)

bench: $(STAMP)
	$(BIN)/qnav bench $(ARGS)

# The paper's two experiments (its literal settings), then the report of brains vs baselines in docs/results.
paper: $(STAMP)
	$(BIN)/qnav train experiment=paper_stationary hydra.run.dir=outputs/paper/paper_stationary
	$(BIN)/qnav train experiment=paper_dynamic hydra.run.dir=outputs/paper/paper_dynamic
	$(BIN)/qnav train algo=tabular_q hydra.run.dir=outputs/paper/tabular_q
	$(MAKE) paper-report

# The report alone, from the brains `make paper` trained.
paper-report: $(STAMP)
	$(BIN)/qnav report +brains.paper_stationary=outputs/paper/paper_stationary/brain \
		+brains.paper_dynamic=outputs/paper/paper_dynamic/brain +tables.tabular_q=outputs/paper/tabular_q/tabular_q $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest -q $(ARGS)

test-slow: $(STAMP)
	$(BIN)/python -m pytest -q -m slow $(ARGS)

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) outputs/* multirun
