# The original REINFORCEjs WaterWorld, number for number: open 700 x 500 box, 50 items of random type,
# clamped borders, trickle refill and ageing, the demo's eyes and item test, raw velocities, +1 / -1 only.
defaults:
  - schema
  - _self_
name: waterworld
layout: open
boundary: clamp
n_targets: null
n_obstacles: null
n_objects: 50
target_fraction: 0.5
random_types: true
object_speed: 2.5
spawn_margin: 10.0
robot_start: [300.0, 300.0]
obstacle_contact: respawn
respawn: waterworld
max_steps: null
sensor:
  angle_step: 0.21
  direction: sin_cos
  circle_range: waterworld
  normalize_velocity: false
reward:
  safety_penalty: 0.0
