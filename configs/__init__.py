"""The training hyperparameters, one ``<algo>.yml`` per algorithm (RL Baselines3 Zoo layout).

A package only so that the YAML files ship in the wheel as package data;
:func:`agents.config.load_config` reads them with :mod:`importlib.resources`.
"""
