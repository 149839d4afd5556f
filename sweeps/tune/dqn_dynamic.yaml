# Which discount, learning rate, exploration schedule and topology catch the most targets for the fewest
# contacts in the dynamic office? `qnav tune space=dqn_dynamic n_trials=30`; rerun to add trials.
study: dqn_dynamic
direction: maximize
objective:
  metric: targets_per_1k
  penalties: {contacts_per_1k: 2.0}  # a contact costs two targets
overrides: [scenario=dynamic, algo.total_frames=1000000]
params:
  algo.gamma: {type: float, low: 0.8, high: 0.995}
  algo.lr: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  algo.hard_every: {type: int, low: 100, high: 2000, log: true}
  epsilon: {type: categorical, choices: [linear, exponential]}
  network: {type: categorical, choices: [paper_linear, mlp, dueling]}
