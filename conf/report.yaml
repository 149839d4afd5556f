# `qnav report`: the paper's Section 3 as a table: each brain (+brains.<label>=<location>) and each baseline
# evaluated on each scenario, with Fig. 5, trajectories and GIFs, written to `output` and logged to MLflow.
defaults:
  - report_schema
  - hydra: default
  - tracking: default
  - _self_
