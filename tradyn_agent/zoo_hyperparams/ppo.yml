# rl-zoo3 hyperparameters for TerrainUnicycle-v0, the same as tradyn_agent.baselines.HYPERPARAMS["ppo"]:
# the best trial of the PPO study (benchmarks/sweeps/tune.toml, docs/benchmarks.md "Tuning").
#   python -m rl_zoo3.train --algo ppo --env TerrainUnicycle-v0 --gym-packages tradyn_env \
#     -conf tradyn_agent/zoo_hyperparams/ppo.yml -n 3000000 --log-folder runs/zoo
TerrainUnicycle-v0:
  n_timesteps: !!float 3e+06
  policy: 'MlpPolicy'
  n_envs: 16
  normalize: True
  n_steps: 128
  batch_size: 64
  n_epochs: 5
  learning_rate: !!float 0.00016035901589828838
  gamma: !!float 0.9849243671461503
  gae_lambda: !!float 0.9710622501073933
  clip_range: !!float 0.2
  ent_coef: !!float 3.382476067927209e-08
  max_grad_norm: !!float 0.4097062135768213
  use_sde: False
  policy_kwargs: "dict(net_arch={'pi': [256, 256], 'vf': [256, 256]}, activation_fn=nn.Tanh)"
