"""A training run, as `qnav train` and each trial of `qnav tune` start it.

- `qnav.training.config`: its settings, `TrainConfig` (the groups of conf/train.yaml);
- `qnav.training.loop`: the DQN loop on `qnav.agents.dqn`'s builders (collect, store, update, log, checkpoint);
- `qnav.training.checkpoint`: what a run carries on with, written and read back in one place (`Checkpoint`);
- `qnav.training.run`: the MLflow run around it (or around the paper's Q-table), the brain's final evaluation
  and provenance: `run_training`.

The package sits above `qnav.tracking` and `qnav.eval` (a run is tracked and evaluated) and below `qnav.cli`.
Importing it imports nothing: `qnav.training.config` stays light for the command-line schema.
"""
