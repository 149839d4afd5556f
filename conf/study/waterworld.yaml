# The REINFORCEjs WaterWorld demo (experiment=waterworld) over 3 training seeds, against every baseline, at the
# steady state of docs/metrics.md.
name: waterworld
arms:
  dqn: [experiment=waterworld]
baselines: [potential_field, greedy, random]
train_seeds: [0, 1, 2]
scenarios: [waterworld]
ceiling: true  # the privileged planner (its row: the headroom at steady state), over each report seed's 10k-tick burn-in
