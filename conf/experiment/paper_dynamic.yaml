# @package _global_
# Paper Section 3, experiment 2: the literal settings in the dynamic scenario (50 moving objects).
defaults:
  - override /scenario: dynamic
  - override /reward: paper
  - override /network: paper
  - override /epsilon: constant
algo:
  optimizer: sgd
  lr: 0.005
  gamma: 0.9
  # not in the paper: qnav's defaults before 2026-12-15, kept for its results
  batch_size: 256
  updates_per_batch: 8
  n_step: 1
  total_frames: 5000000
  loss: l2
  double_dqn: false
  grad_clip: null
shaping:
  safety_scale: 1.0
eval:
  scenarios: [stationary, dynamic]
