# The goal task (issue 6): start at a random free pose, reach a goal out of sight (through a doorway) within
# 500 steps among 20 obstacles moving at up to 2.5 px per tick and axis; contact ends the episode.
defaults:
  - schema
  - _self_
name: office_goal_dynamic
layout: office
task: goal
n_targets: 0
n_obstacles: 20
object_speed: 2.5
obstacle_contact: terminate
respawn: immediate
max_steps: 500
goal_tolerance: 10.0
goal_min_distance: 250.0
goal_behind_wall: true
reward:
  safety_penalty: 0.1
  goal: 1.0
  progress: 0.002  # per px gained toward the shown target: about +1 over a typical path
