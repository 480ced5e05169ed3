# TD3 hyperparameters in the RL Baselines3 Zoo layout (see ppo.yml and sac.yml).
default: &default
  policy: MlpPolicy
  n_timesteps: !!float 1e5
  n_envs: 1
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 2
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)"

TeleSurg/LeadScrew-v0:
  <<: *default
  n_timesteps: !!float 4e4
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: predictive
        scale: 0.15
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 20
