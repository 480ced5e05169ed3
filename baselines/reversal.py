"""Brake before reversing: a wrapper that keeps the single-channel encoder honest."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.base import Controller

__all__ = ["BrakeBeforeReversal"]


class BrakeBeforeReversal:
    """Insert one period at 0 V wherever ``inner`` reverses the motor's direction.

    The paper's single-channel encoder counts in the direction of the commanded
    voltage; reversing while the carriage still moves makes it count the coasting the
    wrong way (the paper's drift). At 0 V the motor brakes by back-EMF (tau = 3.5 ms on
    z, shorter than one 10 ms period) while the count direction stays the old one, so
    after one braking period the reversal is counted right. The price is one period
    of delay at each reversal.
    """

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self._last: np.ndarray | None = None

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        action, state = self.inner.predict(observation, state, episode_start, deterministic)
        a = np.asarray(action, dtype=np.float32)
        if self._last is None or self._last.shape != a.shape:
            self._last = np.zeros_like(a)
        if episode_start is not None:
            starts = np.asarray(episode_start, bool).reshape(-1)
            self._last.reshape(starts.size, -1)[starts] = 0.0
        reverse = np.sign(a) * np.sign(self._last) < 0
        out = np.where(reverse, np.float32(0.0), a)
        self._last = out.copy()
        return out, state
