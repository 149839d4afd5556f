# A template for a question of your own: two recipes, 3 training seeds each, paired on the same report worlds.
#   qnav study study=two_recipes "study.arms.b=['algo.lr=2.5e-4']" study.name=lr_2.5e-4
# `qnav study --cfg job` prints the composed study; a rerun reuses every finished run of the same config and commit.
name: two_recipes
train: [algo.total_frames=2000000]
arms:
  a: []
  b: [algo.lr=1e-3]
baselines: [potential_field]
train_seeds: [0, 1, 2]
scenarios: [dynamic]
