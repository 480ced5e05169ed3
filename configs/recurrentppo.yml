# RecurrentPPO (sb3-contrib) hyperparameters in the RL Baselines3 Zoo layout: memory for
# a learned policy (an LSTM over the observations), the alternative to a long
# `ref_history`. Two readers, one file:
#   telesurg train --algo recurrentppo ...    (agents.config: typed, unknown keys rejected)
#   python -m rl_zoo3.train --algo ppo_lstm --env TeleSurg/LeadScrew-v0 \
#       --gym-packages telesurg_env --conf-file configs/recurrentppo.yml
# (the Zoo names RecurrentPPO `ppo_lstm`). The Zoo reads only the env-id block, so it
# repeats `default` with the merge key `<<`. Frame stacking instead of an LSTM: the
# Zoo's `frame_stack: N` key wraps the VecEnv in SB3's VecFrameStack (Zoo only; in
# `telesurg train` use a longer `ref_history`, up to 600 samples).
default: &default
  policy: MlpLstmPolicy
  n_timesteps: !!float 3e5
  n_envs: 8
  learning_rate: !!float 3e-4
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=[64], activation_fn=nn.Tanh, lstm_hidden_size=64, n_lstm_layers=1)"

TeleSurg/LeadScrew-v0:
  <<: *default
  n_timesteps: !!float 3e5
  env_kwargs:
    axis: z
    reference: surgeon
    ref_history: 20
