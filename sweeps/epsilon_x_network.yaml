# @package _global_
# Which exploration schedule suits which Q-network topology? (3 x 4 = 12 jobs)
# qnav train -m +sweep=epsilon_x_network [hydra/launcher=joblib] [algo.total_frames=5000000]
algo:
  total_frames: 1000000  # a screening budget; the default run trains 5M
hydra:
  sweeper:
    params:
      epsilon: constant,linear,exponential
      network: paper,paper_linear,mlp,dueling
