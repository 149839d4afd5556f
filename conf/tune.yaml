# `qnav tune`: an Optuna study (TPE sampler, median pruner on interim evaluations) over a search space of
# sweeps/tune/<space>.yaml. Each trial is a `qnav train` run, a child of the study's MLflow parent run; the study
# lives in sqlite:///outputs/optuna.db, so rerunning the same command adds the trials still missing. Workers
# sharing one study: `qnav tune -m hydra/launcher=joblib worker='range(2)'` (or hydra/launcher=slurm).
defaults:
  - tune_schema
  - hydra: default
  - space: dqn_dynamic
  - tracking: default
  - _self_

hydra:
  run:
    dir: outputs/tune/${space.study}/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
  sweep:  # `qnav tune -m worker='range(4)'`: the workers of one study, each a job of any launcher
    dir: outputs/tune/${space.study}/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
    subdir: worker_${worker}
  callbacks:
    study:
      _target_: qnav.cli.tune.StudyCallback
