# The paper's BPNN, literally: 152-264-250-4, log-sigmoid hidden layers and a log-sigmoid output (Q in (0, 1)).
defaults:
  - schema
  - _self_
name: paper
hidden: [264, 250]
activation: logsig
output: sigmoid
