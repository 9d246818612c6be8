# Distillation of the iLQR policies into the torque and feedback networks
# (paper Section IV, "Training procedure"; losses eq:loss_nn_feedback).
seed: 0
holdout_fraction: 0.2    # share of ROLLOUTS (not samples) kept out of training for evaluation
eval_every: 250          # batches between two held-out evaluations (loss curves)
dtype: float64           # float64: the exported numpy policy reproduces torch to ~1e-15
threads: 1               # torch CPU threads (one is as fast as two for this tiny MLP)
robot: sim               # parameter set the policy is for (hopper_common.robot)
torque_limit: null       # N m written into the policy files; null: 90 % of the robot's max torque
x_hat_loss: gain_weighted  # x_hat term of L_feedback as ||K (x_hat - x_hat_fb)||^2; raw: the paper's
                           # unweighted norm (its nets stand still after one hop: train.py doc)
network:
  hidden: [10, 10, 10]   # three fully connected layers of 10 neurons
  activation: elu
torque_net:
  learning_rate: 1.0e-4
  batches: 20000
  batch_size: 1024
feedback_net:
  learning_rate: 1.0e-3
  batches: 20000
  batch_size: 1024
