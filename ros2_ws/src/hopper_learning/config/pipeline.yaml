# The whole training procedure (paper Section IV, "Training procedure"): `pipeline --out DIR`.
# Defaults are the paper's. Each stage's own values live in its config (optimize.yaml, train.yaml);
# the `optimize` and `train` sections here hold only what the pipeline changes, merged over them.
# `seed` goes to every stage.
seed: 0
training_draw: 0              # which draw of the networks on these teachers and data: their seeds are seed + 1000 x draw
robot: sim                    # parameter set every stage simulates: sim (the CAD model, the paper's) | real (the measured robot)
workers: 2                    # processes: the two optimisations, the rollouts, the two networks, the evaluation
rest_teacher: false           # ours: a third iLQR teacher from standing at rest (x0^3, hopper_common.state), whose
                              # rollouts join the training data; the evaluation stays the paper's x0^1, x0^2.
                              # Off: on 20 seeds it helped 8-9 and hurt 9-10 (docs/learning.md)

optimize_config: null         # null: the package's config/optimize.yaml (robot real: optimize_real.yaml over it)
optimize: {}                  # keys of optimize.yaml to change for the pipeline (none: its values are the paper's);
                              # run.x0 is set per stage (x0^1, x0^2)

distill:                      # training data: the optimised policies with Sigma_t = gamma I
  gamma_start: 0.0
  gamma_stop: 0.30
  gamma_step: 0.01            # 31 levels
  rollouts_per_level: 5       # per policy: 31 x 5 x 2 = 310 rollouts of 1 s
  terrain: null               # ours: {max_height_fraction, max_slope_deg, rollouts_per_level} adds that many
                              # rollouts per level on a floor re-drawn at every apex (distill/rollouts.py)
  optimised_steps_only: false # ours: true ends each teacher's rollouts where its optimised horizon does (past it the
                              # policy is still the initial PD hold); false: every rollout is `steps` long, the paper's

train_config: null            # null: the package's config/train.yaml
train: {}                     # keys of train.yaml to change for the pipeline (none: its values are the paper's)

domain: null                  # ours: randomised dynamics of the training rollouts, e.g. {joint_damping: [0.005, 0.03],
                              # torque_scale: [0.9, 1.1]}: each rollout on a robot drawn from the ranges (hip and knee
                              # damping [N m s/rad] each uniform, torque scale uniform; distill/domain.py). null: the
                              # nominal robot, the paper's data. The teachers and the evaluation stay on the nominal robot

evaluation:                   # "Comparison of policies on trained initial states" (fig:result_noise a-b)
  betas: [0.0, 0.1, 0.2, 0.3] # action noise Sigma = beta I
  rollouts: 10
  duration_s: 1.0
  policies: [feedback_net, torque_net, ilqr]
  seed: null                  # noise draws; null: the pipeline's seed

real:                         # merged over the above when the robot is the `real` set or a parameter file based on it
                              # (docs/transfer.md, "What the robot allows"); the sim recipe never reads it
  optimize: {simulator: {fall_height: null}}
                              # every real-robot landing dips below the optimiser's 0.1-m "fall" line, and the line
                              # hid the collapses after it from the horizon rule: null, a failure is a collapse
  distill: {optimised_steps_only: true}
                              # past its optimised horizon a real teacher is still the initial PD hold, which sits
                              # the leg down: its rollouts end where its horizon does

fast:                         # --fast: merged over the above (demos, CI): about a third of the work
  optimize:
    run: {iterations: 40, eval_samples: 0}   # 40: the iLQR policies hop (30 gave 2 lift-offs from x0^1)
  distill:
    gamma_stop: 0.05          # 6 levels, 60 rollouts
  train:
    torque_net: {batches: 2000}
    feedback_net: {batches: 2000}
  evaluation:
    betas: [0.0, 0.2]
    rollouts: 3
