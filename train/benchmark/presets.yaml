# `hmrc benchmark`: the agents it knows (entries) and its two presets (train/benchmark/plan.py).
#
# An entry is a row of the results table: a registry agent (agents.AGENTS) with keyword arguments
# and how it is prepared before evaluation:
#   learner: none    evaluated as built (classical controllers, oracles)
#   learner: online  learns online for `train_episodes` episodes, then is evaluated with learning
#                    frozen (`freeze: false` keeps it learning during evaluation)
#   learner: sb3     `train.sb3_train.train(algo, mode, ...)` for `sb3_timesteps` env steps, then the
#                    trained model is evaluated as `make_agent("sb3", path=run_dir)`; `hp` (a list
#                    of KEY=VALUE) are `hmrc train --hp` learner overrides of train/sb3_config.yaml
#                    (env overrides are the benchmark's own `--set`, for every entry)
# Any registry name that is not an entry can be passed to --agents too (learner: none).
#
# A preset's `curve_points` is about how many frozen evaluations each learner's learning curve has
# along its training (plots/learning_<scenario>.png, learning_curves.csv): an online learner's copy
# is evaluated frozen, one episode on the evaluation seed, before training and every
# ceil(train_episodes / curve_points) episodes; an SB3 run evaluates every
# ceil(sb3_timesteps / curve_points) env steps (its eval_freq, unless the entry's hp sets one).

entries:
  zero: {agent: zero}
  impedance: {agent: impedance}
  load_sharing: {agent: load_sharing, above_zero: "it amplifies the human's force, estimated with a nominal mass; where the human's reference lags the robots' it pushes the wrong way (agents/classical.py)"}
  optimum: {agent: optimum}
  optimum_output: {agent: optimum_output}
  optimum_output_blind: {agent: optimum_output_blind}
  nash: {agent: nash}
  adp: {agent: adp, learner: online, above_zero: "with the paper's gains the leakage terms of (13) drive the observer weights to zero, so it applies almost no force, and what it applies does not help (docs/adp.md)"}
  adp_tuned: {agent: adp_tuned, learner: online, above_zero: "its critic law (17) does not reach the optimum even with the true state; after 5 episodes its gain destabilises the coupled 3-D human and does not fit a new human each episode (docs/adp.md)"}
  adp_printed: {agent: adp_printed, learner: online, above_zero: "the printed equations diverge within the first second (docs/adp.md)"}
  # Model-free policy iteration on a Q-function of the measured history (agents/adp_q): one policy
  # improvement per training episode, five in all, then it plays frozen (no probing).
  adp_q: {agent: adp_q, learner: online, kwargs: {episodes_per_step: 1, improvements: 5}}
  adp_q_decentralised: {agent: adp_q_decentralised, learner: online}
  # Identifies the human within each episode and plays the optimum of its estimate (agents/adaptive):
  # no training; every episode starts from the paper's values as its prior.
  adaptive: {agent: adaptive}
  adaptive_decentralised: {agent: adaptive_decentralised}
  sb3_ppo: {agent: sb3, learner: sb3, algo: ppo, mode: centralised, above_zero: "25k steps are far from converged (docs/sb3.md)"}
  sb3_a2c: {agent: sb3, learner: sb3, algo: a2c, mode: centralised}
  sb3_sac: {agent: sb3, learner: sb3, algo: sac, mode: centralised}
  sb3_td3: {agent: sb3, learner: sb3, algo: td3, mode: centralised}

presets:
  # The default: every default agent on every scenario, 3 seeds, in under 4 minutes on 2 idle cores.
  # Learners get tiny budgets (ADP: 5 episodes = 4,000 env steps; PPO: 25k env steps, a few seconds):
  # enough to show where they stand early on, not what they can reach (see --full).
  short:
    agents: [zero, impedance, load_sharing, optimum, optimum_output, optimum_output_blind, adp, adp_tuned, adp_q,
             adaptive, sb3_ppo]
    scenarios: all
    seeds: 3
    episodes: 2
    train_episodes: 5
    sb3_timesteps: 25000
    # ADP: before training, after episode 3, and the evaluation after 5 (with the 5 training
    # episodes themselves); PPO: every 12,500 steps (3 points). Each frozen point costs an evaluation
    # episode (8 points took a third of the preset's CPU time).
    curve_points: 2
  # `--full`: the published table. About 4 hours of CPU on 2 cores (SAC is bound by gradient steps,
  # ~40/s on this kind of CPU, hence its smaller budget); meant for `--executor ray --address ...`.
  full:
    agents: [zero, impedance, load_sharing, optimum, optimum_output, optimum_output_blind, nash, adp, adp_tuned,
             adp_printed, adp_q, adp_q_decentralised, adaptive, adaptive_decentralised, sb3_ppo, sb3_a2c, sb3_sac]
    scenarios: all
    seeds: 5
    episodes: 5
    train_episodes: 50
    sb3_timesteps: {default: 500000, sb3_sac: 100000}
    curve_points: 25
