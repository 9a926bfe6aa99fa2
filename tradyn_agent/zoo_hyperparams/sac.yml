# rl-zoo3 hyperparameters for TerrainUnicycle-v0, the same as tradyn_agent.baselines.HYPERPARAMS["sac"]:
# the best trial of the SAC study (benchmarks/sweeps/tune.toml, docs/benchmarks.md "Tuning").
#   python -m rl_zoo3.train --algo sac --env TerrainUnicycle-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/sac.yml -n 100000 --log-folder runs/zoo
TerrainUnicycle-v0:
  n_timesteps: !!float 1e+05
  policy: 'MlpPolicy'
  learning_rate: !!float 0.0017142189100004981
  buffer_size: 200000
  learning_starts: 1000
  batch_size: 128
  tau: !!float 0.00993970249431143
  gamma: !!float 0.9788439763685399
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"
