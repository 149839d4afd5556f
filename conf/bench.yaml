# `qnav bench`: env-steps per second of the raw simulator and the TorchRL env, per preset and batch size.
defaults:
  - bench_schema
  - hydra: default
  - _self_
