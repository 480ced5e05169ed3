# SAC hyperparameters, RL Baselines3 Zoo layout: a `default` block, then per-env-id blocks
# that override it. Floats as 1.0e5 / !!float. Loaded by agents.config (unknown keys are
# rejected; nothing is eval'ed).
default:
  policy: MlpPolicy
  n_timesteps: !!float 1e5
  n_envs: 1
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 2
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

TeleSurg/LeadScrew-v0:
  n_timesteps: !!float 4e4
  residual: predictive
  residual_scale: 0.15
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 20
