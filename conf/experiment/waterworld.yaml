# @package _global_
# The REINFORCEjs WaterWorld demo: continuing task, +1 / -1 only; reward per step is its figure.
defaults:
  - override /scenario: waterworld
  - override /reward: sparse
  - override /network: mlp
algo:
  gamma: 0.9
