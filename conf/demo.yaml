# `qnav demo`: step a few worlds with a random policy (or `brain=pretrained:dynamic`), write demo.png and demo.gif into the run dir.
defaults:
  - demo_schema
  - scenario: dynamic
  - reward: null  # null: the scenario's own reward; or paper, sparse, safety
  - _self_

hydra:
  run:
    dir: outputs/demo/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
  job:
    chdir: false
