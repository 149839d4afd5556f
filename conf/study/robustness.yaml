# How the defaults' brains (the dynamic study's 3 training seeds, reused: trained_in) and the baselines degrade
# when the world departs from training: more obstacles and faster objects (the brain_robustness sweep's axes), a
# robot's sensing (laser noise, dropped rays, action latency) and obstacles that walk like people (docs/world.md).
# Every variant is the dynamic preset with one change; the privileged ceiling is left out (its eager planner costs
# minutes per scenario).
name: robustness
trained_in: dynamic
arms:
  dqn: []
baselines: [potential_field, greedy]
train_seeds: [0, 1, 2]
ceiling: false
scenarios: [dynamic]
variants:
  obstacles_40: [scenario.n_obstacles=40]
  objects_fast: [scenario.object_speed=5]  # targets and obstacles twice as fast (sensed speeds scale with it)
  laser_noise_10: [scenario.sensor.range_noise=10]  # std 10 world units on a 120-unit laser
  rays_dropped_20pct: [scenario.sensor.drop_prob=0.2]
  latency_2: [scenario.action_latency=2]  # the action applied is the one chosen 2 ticks earlier
  crowd: [scenario.obstacle_motion=social_force]  # obstacles that walk like people (docs/world.md)
