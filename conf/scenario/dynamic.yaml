# Paper experiment 2: office layout, 50 moving objects (25 targets, 25 obstacles, per-axis speed up to 2.5).
defaults:
  - schema
  - _self_
name: dynamic
layout: office
n_targets: 25
n_obstacles: 25
object_speed: 2.5
obstacle_contact: terminate
respawn: immediate
max_steps: 1000
reward:
  safety_penalty: 0.1
