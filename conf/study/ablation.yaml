# Each lever of the defaults turned off, in the 5-minute budget, over 3 training seeds on dynamic.
name: ablation
train: [algo.total_frames=2000000]
arms:
  defaults: []
  paper_network: [network=paper_linear]
  unshaped: [shaping=none]
  one_step: [algo.n_step=1]
  replay_ratio_1: [algo.updates_per_batch=4]  # 1 sample a frame, not 3
baselines: [potential_field]
train_seeds: [0, 1, 2]
scenarios: [dynamic]
