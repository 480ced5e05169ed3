"""Brake before reversing: keeps the paper's single-channel encoder honest.

:class:`ReversalBrake` is the rule, once; :class:`BrakeBeforeReversal` wraps a
controller with it, and the residual agents (:class:`agents.residual.ResidualCore`)
put their combined action through the same rule.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.base import Controller

__all__ = ["BrakeBeforeReversal", "ReversalBrake"]


class ReversalBrake:
    """Replace an action by 0 V for one period wherever it reverses the last one.

    The paper's single-channel encoder counts in the direction of the commanded
    voltage; reversing while the carriage still moves makes it count the coasting the
    wrong way (the paper's drift). At 0 V the motor brakes by back-EMF (tau = 3.5 ms on
    z, shorter than one 10 ms period) while the count direction stays the old one, so
    after one braking period the reversal is counted right. The price is one period
    of delay at each reversal.

    The brake remembers the last action it let through, per env; an env's memory is
    cleared at its episode start (and whenever the action's shape changes), so the
    first action of an episode is never braked.
    """

    def __init__(self) -> None:
        self._last: np.ndarray | None = None

    def __call__(self, action: np.ndarray, episode_start: np.ndarray | None = None) -> np.ndarray:
        """The action to send: ``action`` (float32), with 0 wherever it reverses.

        Parameters
        ----------
        action : np.ndarray
            The action, ``(act_dim,)`` or ``(n_envs, act_dim)``.
        episode_start : np.ndarray, optional
            One bool per env: forget that env's last action first.

        Returns
        -------
        np.ndarray
            The braked action, float32, shaped like ``action``.
        """
        a = np.asarray(action, dtype=np.float32)
        if self._last is None or self._last.shape != a.shape:
            self._last = np.zeros_like(a)
        if episode_start is not None:
            starts = np.asarray(episode_start, bool).reshape(-1)
            self._last.reshape(starts.size, -1)[starts] = 0.0
        reverse = np.sign(a) * np.sign(self._last) < 0
        out = np.where(reverse, np.float32(0.0), a)
        self._last = out.copy()
        return out


class BrakeBeforeReversal:
    """Controller ``inner`` behind a :class:`ReversalBrake`: one period at 0 V wherever
    it reverses the motor's direction.

    Parameters
    ----------
    inner : Controller
        The controller whose actions are braked.
    """

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.brake = ReversalBrake()

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The inner controller's action, braked before each reversal."""
        action, state = self.inner.predict(observation, state, episode_start, deterministic)
        return self.brake(action, episode_start), state
