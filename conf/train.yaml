# `qnav train`: DQN on the batched world with TorchRL collectors and DQNLoss, tracked in MLflow.
defaults:
  - train_schema
  - hydra: default
  - _self_  # before the groups: this file's values are defaults that the groups and experiments override
  - scenario: dynamic
  - reward: null  # null: the scenario's own reward; or paper, sparse, safety
  - network: dueling  # ReLU 256-256 with a dueling head (paper_linear: the paper's topology, a linear output)
  - epsilon: linear
  - algo: dqn
  - collector: default
  - tracking: default
  # a preset's own training recipe for the algorithm, everything it changes from the defaults:
  # conf/recipe/<algo>/<scenario>.yaml (e.g. recipe/dqn/stationary.yaml); `~recipe` drops it
  - optional recipe: ${algo}/${scenario}
  - shaping: null  # shaping=none: train on the scenario's own reward, whatever the recipe shapes
  - experiment: null
  - debug: null  # debug=tiny: every stage in seconds (conf/debug/tiny.yaml), after the experiment it shrinks
  - override hydra/callbacks: sweep  # a multirun: one MLflow parent run, a child per job

shaping:  # training only: the final evaluation and every report score the scenario's own reward
  safety_scale: 3.0  # x the scenario's safety penalty (dynamic: 0.1 -> 0.3); 1 (or shaping=none): unshaped

eval:
  scenarios: ["${scenario.name}"]  # where the brain is evaluated at the end (child runs); e.g. [stationary,dynamic]
