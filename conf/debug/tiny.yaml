# @package _global_
# A tiny run: `qnav train debug=tiny` goes through every stage of a real one (the collector process, updates,
# checkpoints, MLflow, the brain and its final evaluation) in seconds. It shows that everything works, not what
# qnav learns. `make smoke` and every test that trains through the command use it; a test that needs other values
# overrides them after it and says why. A value override wins over any config group, this one too: under
# `qnav tune`, whose space fixes algo.total_frames, name the frames again: train=[debug=tiny,algo.total_frames=3072].
algo:
  total_frames: 3072
  warmup_frames: 512
  batch_size: 64
  updates_per_batch: 2
collector:
  num_envs: 8
  frames_per_batch: 256
  compile_sim: false  # eager ticks: a tiny run's few ticks cost less than building the compiled world
  # collector.workers stays the default (1): the worlds are stepped in a collector process, as in a real run
eval:
  num_envs: 4
  steps: 50
  seeds: [0, 1]
scenario:
  max_steps: 100  # whole episodes: the final evaluation runs on past its window for at most 100 ticks
progress: false
