"""The controller interface shared by classic controllers and learned policies."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Controller", "as_batch", "episode_starts"]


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


def as_batch(observation: np.ndarray, *, copy: bool = False) -> tuple[np.ndarray, bool]:
    """An observation as a batch ``(n_envs, obs_dim)`` (float64), and whether it was a
    single one (so the action goes back unbatched)."""
    obs = (
        np.array(observation, dtype=np.float64, copy=copy)
        if copy
        else np.asarray(observation, dtype=np.float64)
    )
    single = obs.ndim == 1
    return (obs[None, :] if single else obs), single


def episode_starts(episode_start: np.ndarray | None, n_envs: int) -> np.ndarray:
    """``episode_start`` as one bool per env (all False when not given)."""
    if episode_start is None:
        return np.zeros(n_envs, dtype=bool)
    return np.asarray(episode_start, dtype=bool).reshape(n_envs)
