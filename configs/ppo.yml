# PPO hyperparameters in the RL Baselines3 Zoo layout. Two readers, one file:
#   telesurg train --algo ppo ...            (agents.config: typed, unknown keys rejected)
#   python -m rl_zoo3.train --algo ppo --env TeleSurg/LeadScrew-v0 \
#       --gym-packages telesurg_env --conf-file configs/ppo.yml
# The Zoo reads only the env-id block, so it repeats `default` with the merge key `<<`.
# policy_kwargs is the Zoo's string; agents.config parses it (never evaluates it).
default: &default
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
  policy_kwargs: "dict(net_arch=[128, 128], activation_fn=nn.Tanh)"

TeleSurg/LeadScrew-v0:
  <<: *default
  n_timesteps: !!float 3e5
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 20
