# rl-zoo3 hyperparameters for TerrainUnicycle-v0, the same as tradyn_agent.baselines.HYPERPARAMS["ppo"].
#   python -m rl_zoo3.train --algo ppo --env TerrainUnicycle-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/ppo.yml -n 100000 --log-folder runs/zoo
TerrainUnicycle-v0:
  n_timesteps: !!float 3e+06
  policy: 'MlpPolicy'
  n_envs: 4
  n_steps: 512
  batch_size: 64
  n_epochs: 10
  learning_rate: !!float 0.001
  gamma: !!float 0.98
  gae_lambda: !!float 0.95
  clip_range: !!float 0.2
  ent_coef: !!float 0.0
  use_sde: True
  sde_sample_freq: 4
