# @package _global_
# Which A* + DWA settings reach the goal most often on both goal presets? (2 x 3 x 2 x 2 = 24 jobs)
# qnav evaluate -m +sweep=dwa_goal, on the tuner's seeds 100-102 (never a report's); docs/results/dwa_tuning.md.
planner:
  mode: dwa
num_envs: 32
steps: 500
seeds: [100, 101, 102]
record_steps: 50
gif_every: 50
compile_sim: true
progress: false
tracking:
  experiment: qnav-tune-dwa
  sweep_metric: success_rate
  sweep_goal: maximize
hydra:
  sweeper:
    params:
      scenario: office_goal_static,office_goal_dynamic
      planner.dwa.heading: 0.5,1.0,2.0
      planner.dwa.margin: 2.0,6.0
      planner.dwa.max_speed: 0.7,1.0
