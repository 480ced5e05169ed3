"""Classic controllers for the TeleSurg envs (above ``telesurg_env``, never below it).

Every controller satisfies :class:`baselines.base.Controller`, the shape of
stable-baselines3's ``predict``, so one evaluation loop scores PI controllers and
learned policies alike.
"""

from baselines.base import Controller
from baselines.pi import PaperPI, PIController

__all__ = ["Controller", "PIController", "PaperPI"]
