action_noise_sigma: null
algo: sac
env_id: TeleSurg/LeadScrew-v0
env_kwargs:
  axis: z
  command_latency_s: 0.5
  ref_history: 600
  reference: surgeon
hyperparams:
  batch_size: 256
  buffer_size: 200000
  ent_coef: auto
  gamma: 0.9
  gradient_steps: 1
  learning_rate: 0.0003
  learning_starts: 5000
  tau: 0.005
  train_freq: 2
n_envs: 1
n_timesteps: 60000
policy: MlpPolicy
policy_kwargs:
  activation_fn: relu
  net_arch:
  - 64
  - 64
residual: ridge_lqi_brake
residual_correct: prediction
residual_scale: 1.5
residual_taps: 40
