# The REINFORCEjs WaterWorld demo (experiment=waterworld) over 3 training seeds, against every baseline, at the
# steady state of docs/metrics.md.
name: waterworld
arms:
  dqn: [experiment=waterworld]
baselines: [potential_field, greedy, random]
train_seeds: [0, 1, 2]
scenarios: [waterworld]
ceiling: false  # the privileged planner's eager ticks over the 10k-tick burn-in: about 45 minutes on 2 cores
