scenario:
  name: dynamic
  width: 700.0
  height: 500.0
  layout: office
  walls: []
  boundary: walls
  n_targets: 25
  n_obstacles: 25
  n_objects: null
  target_fraction: 0.5
  random_types: false
  object_radius: 10.0
  object_speed: 2.5
  object_collisions: false
  spawn_margin: 10.0
  robot_radius: 10.0
  accel: 1.0
  damping: 0.95
  wall_contact: stop
  robot_start: null
  obstacle_contact: terminate
  respawn: immediate
  max_steps: 1000
  safety_distance: 15.0
  refill_every: 10
  refill_prob: 0.25
  max_age: 5000
  age_check_every: 100
  age_removal_prob: 0.1
  random_initial_age: false
  sensor:
    n_rays: 30
    fov: 360.0
    angle_step: null
    direction: cos_sin
    max_range: 120.0
    circle_range: surface
    normalize_velocity: true
  reward:
    target: 1.0
    obstacle: -1.0
    safety_penalty: 0.1
    wall: 0.0
    step: 0.0
network:
  name: paper_linear
  hidden:
  - 264
  - 250
  activation: logsig
  output: identity
  head: plain
epsilon:
  name: linear
  schedule: linear
  start: 1.0
  end: 0.05
  frames: 500000
algo:
  name: dqn
  gamma: 0.9
  optimizer: adam
  lr: 0.001
  replay_capacity: 200000
  batch_size: 256
  updates_per_batch: 8
  warmup_frames: 10000
  target_update: hard
  hard_every: 250
  tau: 0.005
  double_dqn: true
  loss: smooth_l1
  grad_clip: 10.0
  total_frames: 400000
collector:
  num_envs: 128
  frames_per_batch: 2048
  compile_sim: true
  device: cpu
tracking:
  tracking_uri: null
  experiment: null
  run_name: null
  log_every: 1
  checkpoint_every: 500000
eval:
  num_envs: 64
  steps: 500
  seeds:
  - 0
  - 1
  - 2
seed: 0
threads: 1
resume: null
progress: false
