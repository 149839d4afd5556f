# @package _global_
# The REINFORCEjs WaterWorld demo: continuing task, +1 / -1 only; reward per step is its figure.
# The defaults' network (dueling ReLU 256-256) and gamma 0.98, in 2M frames: docs/results/agent.md, "WaterWorld".
# The brain is a moving average of the weights (agent.md, "WaterWorld, 2026-12-21"): the same reward, less poison.
defaults:
  - override /scenario: waterworld
  - override /reward: sparse
algo:
  total_frames: 2000000
  ema_decay: 0.9995  # the brain: an average of the online weights with a half-life of ~1,400 updates
