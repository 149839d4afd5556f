# A multirun is one MLflow parent run with a child run per job (qnav/cli/sweep.py): the sweepable commands
# (`qnav train`, `qnav evaluate`) list this file as `override hydra/callbacks: sweep`.
sweep:
  _target_: qnav.cli.sweep.SweepCallback
  command: ${hydra.job.config_name}
