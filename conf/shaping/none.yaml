# No shaping: the scenario's own reward while training (the paper's experiments, the goal task's local policy).
safety_scale: 1.0
safety_step: 0.0
obstacle_scale: 1.0
wall_step: 0.0
idle_step: 0.0
