# Dueling head: Q = V(s) + A(s, a) - mean_a A(s, a), over a ReLU MLP body.
defaults:
  - schema
  - _self_
name: dueling
hidden: [256, 256]
activation: relu
output: identity
head: dueling
