# @package _global_
# The DQN's recipe for the stationary preset: everything `qnav train scenario=stationary` changes from the
# defaults (conf/train.yaml picks conf/recipe/<algo>/<scenario>.yaml; `~recipe` drops it). How each value was found:
# docs/results/agent.md, "Stationary".
shaping:  # training only: the final evaluation scores the preset's own reward (`shaping=none` drops these)
  safety_scale: 10.0  # x the preset's graded safety penalty (0.1 -> 1.0)
  safety_step: 0.6  # a flat cost per step inside the safety distance
  obstacle_scale: 5.0  # x the cost of a contact (-1 -> -5)
  # a cost per step that ends slower than reward.idle_speed: without it a greedy robot can stop for good, pressed
  # against a wall or hovering beside a still obstacle, in a world that no longer changes
  idle_step: 0.1
algo:
  loss: l2  # the squared TD error, not smooth L1: the rare contact behind a target, hidden until the target is
  # caught, weighs what it costs
  total_frames: 7000000  # not the defaults' 8M: 7M reach the same results in less time (docs/results/agent.md)
  ema_decay: 0.9995  # the brain: an average of the online weights (half-life ~1,400 updates), a third more reward
