# `qnav ui`: the MLflow UI on 127.0.0.1 over the project's store (`port=5001`, `experiment=qnav-dynamic`).
defaults:
  - ui_schema
  - hydra: default
  - _self_

hydra:
  run:
    dir: outputs/ui
  output_subdir: null
