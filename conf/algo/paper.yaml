# The paper's Q-learning (Section 3): SGD at 0.005, gamma 0.9, squared error, no double DQN, one-step targets.
# Not in the paper: the replay ratio and budget, those qnav's paper results were trained with (kept so they stand).
defaults:
  - schema
  - _self_
name: dqn
optimizer: sgd
lr: 0.005
gamma: 0.9
loss: l2
double_dqn: false
grad_clip: null
n_step: 1
batch_size: 256
updates_per_batch: 8
total_frames: 5000000
