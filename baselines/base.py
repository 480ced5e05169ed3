"""The controller interface shared by classic controllers and learned policies, and the
base class that holds the batch and episode-start bookkeeping of the classic ones."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["BatchController", "Controller", "as_batch", "episode_starts"]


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


class BatchController(ABC):
    """A classic controller with internal state per env, behind SB3's ``predict``.

    The base does the bookkeeping every such controller needs, once: a single
    observation becomes a batch of one (and its action goes back unbatched), the
    state is allocated for ``n_envs`` whenever the batch size changes, and the envs
    flagged in ``episode_start`` get their state reset before the period is computed.
    A subclass supplies the three hooks :meth:`_allocate`, :meth:`_restart` and
    :meth:`_act`.
    """

    #: Whether :meth:`_act` may write into the batch it is given (then it gets a copy).
    _writes_observation: bool = False

    _n_envs: int | None = None
    #: Whether the observation of the current call was a single one (not batched).
    _single: bool = False

    def reset(self, n_envs: int = 1) -> None:
        """Forget every env's state and allocate it for ``n_envs`` envs."""
        if not n_envs >= 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs!r}")
        self._allocate(int(n_envs))
        self._n_envs = int(n_envs)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """One control period: the action for ``observation`` (single or batched).

        Parameters
        ----------
        observation : np.ndarray
            One observation ``(obs_dim,)`` or a batch ``(n_envs, obs_dim)``.
        state : Any
            Passed through (SB3's recurrent state; unused here).
        episode_start : np.ndarray, optional
            One bool per env: reset that env's state first. Default: none.
        deterministic : bool
            Passed to inner controllers; the classic ones are deterministic.

        Returns
        -------
        tuple[np.ndarray, Any]
            The action, ``(act_dim,)`` or ``(n_envs, act_dim)``, and ``state``.
        """
        obs, single = as_batch(observation, copy=self._writes_observation)
        n = obs.shape[0]
        if self._n_envs != n:
            self.reset(n)
        starts = episode_starts(episode_start, n)
        if starts.any():
            self._restart(starts)
        self._single = single
        action = self._act(obs, starts, deterministic)
        return (action[0] if single else action), state

    def _inner_predict(
        self, inner: Controller, obs: np.ndarray, starts: np.ndarray, deterministic: bool
    ) -> np.ndarray:
        """Call a wrapped controller with the observation in the caller's shape (single
        or batched, as given to :meth:`predict`); its action comes back batched."""
        action, _ = inner.predict(obs[0] if self._single else obs, None, starts, deterministic)
        return np.asarray(action).reshape(obs.shape[0], -1)

    @abstractmethod
    def _allocate(self, n_envs: int) -> None:
        """Create the state of ``n_envs`` envs, at its episode-start value."""

    @abstractmethod
    def _restart(self, starts: np.ndarray) -> None:
        """Reset the state of the envs where ``starts`` (bool, one per env) is True."""

    @abstractmethod
    def _act(self, obs: np.ndarray, starts: np.ndarray, deterministic: bool) -> np.ndarray:
        """The batched action ``(n_envs, act_dim)`` for the batch ``obs`` (float64);
        ``starts`` is handed on to inner controllers."""
