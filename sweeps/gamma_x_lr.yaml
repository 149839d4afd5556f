# @package _global_
# Which discount and learning rate learn best on the default budget's first million frames? (3 x 3 = 9 jobs)
# qnav train -m +sweep=gamma_x_lr
algo:
  total_frames: 1000000
hydra:
  sweeper:
    params:
      algo.gamma: 0.9,0.95,0.99
      algo.lr: 1e-4,5e-4,2e-3
