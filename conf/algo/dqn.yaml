# DQN (the paper's Algorithm 2, with the field's usual stabilisers); every field is an override: algo.lr=5e-4.
defaults:
  - schema
  - _self_
name: dqn
