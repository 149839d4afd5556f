# @package _global_
# The stationary preset's training recipe (`qnav train scenario=stationary`; `shaping=none` drops all of it):
# docs/results/agent.md, "Stationary". The shaping is for training only: the evaluation scores the preset's reward.
# Without the idle cost a greedy robot can stop for good, pressed against a wall or hovering beside a still
# obstacle, in a world that no longer changes. The squared TD error (not smooth L1) lets the rare contact behind
# a target, hidden until the target is caught, weigh what it costs. 7M frames (not 8M): BENCHMARKS.md, session 14.
# The brain is a moving average of the weights (agent.md, "Stationary, 2026-12-21"): a third more reward.
shaping:
  safety_scale: 10.0  # x the preset's graded safety penalty (0.1 -> 1.0)
  safety_step: 0.6  # a flat cost per step inside the safety distance
  obstacle_scale: 5.0  # x the cost of a contact (-1 -> -5)
  idle_step: 0.1  # a cost per step that ends slower than reward.idle_speed (2 px per tick)
algo:
  loss: l2
  total_frames: 7000000  # 10-12 min of training at 9.5-11.4k frames/s; 17-18 min on a host at 6.3-6.9k
  ema_decay: 0.9995  # the brain: an average of the online weights with a half-life of ~1,400 updates
