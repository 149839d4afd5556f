# @package scenario.reward
# The paper's reward: +1 per target, -1 per obstacle contact, and a penalty inside the safety distance.
defaults:
  - schema
  - _self_
target: 1.0
obstacle: -1.0
safety_penalty: 0.1
