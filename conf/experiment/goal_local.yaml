# @package _global_
# A goal-aware local policy: the planner's waypoint as three more inputs (its bearing's cos and sin,
# its distance / the diagonal; scenario.sensor.goal_inputs) besides the laser's beacon, trained on waypoints in
# the dynamic goal preset and evaluated on both. `scenario=office_goal_static` trains on the still one.
defaults:
  - override /scenario: office_goal_dynamic
  - override /shaping: none  # trained on the scenario's own reward
scenario:
  sensor:
    goal_inputs: true
  reward:
    progress: 0.005  # per px gained toward the waypoint: about +3 over a typical path
    safety_penalty: 0.05
planner:
  mode: waypoint
algo:
  total_frames: 5000000
eval:
  scenarios: [office_goal_static, office_goal_dynamic]
