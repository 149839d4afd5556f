# CI's check that learning happens (tests/test_learning.py): a few minutes of training on an easy world, in
# which touching an obstacle costs 3 targets, against random and the greedy chaser (which ignores obstacles),
# paired over 3 training seeds on report seeds. It checks the learner, not a published recipe.
name: learning_check
train:
  - scenario.layout=open
  - scenario.n_targets=10
  - scenario.n_obstacles=20
  - scenario.reward.obstacle=-3
  - algo.total_frames=300000
  - collector.compile_sim=false  # 2048-frame batches of eager ticks cost less than a build
  - eval.seeds=[0]
  - eval.num_envs=16
  - eval.steps=200
  - progress=false
arms:
  dqn: []
baselines: [random, greedy]
train_seeds: [0, 1, 2]
ceiling: false
metrics: [reward_per_step, targets_per_1k, contacts_per_1k]
