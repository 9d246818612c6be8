# Distillation of the iLQR policies into the torque and feedback networks
# (paper Section IV, "Training procedure"; losses eq:loss_nn_feedback).
seed: 0
max_noise_level: null    # null: every rollout, the paper's 0..0.30; a number: only those with Sigma = gamma I, gamma <= it
align_labels:            # label a state with its nearest nominal step (label_alignment.py); null: the paper's labels
  ahead_steps: 15        # a rollout ahead of its clock: labels of up to 15 steps (150 ms) later
  behind_steps: 5        # behind it: of up to 5 steps earlier (mostly the clock's label, which drives it on)
holdout_fraction: 0.2    # share of ROLLOUTS (not samples) kept out of training for evaluation
eval_every: 250          # batches between two held-out evaluations (loss curves)
dtype: float32           # training precision; written nets are float64 (numpy = torch to ~1e-15)
threads: 1               # torch CPU threads (one is as fast as two for this tiny MLP)
step: fused              # each Adam step compiled into one graph (needs a C++ compiler; without one: eager,
                         # with a notice); eager: the reference, op by op. The same nets up to float rounding
robot: sim               # parameter set the policy is for (hopper_common.robot)
torque_limit: null       # N m written into the policy files; null: 90 % of the robot's max torque
x_hat_loss: gain_weighted  # x_hat term of L_feedback as ||K (x_hat - x_hat_fb)||^2; raw: the paper's
                           # unweighted norm (its nets stand still after one hop: docs/learning.md)
x_hat_anchor: 0.01       # gain_weighted: + this x ||(x_hat - x_hat_fb) / std(x)||^2, keeps x_hat physical where K ~ 0;
                         # 0: the weighted term alone (x_hat_h then drifted to -1.1..1.2 m: docs/learning.md)
saturated_labels: bound  # a torque label at torque_limit (the iLQR mean clipped there, Section II-C) is a bound:
                         # no loss for a prediction beyond it, the policy holds its output there; exact: the paper's
network:
  hidden: [10, 10, 10]   # the paper's three layers of 10; [32, 32, 32] fits the teachers better on their own states
                         # (0.96 of their PHVS on the median seed, 10: 0.91) but falls more after floor drops and
                         # lasts less in the marathon (docs/learning.md)
  activation: elu
  ignored_inputs: []     # state fields the nets do not see (first-layer weights held at 0), e.g. [h]: the
                         # world-frame base height, which a changed floor shifts (docs/learning.md: no floor-drop falls
                         # with [32, 32, 32], but one seed's nets stand still); []: the paper's whole state
floor_shift_fraction: 0.0  # > 0: each minibatch state's h and its x_hat_h label moved by U[-f, f] x the leg length,
                           # the teacher on a shifted floor (label-exact); 0: the data as recorded (docs/learning.md)
x0_repeats: [1, 1]         # times each training rollout from x0^1, x0^2 is in the minibatch table; [1, 1]: the
                           # paper's data, all samples equally likely; [1, 2]: the x0^2 teacher's drawn twice as often
x0_repeats_steps: null     # with x0_repeats: repeat only each such rollout's first N steps (its start's transient); null: all
# members (ours, not the paper's): nets trained side by side with seeds seed .. seed + members - 1;
# the one that hops best in the validation rollouts below is written. 1: the paper's single net.
# learning_rate_schedule: constant (the paper's Adam step) | cosine (annealed to 0 over the batches;
# docs/learning.md: measured, not better)
torque_net:
  learning_rate: 1.0e-4
  batches: 20000
  batch_size: 1024
  members: 4
  learning_rate_schedule: constant
feedback_net:
  learning_rate: 1.0e-3
  batches: 20000
  batch_size: 1024
  members: 4
  learning_rate_schedule: constant
selection:               # closed-loop validation of the members (selection.py), own noise stream
  x0: [1, 2]             # the training start states
  betas: [0.0, 0.1]      # action noise Sigma = beta I
  rollouts: 2            # per noisy beta (beta 0 is deterministic: one rollout)
  duration_s: 3.0        # longer than the 1 s evaluation: a kept net must keep hopping
  terrain:               # and from x0^1 on a floor re-drawn at every apex (the marathon's kind of ground)
    - {max_height_fraction: 0.25, max_slope_deg: 15.0}
    - {max_height_fraction: 0.0, max_slope_deg: 30.0}
  start_window_s: null   # s: the x0 x beta cells also score their first seconds (selection.py); null: not
                         # (docs/learning.md: 1.0 gains only in the noise-free cells it has already run)
  joint_damping: null    # ours: every cell also on the robot with each of these dampings [N m s/rad] (hip = knee),
                         # e.g. [0.005, 0.012, 0.03]; a member scores its worst robot's mean PHVS. null: nominal only
dagger:                  # DAgger (dagger.py, ours): the members' own rollouts labelled by the teachers
  rounds: 0              # 0: off, the paper's teacher rollouts only
  batches_per_round: 4000  # taken from the end of each net's batches (the total stays the same)
  betas: [0.0, 0.1]      # action noise Sigma = beta I of the members' rollouts
  rollouts: 2            # per teacher and noisy beta (beta 0 is deterministic: one rollout)
