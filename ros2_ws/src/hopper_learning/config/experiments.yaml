# Counts of the Results-section experiments (hopper_learning.experiments.config documents every key).
# `full` is the paper's and holds exactly the dataclass defaults; `quick` (--quick) is a CI-sized run that
# exercises every code path (its numbers mean nothing) and holds only what differs from `full`. Any value
# can be overridden on the command line: experiment NAME --set SECTION.KEY=VALUE (or --set seed=N).
seed: 0
full:
  noise:               # fig:result_noise a (x0^1) and b (x0^2)
    betas: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35]
    rollouts: 10
    duration_s: 1.0
  random_starts:       # fig:result_noise c
    betas: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35]
    starts: 100
    duration_s: 1.0
  floor_drop:          # fig:result_noise d: floor lowered at 0.3 s by a fraction of the leg length
    fractions: [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    starts: 100
    beta: 0.0
    duration_s: 1.0
  slope:               # fig:result_noise e
    degrees: [-60, -45, -30, -15, 0, 15, 30, 45, 60]
    starts: 100
    beta: 0.0
    duration_s: 1.0
  marathon:            # table:res_marathon
    height_fractions: [0.25, 0.5, 0.75, 1.0]
    slopes_deg: [15, 30, 45, 60]
    runs: 50
    duration_s: 10.0
    policies: [feedback_net, ppo]
  nominal_traj:        # fig:result_nominal_traj
    drop_fraction: 1.0
    duration_s: 1.0
  dynamics_samples:    # fig:result_dyn_learning (paper: 500 runs per sample count)
    samples: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
    seeds: 20           # at least 20 to see the trend (paper: 500)
    no_ridge_samples: [5, 10]   # the ablation without the ridge prior, same seeds
    iterations: 30
    steps: 50
    ground_truth_seeds: 20
    prior_buffer_iterations: 4  # the GMM prior pools the last 4 iterations' rollouts (k x samples; 20 at the pipeline's 5);
                                # null: the optimiser's 20 rollouts at every count, so 1 per iteration pools 20 iterations
  sample_efficiency:   # PPO vs iLQR episodes; also builds the policies when no pipeline run is given
    ilqr_iterations: 50
    ilqr_samples: 5
    distill_gammas: [0.0, 0.30, 0.01]   # start, stop (inclusive), step of Sigma = gamma I
    distill_rollouts: 5
    train_batches: 20000
    ppo_timesteps: 700000   # converged after ~260k steps (3 seeds, docs/learning.md); the rest is plateau
    ppo_overrides: {}
    ppo_seeds: 3          # convergence is reported over the seeds (median, range, ratio to iLQR)
    ppo_extra_runs: []    # with --ppo-run: the other seeds' finished run folders (their progress.csv)
    target_fraction: 0.9
  seed_sweep:          # the whole pipeline per seed (experiment seed_sweep --seeds 0-9); --work holds the runs
    seeds: "0-9"
    duration_s: 10.0    # the nets' long runs from x0^1 and x0^2, no noise
    fast: false         # true: the pipeline's --fast preset
    pipeline_config: null   # null: the package's pipeline.yaml
    pipeline_overrides: {}
  real_transfer:       # table:res_real_policy_phvs: driver_node + CAN-level emulator (real set) and the real physics
    grounds: [flat, slope_-12.5, slope_12.5, slope_25, moving]
    runs: 5
    duration_s: 2.0
    policies: [torque_net, feedback_net, ppo]   # those given; the feedback net defaults to the bundled one
    paths: [can, physics]  # can: over ROS and CAN frames, recorded as bags; physics: in-process, no bus;
                           # link: driver_node's stepped emulated robot in this process, no DDS (the can path's runs, faster)
    moving_floor_hz: 0.5   # the moving slope's drive (paper: "a constant frequency", not given)
    start_timeout_s: 90.0  # per run: for the nodes to start and subscribe
    damping: null          # the emulated robot's true joint damping (hip = knee) [N m s/rad] per cell, e.g. [0.005, 0.01];
                           # null: the real set's own (driver_node's default); the policies are never told it
    torque_scale: null     # the motors' true torque constant / the driver's kt per cell, e.g. [0.9, 1.0, 1.1]; null: 1.0
    driver: {}             # driver_node parameters (DriverConfig fields, e.g. {joint_limit_action: clamp}) on the can and link paths
    latency_ms: null       # the emulated robot's latency on the can path (driver_node emulator_latency_ms); null: the driver's (4)
    oracle_seeds: []       # oracle_phvs: iLQR teachers optimised in-process on each true damping (torque scale 1), e.g. [0, 1, 2]; []: not computed
    oracle_optimize: {}    # keys of the oracle's optimize.yaml to change (over the real recipe, optimize_real.yaml); {}: none
quick:                 # merged over `full`
  noise: {betas: [0.0, 0.2], rollouts: 2, duration_s: 0.3}
  random_starts: {betas: [0.0, 0.2], starts: 2, duration_s: 0.3}
  floor_drop: {fractions: [0.0, 1.0], starts: 2, duration_s: 0.5}
  slope: {degrees: [-30, 0, 30], starts: 2, duration_s: 0.3}
  marathon: {height_fractions: [0.25, 1.0], slopes_deg: [15, 60], runs: 2, duration_s: 0.6}
  nominal_traj: {duration_s: 0.5}
  dynamics_samples: {samples: [1, 2], seeds: 1, iterations: 2, steps: 20, ground_truth_seeds: 1, no_ridge_samples: [2],
                     prior_buffer_iterations: null}
  sample_efficiency:
    ilqr_iterations: 2
    ilqr_samples: 2
    distill_gammas: [0.0, 0.1, 0.1]
    distill_rollouts: 1
    train_batches: 20
    ppo_timesteps: 256
    ppo_overrides: {n_steps: 128, batch_size: 64, n_epochs: 1, eval_every_episodes: 5}
    ppo_seeds: 1
  seed_sweep:
    seeds: "0"
    duration_s: 1.0
    fast: true
    pipeline_overrides:
      optimize: {run: {iterations: 3, eval_samples: 0}, horizon: {initial: 10, maximum: 20}}
      distill: {gamma_stop: 0.01, rollouts_per_level: 1}
      train:
        torque_net: {batches: 30, members: 1}
        feedback_net: {batches: 30, members: 1}
      evaluation: {betas: [0.0, 0.1], rollouts: 1}
  real_transfer: {grounds: [moving], runs: 1, duration_s: 0.5, policies: [feedback_net]}
