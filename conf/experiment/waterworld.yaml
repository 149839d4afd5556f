# @package _global_
# The REINFORCEjs WaterWorld demo: continuing task, +1 / -1 only; reward per step is its figure. The DQN's recipe
# for it is conf/recipe/dqn/waterworld.yaml, which `scenario=waterworld` picks too.
defaults:
  - override /scenario: waterworld
  - override /reward: sparse
