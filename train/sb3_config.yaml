# Stable-Baselines3 baselines for HMRC: learner-side options and per-algorithm hyperparameters.
#
# `common` applies to every algorithm; an algorithm's section may override any `common` key and adds
# `hyperparams` (passed to the SB3 constructor) and `policy_kwargs` (activation_fn by name).
# Any key can be overridden from the CLI: `--set frame_stack=4 --set hyperparams.learning_rate=1e-3`.
# Budgets (`timesteps`, `eval_freq`, `checkpoint_freq`) count simulator steps of the whole task
# (in `shared` mode SB3 counts N sub-env steps per simulator step; the trainer converts).
#
# TUNING LOG: see the bottom of this file.

common:
  n_envs: 16               # simulated envs collecting in parallel (one batched numpy simulator)
  action_scale: 10.0       # newtons per unit of normalised action ([-1, 1] -> +-action_scale N)
  obs_scale: rollout       # "rollout": divide y by its RMS over a zero-force rollout, forces by action_scale; "none"
  error_feature: true      # append the tracking error x - V2 w1 (scaled) to the observation
  frame_stack: 1           # observation history (VecFrameStack); y hides the human's reference
  norm_obs: false          # VecNormalize running observation normalisation (saved with the model)
  norm_reward: false       # VecNormalize return-based reward normalisation
  reward_scale: 100.0      # fixed reward multiplier before VecNormalize (rewards are ~ -1e-4 per step)
  eval_freq: 20000         # env steps between evaluations against J*
  eval_episodes: 8         # episodes per evaluation (vectorised; all identical on `paper`)
  eval_seed: 100000        # evaluation episodes are drawn from this seed (fixed across runs)
  checkpoint_freq: 50000   # env steps between checkpoints
  keep_checkpoints: 2      # older checkpoints are deleted
  save_replay_buffer: true # off-policy checkpoints carry the replay buffer (exact resume)
  rounds: 4                # independent mode: alternating best-response rounds over all robots
  torch_threads: 1         # small MLPs: one thread is fastest and keeps runs reproducible
  action_noise_std: 0.1    # TD3 / DDPG Gaussian exploration noise (in normalised action units)

ppo:
  n_envs: 16               # 16 x 64 = 1024 steps per update: ~100 updates in 100k steps (64 x 128 gave 12)
  hyperparams:
    n_steps: 64
    batch_size: 256
    n_epochs: 10
    learning_rate: 3.0e-4
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0

a2c:
  n_envs: 16               # 16 x 32 = 512 steps per update; 64 x 8 at lr 7e-4 diverged (1.15 at 10k -> 2.12)
  hyperparams:
    n_steps: 32
    learning_rate: 2.0e-4
    gamma: 0.99
    gae_lambda: 0.95
    ent_coef: 0.0
    max_grad_norm: 0.5
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0

sac:
  n_envs: 8
  hyperparams:
    learning_rate: 1.0e-3
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    train_freq: 8          # per env: 64 env steps between updates
    gradient_steps: 8
    gamma: 0.99
    tau: 0.01
    ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

td3:
  n_envs: 8
  hyperparams:
    learning_rate: 1.0e-3
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    train_freq: 8
    gradient_steps: 8
    gamma: 0.99
    tau: 0.01
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

ddpg:
  n_envs: 8
  hyperparams:
    learning_rate: 1.0e-3
    buffer_size: 300000
    learning_starts: 5000
    batch_size: 256
    train_freq: 8
    gradient_steps: 8
    gamma: 0.99
    tau: 0.01
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

# TUNING LOG (scenario `paper`, centralised unless noted, 1 seed unless noted; J/J* of the final model
# after 100k env steps, deterministic actions; 2 shared CPU cores, torch 1 thread; `hmrc train ... --set`)
#
# Learner-side options (ablations of the defaults above, one at a time):
#   action_scale 10 N (the optimum peaks at 0.78 N and 7.8 N) vs 100 N (= force_limit):
#       PPO 1.083 vs 2.060;  SAC @50k 1.028 vs 1.445        -> 10 N
#   reward_scale 100 vs 1:  PPO 1.083 vs 1.160;  SAC @50k 1.028 vs 2.042 (SAC's entropy term swamps
#       rewards of ~1e-4 per step)                          -> 100
#   norm_reward (VecNormalize, reward_scale 1): PPO 1.060;  SAC @50k 1.096   -> off (SAC worse; PPO +-seed noise)
#   norm_obs (VecNormalize, obs_scale none) vs the fixed rollout scale: PPO 1.411 vs 1.083; SAC @50k 1.032
#       vs 1.028                                            -> fixed scale ("rollout")
#   error_feature (x - V2 w1) off:  PPO 1.121 vs 1.083;  TD3 1.228 vs 1.125 (best 1.198 vs 1.026)  -> on
#   frame_stack 4:  PPO 1.075;  SAC @50k 1.022 (vs 1.028)  -> 1 (paper: w is a function of w1, y suffices)
# SAC (the best): lr 1e-3, train_freq 8 x 8 envs, gradient_steps 8, [64, 64] ReLU, tau 0.01, ent auto:
#   100k: 1.0151 / 1.0208 / 1.0228 (seeds 0, 1, 2), monotone learning curves; gradient_steps 4: 1.028
# TD3: same budget; lr 1e-3 peaks early (1.026 at 30k) then drifts up (final 1.125 / 1.048 / 1.033).
#   Tried lr 3e-4 (1.124), linear decay from 1e-3 (1.118), [256, 256] (1.071), gamma 0.995 (1.065),
#   target_policy_noise 0.05 + action noise 0.05 (1.095): none fixes the drift -> kept the simplest
# DDPG: TD3's settings: 1.052 / 1.049 / 1.075.
# PPO: 64 envs x 128 steps (12 updates in 100k): 1.069 only after 1M steps (43 s); 16 x 64, batch 256:
#   1.083 / 1.146 / 1.114 at 100k; lr 1e-3 at 1M: 1.05-1.11, no steady gain.
# A2C: 64 x 8 at lr 7e-4 reached 1.15 at 10k then diverged (2.12); 16 x 32 at lr 2e-4: 1.099 / 1.159 / 1.163.
# Wall clock (4 min, centralised): SAC 232k steps -> 1.005; PPO 64 x 128: 4.2M steps, best 1.059 at 508k,
#   then drifts (final 1.85): use SAC.
# randomized_human (16 eval episodes; zero force: mean J/J* 1.66, sum J / sum J* 1.65): every learner is
#   poor at 100k; the best, PPO with frame_stack 4, has sum J / sum J* 1.23 but mean J/J* 2.75 (episodes
#   with U1 ~ U2 have J* ~ 0.01, where any force costs a large ratio). SAC: 1.61 / 2.73, and no better in 4 min.
