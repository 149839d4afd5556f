# @package _global_
# How does training fare as the office gets more crowded and its obstacles faster? (3 x 3 = 9 jobs)
# qnav train -m +sweep=scenario_scale; each job is evaluated on the scenario it trained in.
algo:
  total_frames: 1000000
hydra:
  sweeper:
    params:
      scenario.n_obstacles: 10,25,40
      scenario.object_speed: 1.0,2.5,4.0
