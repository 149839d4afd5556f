# The paper's Algorithm 1: Q-learning with a table over a coarse discretisation of the laser (a baseline).
defaults:
  - schema
  - _self_
name: tabular_q
kind: tabular_q
gamma: 0.9
alpha: 0.1
total_frames: 2000000
