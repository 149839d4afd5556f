# The paper's fixed exploration rate, epsilon = 0.2.
defaults:
  - schema
  - _self_
name: constant
schedule: constant
start: 0.2
end: 0.2
