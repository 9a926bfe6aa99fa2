# rl-zoo3 hyperparameters for SAC + HER on TerrainUnicycleGoal-v0 (dict observations), the same as
# tradyn_agent.baselines.HYPERPARAMS["sac-her"]: the best trial of the SAC + HER study
# (benchmarks/sweeps/tune.toml, docs/benchmarks.md "Tuning").
#   python -m rl_zoo3.train --algo sac --env TerrainUnicycleGoal-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/sac_her.yml -n 100000 --log-folder runs/zoo-her
TerrainUnicycleGoal-v0:
  n_timesteps: !!float 1e+05
  policy: 'MultiInputPolicy'
  learning_rate: !!float 0.0006405046303297488
  buffer_size: 200000
  learning_starts: 500
  batch_size: 1024
  tau: !!float 0.013273626581983274
  gamma: !!float 0.9955810007699177
  train_freq: 4
  gradient_steps: 4
  ent_coef: 'auto'
  replay_buffer_class: 'HerReplayBuffer'
  replay_buffer_kwargs: "dict(goal_selection_strategy='episode', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[256, 256])"
