# The stationary preset with its own recipe (conf/recipe/dqn/stationary.yaml) over 3 training seeds, against every
# baseline.
name: stationary
arms:
  dqn: [scenario=stationary]
baselines: [potential_field, greedy, random]
train_seeds: [0, 1, 2]
scenarios: [stationary]
