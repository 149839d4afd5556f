# The dynamic preset: `qnav train`'s defaults over 3 training seeds against every baseline and the paper's
# Q-table (the README's headline).
name: dynamic
arms:
  dqn: []
  tabular_q: [algo=tabular_q]
baselines: [potential_field, greedy, random]
train_seeds: [0, 1, 2]
scenarios: [dynamic]
