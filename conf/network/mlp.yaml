# A plain MLP; hidden sizes and activation are fields, e.g. network.hidden=[512,256] network.activation=tanh.
defaults:
  - schema
  - _self_
name: mlp
hidden: [256, 256]
activation: relu
output: identity
