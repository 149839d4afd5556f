# @package _global_
# Paper Section 3, experiment 1: the literal settings (152-264-250-4 log-sigmoid net, SGD lr 0.005,
# gamma 0.9, epsilon 0.2, squared error, hard target copies) in the stationary scenario.
defaults:
  - override /scenario: stationary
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
