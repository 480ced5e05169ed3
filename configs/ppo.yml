# PPO hyperparameters, RL Baselines3 Zoo layout (see sac.yml).
default:
  policy: MlpPolicy
  n_timesteps: !!float 3e5
  n_envs: 8
  learning_rate: !!float 3e-4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: tanh

TeleSurg/LeadScrew-v0:
  n_timesteps: !!float 3e5
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 20
