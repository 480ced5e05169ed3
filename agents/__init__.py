"""Learned controllers: stable-baselines3 training, the residual policy, trained agents."""
