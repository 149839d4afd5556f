# `qnav demo`: step a few worlds with a random policy (or `brain=pretrained:dynamic`), write demo.png and demo.gif into the run dir.
defaults:
  - demo_schema
  - hydra: default
  - scenario: dynamic
  - reward: null  # null: the scenario's own reward; or paper, sparse, safety
  - _self_
