# The paper's topology with a linear output, so Q can be negative (rewards are -1 / +1).
defaults:
  - schema
  - _self_
name: paper_linear
hidden: [264, 250]
activation: logsig
output: identity
