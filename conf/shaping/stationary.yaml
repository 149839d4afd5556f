# The stationary preset's training shaping (`qnav train scenario=stationary`; training only, the evaluation scores
# the preset's reward): docs/results/agent.md, "Stationary". Without the idle cost a greedy robot can stop for
# good, pressed against a wall or hovering beside a still obstacle, in a world that no longer changes.
safety_scale: 10.0  # x the preset's graded safety penalty (0.1 -> 1.0)
safety_step: 0.3  # a flat cost per step inside the safety distance
obstacle_scale: 5.0  # x the cost of a contact (-1 -> -5)
idle_step: 0.05  # a cost per step that ends slower than reward.idle_speed (2 px per tick)
