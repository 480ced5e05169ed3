"""Classic controllers for the TeleSurg envs (above ``telesurg_env``, never below it).

Every controller satisfies :class:`baselines.base.Controller`, the shape of
stable-baselines3's ``predict``, so one evaluation loop scores PI controllers and
learned policies alike.
"""

from baselines.base import BatchController, Controller
from baselines.pi import PaperPI, PIController
from baselines.reversal import BrakeBeforeReversal, ReversalBrake

__all__ = [
    "BatchController",
    "BrakeBeforeReversal",
    "Controller",
    "PIController",
    "PaperPI",
    "ReversalBrake",
]
