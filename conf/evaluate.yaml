# `qnav evaluate`: a brain (brain=<folder | runs:/<id>/brain>) or a baseline (policy=random|greedy|potential_field)
# on any scenario and override; every figure of metrics.md with 95% intervals, logged to MLflow.
defaults:
  - evaluate_schema
  - hydra: default
  - scenario: dynamic
  - reward: null
  - tracking: default
  - _self_
  - override hydra/callbacks: sweep  # a multirun: one MLflow parent run, a child per job
