# SAC hyperparameters in the RL Baselines3 Zoo layout (see ppo.yml): a `default` block,
# then per-env-id blocks that repeat it (`<<: *default`) and override it. Floats as
# 1.0e5 / !!float. The residual policy is the Zoo's env_wrapper (the arm's classic
# controller plus a learned correction, agents/residual.py).
default: &default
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
