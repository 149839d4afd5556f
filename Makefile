# One command each: `make train` (the main job) and `make test`. Both build the environment first.
# A plain `torch` requirement would pull a multi-GB CUDA build: torch (TORCH below: CPU or CUDA) is installed first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev
# torch: where nvidia-smi lists a GPU, PyPI's torch 2.14.1 (a CUDA build on Linux), the version torchrl 0.14.1's C++
# extension is built against; elsewhere the CPU build of 2.13.0. `make setup TORCH=...` picks another.
TORCH ?= $(shell nvidia-smi -L 2>/dev/null | grep -q '^GPU' && echo torch==2.14.1 || echo torch==2.13.0)

SMOKE := debug=tiny tracking.experiment=qnav-smoke hydra.run.dir=outputs/smoke

.PHONY: setup train smoke demo bench brains results headline paper paper-report goal goal-report test test-fast test-slow test-cluster lint clean

# Two stamps: the platform (what `make train` and the other commands need), then the extras the tests also use
# (SB3, ONNX export, pytest, ruff). The light core alone is `pip install qnav`.
$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q $(TORCH)
	$(BIN)/pip install -q -e ".[platform]"
	touch $(STAMP)

$(DEV_STAMP): $(STAMP)
	$(BIN)/pip install -q -e ".[platform,sb3,export,dev]"
	touch $(DEV_STAMP)

setup: $(DEV_STAMP)

train: $(STAMP)
	$(BIN)/qnav train $(ARGS)

# The whole pipeline on the tests' tiny run (conf/debug/tiny.yaml): it shows that everything works, not what qnav
# learns.
smoke: $(STAMP)
	rm -rf outputs/smoke
	$(BIN)/qnav train $(SMOKE) $(ARGS)

demo: $(STAMP)
	$(BIN)/qnav demo $(ARGS)

bench: $(STAMP)
	$(BIN)/qnav bench $(ARGS)

# The brains qnav ships (`brain=pretrained:<name>`): training seed 0 of the dynamic, stationary and waterworld
# studies (the defaults on each preset: dynamic's is `make train`'s), so each shipped brain is one of the seeds
# its published table reports. `make results` trains them (or reuses what it has of the same commit); each
# brain.json holds its provenance, and tests/test_shipped_brains.py refuses one from a dirty tree or an old recipe.
SHIPPED := dynamic stationary waterworld
brains: $(STAMP)
	$(MAKE) results STUDIES="$(SHIPPED)"
	for name in $(SHIPPED); do \
		rm -rf qnav/brains/$$name && mkdir -p qnav/brains/$$name && \
		cp outputs/study/$$name/train/dqn/s0/brain/brain.json outputs/study/$$name/train/dqn/s0/brain/brain.safetensors \
			qnav/brains/$$name/ || exit 1; \
	done

# Every published comparison, regenerated: each study of conf/study/ trained and judged on the report seeds
# (docs/metrics.md), its report copied into docs/results/studies/<study>. From a clean commit only, since each
# report names the commit that made it. About 5-6 hours on this 2-core machine (docs/results/README.md says
# how long each took); a study resumes where it stopped, so the
# target may be run again in several sittings (STUDIES= picks some: make results STUDIES="dynamic ablation").
# Clean means the code (qnav.tracking.CODE_PATHS): reports written into docs/ and a commit of them alone keep a
# study's finished runs, which are matched by that code's version.
CODE := qnav conf sweeps pyproject.toml
STUDIES ?= dynamic robustness stationary waterworld ablation goal generalisation  # robustness judges dynamic's brains: after it
results: $(STAMP)
	@git diff --quiet HEAD -- $(CODE) || (echo "make results: commit or stash your changes to $(CODE) first (a report names its commit)" >&2; exit 2)
	for study in $(STUDIES); do \
		$(BIN)/qnav study study=$$study output=docs/results/studies/$$study $(ARGS) || exit 1; \
	done
	$(MAKE) headline

# The published tables (the README's headline, docs/results' index), rendered from the reports in docs/results/studies
# (docs/results/headline.yaml says which cell comes from where); tests/test_headline.py fails if a file differs from them.
headline: $(STAMP)
	$(BIN)/python -m qnav.eval.headline

# The paper's two experiments (its literal settings), then the report of brains vs baselines in docs/results.
paper: $(STAMP)
	$(BIN)/qnav train experiment=paper_stationary hydra.run.dir=outputs/paper/paper_stationary
	$(BIN)/qnav train experiment=paper_dynamic hydra.run.dir=outputs/paper/paper_dynamic
	$(BIN)/qnav train algo=tabular_q hydra.run.dir=outputs/paper/tabular_q
	$(MAKE) paper-report

# The report alone, from the brains `make paper` trained.
paper-report: $(STAMP)
	$(BIN)/qnav report +brains.paper_stationary=outputs/paper/paper_stationary/brain \
		+brains.paper_dynamic=outputs/paper/paper_dynamic/brain +tables.tabular_q=outputs/paper/tabular_q/tabular_q \
		compile_sim=true $(ARGS)

# The goal task: a chase brain (the default run) and a goal brain (`experiment=goal_local`: waypoints and the goal
# inputs), then every way of combining the path with the action, the A* + DWA anchor and the privileged oracle (an
# upper bound, it reads the simulator's state), on both goal presets, into docs/results/goal.md (+ a GIF per
# method). About 25 min per training and 70 min for the report (22 evaluations) on this 2-core machine, shared
# with other work (2026-12-18).
GOAL := outputs/goal
CHASE_BRAIN ?= $(GOAL)/chase/brain
GOAL_BRAIN ?= $(GOAL)/goal_local/brain
# the report's own store: each run of goal-report starts it afresh
GOAL_STORE := tracking.tracking_uri=sqlite:///$(GOAL)/methods.db
GOAL_EVAL := num_envs=64 steps=1000 seeds=[0,1,2,3,4] compile_sim=true tracking.experiment=qnav-goal-methods $(GOAL_STORE)
goal: $(STAMP)
	$(BIN)/qnav train hydra.run.dir=$(GOAL)/chase
	$(BIN)/qnav train experiment=goal_local tracking.experiment=qnav-goal hydra.run.dir=$(GOAL)/goal_local
	$(MAKE) goal-report

goal-report: $(STAMP)
	mkdir -p $(GOAL) && rm -f $(GOAL)/methods.db
	for scenario in office_goal_static office_goal_dynamic; do \
		$(BIN)/qnav evaluate scenario=$$scenario planner.mode=follow $(GOAL_EVAL) \
			hydra.run.dir=$(GOAL)/$$scenario/path_follow && \
		$(BIN)/qnav evaluate scenario=$$scenario policy=potential_field planner.mode=waypoint $(GOAL_EVAL) \
			hydra.run.dir=$(GOAL)/$$scenario/potential_field+waypoint && \
		$(BIN)/qnav evaluate scenario=$$scenario policy=potential_field planner.mode=shield $(GOAL_EVAL) \
			hydra.run.dir=$(GOAL)/$$scenario/potential_field+shield && \
		$(BIN)/qnav evaluate scenario=$$scenario planner.mode=dwa $(GOAL_EVAL) \
			hydra.run.dir=$(GOAL)/$$scenario/astar+dwa && \
		$(BIN)/qnav evaluate scenario=$$scenario planner.mode=dwa planner.map_obstacles=true $(GOAL_EVAL) \
			"tracking.run_name=eval-astar+dwa+map-$$scenario" hydra.run.dir=$(GOAL)/$$scenario/astar+dwa+map && \
		$(BIN)/qnav evaluate scenario=$$scenario planner.mode=oracle $(GOAL_EVAL) \
			hydra.run.dir=$(GOAL)/$$scenario/oracle && \
		$(BIN)/qnav evaluate scenario=$$scenario brain=$(GOAL_BRAIN) scenario.sensor.goal_inputs=true \
			planner.mode=waypoint $(GOAL_EVAL) hydra.run.dir=$(GOAL)/$$scenario/brain+waypoint && \
		$(BIN)/qnav evaluate scenario=$$scenario brain=$(GOAL_BRAIN) scenario.sensor.goal_inputs=true \
			planner.mode=shield $(GOAL_EVAL) hydra.run.dir=$(GOAL)/$$scenario/brain+shield && \
		$(BIN)/qnav evaluate scenario=$$scenario brain=$(GOAL_BRAIN) scenario.sensor.goal_inputs=true \
			planner.mode=shield planner.map_obstacles=true $(GOAL_EVAL) "tracking.run_name=eval-brain+shield+map-$$scenario" \
			hydra.run.dir=$(GOAL)/$$scenario/brain+shield+map && \
		$(BIN)/qnav evaluate scenario=$$scenario brain=$(CHASE_BRAIN) planner.mode=arbitration $(GOAL_EVAL) \
			"tracking.run_name=eval-chase_brain+arbitration-$$scenario" hydra.run.dir=$(GOAL)/$$scenario/chase_brain+arbitration && \
		$(BIN)/qnav evaluate scenario=$$scenario brain=$(CHASE_BRAIN) planner.mode=waypoint $(GOAL_EVAL) \
			"tracking.run_name=eval-chase_brain+waypoint-$$scenario" hydra.run.dir=$(GOAL)/$$scenario/chase_brain+waypoint \
			|| exit 1; \
	done
	$(BIN)/qnav compare experiments=[qnav-goal-methods] "+tags={qnav.command: evaluate}" output=goal $(GOAL_STORE) \
		metrics=[success_rate,collision_rate,timeout_rate,time_to_goal,path_length,path_ratio,geodesic_speed,spl,collision_index_mean,safety_rate,shield_override_rate] \
		columns=[tags.mlflow.runName,tags.qnav.scenario] hydra.run.dir=$(GOAL)/compare
	mkdir -p docs/results/goal
	cp $(GOAL)/compare/goal.md docs/results/goal.md
	cp $(GOAL)/compare/goal.csv $(GOAL)/compare/goal.png docs/results/goal/
	printf '\n## One episode per method (world 0, seed 0)\n\n' >> docs/results/goal.md
	for scenario in office_goal_static office_goal_dynamic; do for run in $(GOAL)/$$scenario/*/; do \
		method=$$(basename $$run); cp $$run/episode.gif docs/results/goal/$$scenario-$$method.gif; \
		echo "- $$scenario, $$method: ![$$method](goal/$$scenario-$$method.gif)" >> docs/results/goal.md; \
	done; done

# Two test processes (pytest-xdist), one per core; a worker takes the next test when it is free (worksteal).
test: $(DEV_STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal $(ARGS)

# The fast tier, in one process: every test that neither starts a process of its own (`subprocess`: the qnav command,
# a probe) nor evaluates or trains at size (`heavy`), nor is slow or cluster.
test-fast: $(DEV_STAMP)
	$(BIN)/python -m pytest -q -m 'not slow and not cluster and not subprocess and not heavy' $(ARGS)

test-slow: $(DEV_STAMP)
	$(BIN)/python -m pytest -q -m slow $(ARGS)

# Sweeps and tuning through a real SLURM cluster (tests/test_cluster.py): munge, slurmctld and slurmd from a
# scratch configuration and an MLflow server, all started on this machine and stopped after. As root; installs
# Debian's slurm-wlm and munge when they are missing.
test-cluster: $(DEV_STAMP)
	@PATH="$$PATH:/usr/sbin:/sbin" command -v slurmctld >/dev/null || \
		(apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge)
	$(BIN)/python -m pytest -q -m cluster $(ARGS)

lint: $(DEV_STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check .

clean:
	rm -rf $(VENV) outputs/* multirun
