# rl-zoo3 hyperparameters for TerrainUnicycle-v0, the same as tradyn_agent.baselines.HYPERPARAMS["td3"].
#   python -m rl_zoo3.train --algo td3 --env TerrainUnicycle-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/td3.yml -n 100000 --log-folder runs/zoo
TerrainUnicycle-v0:
  n_timesteps: !!float 1e+05
  policy: 'MlpPolicy'
  learning_rate: !!float 0.001
  buffer_size: 200000
  learning_starts: 1000
  batch_size: 256
  gamma: !!float 0.98
  train_freq: 1
  gradient_steps: 1
  noise_type: 'normal'
  noise_std: !!float 0.1
  policy_kwargs: "dict(net_arch=[400, 300])"
