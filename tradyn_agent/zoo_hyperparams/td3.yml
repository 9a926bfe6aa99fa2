# rl-zoo3 hyperparameters for TerrainUnicycle-v0, the same as tradyn_agent.baselines.HYPERPARAMS["td3"]:
# the best trial of the TD3 study (benchmarks/sweeps/tune.toml, docs/benchmarks.md "Tuning").
#   python -m rl_zoo3.train --algo td3 --env TerrainUnicycle-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/td3.yml -n 100000 --log-folder runs/zoo
TerrainUnicycle-v0:
  n_timesteps: !!float 1e+05
  policy: 'MlpPolicy'
  learning_rate: !!float 0.0008848006711550065
  buffer_size: 200000
  learning_starts: 1000
  batch_size: 256
  gamma: !!float 0.9797702762546995
  train_freq: 3
  gradient_steps: 3
  noise_type: 'normal'
  noise_std: !!float 0.45961642297920524
  policy_kwargs: "dict(net_arch=[64, 64])"
  tau: !!float 0.00790747089390727
