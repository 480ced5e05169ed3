action_noise_sigma: null
algo: ppo
env_id: TeleSurg/LeadScrew-v0
env_kwargs:
  axis: z
  command_latency_s: 0.25
  ref_history: 20
  reference: surgeon
hyperparams:
  batch_size: 256
  clip_range: 0.2
  ent_coef: 0.0
  gae_lambda: 0.95
  gamma: 0.98
  learning_rate: 0.0003
  n_epochs: 10
  n_steps: 512
n_envs: 8
n_timesteps: 300000
policy: MlpPolicy
policy_kwargs:
  activation_fn: tanh
  net_arch:
  - 128
  - 128
residual: null
residual_scale: 0.3
