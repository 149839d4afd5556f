# `qnav bench`: env-steps per second of the raw simulator and the TorchRL env, per preset and batch size.
defaults:
  - bench_schema
  - _self_

hydra:
  run:
    dir: outputs/bench/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
  job:
    chdir: false
