# @package _global_
# Paper Section 3, experiment 1: the literal settings (152-264-250-4 log-sigmoid net, SGD lr 0.005,
# gamma 0.9, epsilon 0.2, squared error, hard target copies) in the stationary scenario.
defaults:
  - override /scenario: stationary
  - override /reward: paper
  - override /network: paper
  - override /epsilon: constant
  - override /algo: paper
  - override /shaping: none
eval:
  scenarios: [stationary, dynamic]
