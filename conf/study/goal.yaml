# The goal task (docs/goal.md) on both goal presets: the goal brain (experiment=goal_local: it steers by waypoints
# and reads the goal inputs) over 3 training seeds, with its path as it trained and under the dynamic window's
# shield, against the path alone, the potential field on the path, A* + DWA and the privileged oracle (it plans on
# the simulator's state: an upper reference). What `make goal-report` judged on development seeds, as a study.
name: goal
arms:
  goal_local: [experiment=goal_local]  # judged with its own planner: waypoint
planners:  # the same brains, judged with another planner as well: goal_local+shield, goal_local+shield+map
  shield: [planner.mode=shield]
  shield+map: [planner.mode=shield, planner.map_obstacles=true]
baselines: []
methods:
  path_follow: [planner.mode=follow]
  potential_field+waypoint: [policy=potential_field, planner.mode=waypoint]
  potential_field+shield: [policy=potential_field, planner.mode=shield]
  astar+dwa: [planner.mode=dwa]
  astar+dwa+map: [planner.mode=dwa, planner.map_obstacles=true]
  oracle: [planner.mode=oracle]
train_seeds: [0, 1, 2]
scenarios: [office_goal_static, office_goal_dynamic]
metrics: [success_rate, collision_rate, spl, time_to_goal, reward_per_step]
