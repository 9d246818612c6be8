seed: 0
robot: sim
workers: 2
optimize_config: null
optimize:
  run:
    iterations: 50
    samples: 5
    trajectory_steps: 100
  gmm:
    components: 5
distill:
  gamma_start: 0.0
  gamma_stop: 0.3
  gamma_step: 0.01
  rollouts_per_level: 5
  terrain:
    max_height_fraction: 0.25
    max_slope_deg: 15.0
    rollouts_per_level: 1
train_config: null
train:
  torque_net:
    learning_rate: 0.0001
    batches: 20000
    batch_size: 1024
  feedback_net:
    learning_rate: 0.001
    batches: 20000
    batch_size: 1024
  network:
    hidden:
    - 32
    - 32
    - 32
evaluation:
  betas:
  - 0.0
  - 0.1
  - 0.2
  - 0.3
  rollouts: 10
  duration_s: 1.0
  policies:
  - feedback_net
  - torque_net
  - ilqr
  seed: null
fast:
  optimize:
    run:
      iterations: 40
      eval_samples: 0
  distill:
    gamma_stop: 0.05
  train:
    torque_net:
      batches: 2000
    feedback_net:
      batches: 2000
  evaluation:
    betas:
    - 0.0
    - 0.2
    rollouts: 3
