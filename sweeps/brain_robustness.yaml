# @package _global_
# How robust is one trained brain to more and faster obstacles than it met in training? (4 x 4 = 16 jobs)
# qnav evaluate -m +sweep=brain_robustness brain=outputs/train/<run>/brain   (or brain=runs:/<run id>/brain)
seeds: [0, 1, 2]
hydra:
  sweeper:
    params:
      scenario.n_obstacles: 10,25,40,50
      scenario.object_speed: 0.0,1.25,2.5,5.0
tracking:
  sweep_metric: contacts_per_1k
  sweep_goal: minimize
