# @package _global_
# The DQN's recipe for the WaterWorld preset (`qnav train scenario=waterworld`, `experiment=waterworld`): the
# defaults' network (dueling ReLU 256-256) and gamma 0.98 in a quarter of their frames. How each value was found:
# docs/results/agent.md, "WaterWorld".
algo:
  total_frames: 2000000
  ema_decay: 0.9995  # the brain: an average of the online weights (half-life ~1,400 updates), the same reward with
  # less poison
