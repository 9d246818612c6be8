# iLQR policy optimisation with learned dynamics: the paper's defaults ("Training procedure",
# "Parameter choices for unstable tasks", "Adaptive receding horizon length", eq:cost_hopper_jump).
run:
  x0: 1                     # initial state x0^1 or x0^2
  iterations: 50            # iLQR iterations per policy ("Each policy is optimized for 50 iLQR iterations")
  samples: 5                # rollouts per iteration for the dynamics fit ("we sample five trajectories")
  trajectory_steps: 100     # 1 s at 100 Hz
  seed: 0
  dynamics_source: learned  # learned | ground_truth (simulator linearised by finite differences)
  write_bags: true          # rollouts go through rosbag2 bags (the product path)
  min_valid_rollouts: 2     # rejected bags are dropped while at least this many remain
  on_ill_conditioned: skip  # skip: keep the old policy that iteration; use: fit by pseudo-inverse (ablation)
  eval_samples: 10          # noisy (Sigma = 0.01 I) 1 s rollouts of the final policy for the summary
  eval_every: 1             # noise-free 1 s evaluation rollout (PHVS, lift-offs, cost) every iteration
  bag_workers: 0            # >= 1: processes write/read bags while the simulator runs (pays off only on an idle machine)

initial_policy:             # zero feedforward + joint PD hold about x0, Sigma = sigma I
  kp: 1.0
  kd: 0.0
  sigma: 0.01

horizon:
  initial: 20               # control steps
  maximum: 100
  step: 5                   # at most 50 ms per iteration
  min_base_height: 0.06     # m: every sample's hip stays above this over the horizon -> extend

dynamics:
  use_ridge: true
  ridge_lambda: 0.01        # eq:dyn_fxut_ridge
  ridge_scale: standardized # lambda relative to each input's variance (dynamics.py); absolute: as eq:dyn_fxut_ridge is written
  use_gmm_prior: true
  max_condition: 1.0e+10    # of Sigma_xu,xu + lambda I; above -> ill-conditioned
  x0_cov_floor: 1.0e-6

gmm:
  components: 5             # k = 5 mixture components
  buffer_rollouts: 20       # transitions of the last 20 rollouts (this and earlier iterations)
  buffer_iterations: null   # null: buffer_rollouts whatever run.samples is (GPS); k: k x run.samples rollouts,
                            # the last k iterations' (fewer rollouts per iteration: a smaller prior too)
  strength: 1.0             # NIW pseudo-counts m = n0

ilqr:
  kl_epsilon: 0.5           # D_KL(p_old || p_new) <= epsilon (per step, see kl_per_step)
  kl_per_step: true         # GPS: the trajectory KL summed over t is bounded by epsilon * T
  kl_tolerance: 0.1
  policy_sigma: 0.01        # fixed Sigma_t = 0.01 I of the new policy (not Q_uu^-1)
  torque_limit: null        # nominal torques; null: 90 % of simulator.robot's max torque (sim 1.17 N m, real 0.6075)
  reset_at_switch: true     # V/Q derivatives reset where the cost term switches
  step_adaptation: gps      # gps: epsilon scaled by predicted vs actual improvement (traj_opt/step_size.py); fixed: the paper
  min_step_mult: 0.01       # gps: bounds of the multiplier on epsilon
  max_step_mult: 10.0
  clamped_gains: zero       # gain rows of controls clamped at the limit: zero (Tassa et al., the paper) | unconstrained (-Q_uu^-1 Q_ux)

cost:                       # eq:cost_hopper_jump
  angle_weight: 0.2
  torque_weight: 0.001
  jump_target: [0.0, 0.0]
  land_target: [1.3, 2.3]
  foot_clearance: 0.005     # m: foot this close to the floor counts as on the ground (jump term)
  # ours, 0 = off (the paper's cost): joint_limit_weight / joint_limit_margin (rad) and knee_clearance_weight /
  # knee_clearance (m) add penalties near the joint limits and the knee below a height (traj_opt/cost.py);
  # neither helped the real-robot teachers (docs/transfer.md)

simulator:
  robot: sim                # hopper_common.robot parameter set: sim (the CAD model) | real (the measured robot)
  substep_s: 0.0005
  solver_iterations: 50
  fall_height: 0.1          # m: the simulator's "fall" line (hip height). Its latch keeps the first failure only, so a
                            # landing below it hides every later collapse from the horizon rule; null: no line
  domain: null              # ours: {joint_damping: [low, high], torque_scale: [low, high]} runs each noisy sample on a robot
                            # drawn from the ranges (stratified over an iteration's samples); null: all on `robot`
