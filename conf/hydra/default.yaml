# Hydra's settings for every command (each primary config lists `hydra: default`): a run dir per command and
# run, multiruns under outputs/ too, and no chdir (qnav resolves paths from where it was started).
run:
  dir: outputs/${hydra.job.config_name}/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
sweep:
  dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}-${qnav_run_id:}
  subdir: ${hydra.job.num}
job:
  chdir: false
