# Paper experiment 1: office layout, 60 stationary objects (30 targets, 30 obstacles), contact ends the episode.
defaults:
  - schema
  - _self_
name: stationary
layout: office
n_targets: 30
n_obstacles: 30
object_speed: 0.0
obstacle_contact: terminate
respawn: immediate
max_steps: 1000
reward:
  safety_penalty: 0.1
