"""The controller interface shared by classic controllers and learned policies."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """Anything with stable-baselines3's ``predict`` signature.

    ``observation`` is one observation or a batch ``(n_envs, obs_dim)``; the action
    comes back with the matching batch shape. ``episode_start`` (one bool per env)
    tells a stateful controller to reset its internal state for those envs.
    """

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Return ``(action, state)``."""
        ...
