action_noise_sigma: 0.1
algo: td3
env_id: TeleSurg/LeadScrew-v0
env_kwargs:
  axis: z
  command_latency_s: 0.25
  ref_history: 20
  reference: surgeon
hyperparams:
  batch_size: 256
  buffer_size: 100000
  gamma: 0.98
  gradient_steps: 1
  learning_rate: 0.001
  learning_starts: 2000
  policy_delay: 2
  target_noise_clip: 0.5
  target_policy_noise: 0.2
  tau: 0.005
  train_freq: 2
n_envs: 1
n_timesteps: 40000
policy: MlpPolicy
policy_kwargs:
  activation_fn: relu
  net_arch:
  - 64
  - 64
residual: predictive
residual_scale: 0.15
