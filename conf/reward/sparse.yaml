# @package scenario.reward
# +1 per target, -1 per obstacle contact, nothing else (the WaterWorld demo's reward).
defaults:
  - schema
  - _self_
target: 1.0
obstacle: -1.0
safety_penalty: 0.0
