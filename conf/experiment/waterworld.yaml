# @package _global_
# The REINFORCEjs WaterWorld demo: continuing task, +1 / -1 only; reward per step is its figure.
# The defaults' network (dueling ReLU 256-256) and gamma 0.98, in 2M frames: docs/results/agent.md, "WaterWorld".
defaults:
  - override /scenario: waterworld
  - override /reward: sparse
algo:
  total_frames: 2000000
