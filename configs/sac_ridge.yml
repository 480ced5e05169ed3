# SAC residual on the strongest classic entry, ridge_lqi_brake (the ridge predictor in
# front of LQI + the reversal brake), in the RL Baselines3 Zoo layout (see ppo.yml):
#   telesurg train --algo sac --config configs/sac_ridge.yml --env-kwarg command_latency_s=0.25 ...
#   python -m rl_zoo3.train --algo sac --env TeleSurg/LeadScrew-v0 \
#       --gym-packages telesurg_env --conf-file configs/sac_ridge.yml
# The env keeps 6 s of received reference (ref_history: 600, the ridge predictor's own
# window); the agent observes it through 40 geometric taps (agents/residual.py, taps)
# with the ridge's own prediction, and corrects that prediction by up to 1.5 x 10 mm
# (correct: prediction): LQI + brake then track the ridge prediction plus the correction.
default: &default
  policy: MlpPolicy
  n_timesteps: !!float 1.5e5
  n_envs: 1
  learning_rate: !!float 3e-4
  buffer_size: 200000
  learning_starts: 5000
  batch_size: 256
  tau: 0.005
  gamma: 0.9
  train_freq: 2
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)"

TeleSurg/LeadScrew-v0:
  <<: *default
  env_wrapper:
    - agents.residual.ResidualWrapper:
        base: ridge_lqi_brake
        scale: 1.5
        taps: 40
        correct: prediction
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 600
