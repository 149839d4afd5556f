# `qnav evaluate`: a brain (brain=<folder | runs:/<id>/brain>) or a baseline (policy=random|greedy|potential_field)
# on any scenario and override; every figure of metrics.md with 95% intervals, logged to MLflow.
defaults:
  - evaluate_schema
  - hydra: default
  - scenario: dynamic
  - reward: null
  - tracking: default
  - _self_

hydra:
  callbacks:  # a multirun is one MLflow parent run with a child run per job (qnav/cli/sweep.py)
    sweep:
      _target_: qnav.cli.sweep.SweepCallback
      command: evaluate
