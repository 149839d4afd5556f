# @package scenario.reward
# A stronger safety penalty (k = 0.5) for sweeps of the safety weight.
defaults:
  - schema
  - _self_
target: 1.0
obstacle: -1.0
safety_penalty: 0.5
