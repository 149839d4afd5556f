# @package _global_
# Paper Section 3, experiment 2: the literal settings in the dynamic scenario (50 moving objects).
defaults:
  - override /scenario: dynamic
  - override /reward: paper
  - override /network: paper
  - override /epsilon: constant
  - override /algo: paper
  - override /shaping: none
eval:
  scenarios: [stationary, dynamic]
