# Stable-Baselines3 baselines for HMRC: learner-side options and per-algorithm hyperparameters.
#
# `common` applies to every algorithm; an algorithm's section may override any `common` key and adds
# `hyperparams` (passed to the SB3 constructor) and `policy_kwargs` (activation_fn by name).
# The learner works in the env's learner units (normalize=True; hmrc_env/scaling.py): actions in
# [-1, 1] force units, observations divided by the env's scales, rewards in units of J*/n_steps.
# Any key can be overridden from the CLI: `--hp frame_stack=4 --hp hyperparams.learning_rate=1e-3`
# (`--set` is for env overrides, HMRCParams fields, as in `hmrc evaluate`).
# Budgets (`timesteps`, `eval_freq`, `checkpoint_freq`) count simulator steps of the whole task
# (in `shared` mode SB3 counts N sub-env steps per simulator step; the trainer converts).
#
# How these defaults were chosen (the tuning log): docs/sb3.md.

common:
  n_envs: 16               # simulated envs collecting in parallel (one batched numpy simulator)
  force_scale: null        # the env's normalize=True force units: null = per robot, 10 N sqrt(R_min / R_i); N; [N, ...]; team_split
  reward_unit: step        # the env's reward unit: "step" (J*/n_steps: mean reward per step -J/J*), "episode" (J*), or c (c J*)
  obs_unit: rms            # the env's observation unit: "rms" (each entry over its zero-force RMS) or "start" (start distance)
  error_feature: true      # append the tracking error x - V2 w1 (in the env's position unit) to the observation
  frame_stack: 1           # observation history (VecFrameStack); y hides the human's reference
  norm_obs: false          # VecNormalize running observation normalisation (saved with the model)
  norm_reward: false       # VecNormalize return-based reward normalisation
  eval_freq: 20000         # env steps between evaluations against J*
  eval_episodes: 8         # episodes per evaluation (vectorised; all identical on `paper`)
  eval_seed: 100000        # evaluation episodes are drawn from this seed (fixed across runs)
  checkpoint_freq: 50000   # env steps between checkpoints
  checkpoint_minutes: 3.0  # and every this many minutes of wall time (0: off); also one at the end
  keep_checkpoints: 2      # older checkpoints are deleted
  save_replay_buffer: true # off-policy checkpoints carry the replay buffer (exact resume)
  rounds: 4                # independent mode: alternating best-response rounds over all robots
  torch_threads: 1         # small MLPs: one thread is fastest and keeps runs reproducible
  action_noise_std: 0.1    # TD3 / DDPG Gaussian exploration noise (in normalised action units)

ppo:
  n_envs: 16               # 16 x 64 = 1024 steps per update: ~100 updates in 100k steps (64 x 128 gave 12)
  norm_reward: true        # rewards of ~1 per step give returns of ~100 that swamp the value loss: 1.27 vs 1.57 J*
  hyperparams:
    n_steps: 64
    batch_size: 1024         # the whole rollout, 3 epochs: J/J* 1.088 at 100k in 41 CPU s, against
    n_epochs: 3              # 1.114 in 71 s for 256 x 10 (benchmarks/bench_ppo.py; docs/sb3.md)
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
  reward_unit: 0.04        # in units of 0.04 J*: SAC 1.025 J* at 50k (8 seeds), 1.055 (4) with "step" (docs/sb3.md)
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
