# PPO baseline ("Comparison with Proximal Policy Optimization"): the paper's network, learning rate,
# reward and termination; everything else follows the PPO1 baselines defaults it names.
learning_rate: 0.003        # the paper's value
lr_schedule: linear         # PPO1: optim_stepsize annealed linearly to 0 over the run
schedule_timesteps: null     # linear: steps over which the rate decays to 0 (null: the run's --timesteps)
n_steps: 2048               # PPO1 timesteps_per_actorbatch, per worker (8192 per update with 4)
batch_size: 256             # PPO1 optim_batchsize 64 per worker, gradients averaged over the 4 MPI workers
n_epochs: 10                # PPO1 optim_epochs
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
vf_coef: 1.0                # PPO1 adds the value loss with weight 1
max_grad_norm: 1.0e+6       # PPO1 does not clip gradients
hidden: [16, 16]            # two hidden layers of 16 ELU units (policy and value nets alike)
activation: elu
normalize_observations: true  # PPO1's running mean/std of observations (exported into the policy file)
log_std_init: 0.0           # PPO1: exploration std starts at 1 N m
n_envs: 4                   # the paper's four workers ("four cores in parallel")
vec_env: subproc            # one process per worker (SB3 SubprocVecEnv); dummy: all in one process
horizon: 100                # T = 100 steps (1 s); end penalty -(T - t)
eval_every_episodes: 100    # deterministic PHVS from x0^1 and x0^2 every this many episodes
# Not the paper's: a new floor at every apex of a training episode, height up to this fraction of the leg
# either way, slope up to this (changing_floor.py); null: the paper's flat floor. docs/learning.md, "The PPO baseline".
terrain: {max_height_fraction: 1.0, max_slope_deg: 15.0}
