"""Feedforward of the surgeon's motion predicted across the command latency."""

from __future__ import annotations

from collections import deque

import numpy as np

from baselines.base import BatchController, Controller
from telesurg_env.observation import ERROR, M_PER_MM, MM_PER_M, REFERENCE

__all__ = ["PredictiveController"]


class PredictiveController(BatchController):
    """Predict the surgeon's position ``latency_s`` ahead and let ``inner`` track it.

    The arm only receives the reference ``latency_s`` late. This controller keeps its
    own history of the received reference (obs entry 1), fits a straight line (least
    squares) over the last ``window_s``, extrapolates it by the known, measured
    latency, and hands the inner controller an observation whose reference and error
    (entries 1 and 2) are the predicted ones. With ``latency_s = 0`` it is the inner
    controller.

    Parameters
    ----------
    inner : Controller
        The tracking controller (a single-axis env's observation layout).
    latency_s : float
        The command latency to predict across (s), >= 0.
    dt : float
        Control period (s).
    window_s : float
        Length of the fit window (default 0.2 s: long enough to average the IR
        camera's pixel noise, short against the surgeon's 0.8 Hz bandwidth).
    max_speed_m_s : float
        The prediction's slope is clipped to the surgeon's plausible speed.
    """

    _writes_observation = True

    def __init__(
        self,
        inner: Controller,
        *,
        latency_s: float,
        dt: float,
        window_s: float = 0.2,
        max_speed_m_s: float = 0.25,
    ) -> None:
        if not latency_s >= 0:
            raise ValueError(f"latency_s must be >= 0 s, got {latency_s!r}")
        if not dt > 0 or not window_s >= 2 * dt:
            raise ValueError(
                f"need dt > 0 and window_s >= 2 dt, got dt={dt!r}, window_s={window_s!r}"
            )
        self.inner = inner
        self.latency_s = float(latency_s)
        self.dt = float(dt)
        self.n = int(round(window_s / dt))
        self.max_speed_m_s = float(max_speed_m_s)
        self._hist: list[deque[float]] = []
        tt = np.arange(-self.n + 1, 1) * self.dt
        self._tt = tt - tt.mean()
        self._den = float(np.sum(self._tt**2))

    def _allocate(self, n_envs: int) -> None:
        self._hist = [deque(maxlen=self.n) for _ in range(n_envs)]

    def _restart(self, starts: np.ndarray) -> None:
        for i in np.flatnonzero(starts):
            self._hist[i].clear()

    def _act(self, obs: np.ndarray, starts: np.ndarray, deterministic: bool) -> np.ndarray:
        for i, h in enumerate(self._hist):
            h.append(float(obs[i, REFERENCE]) * M_PER_MM)
            ahead = 0.0
            if len(h) == self.n and self.latency_s > 0:
                y = np.fromiter(h, float, self.n)
                slope = float(np.dot(self._tt, y - y.mean()) / self._den)
                slope = min(max(slope, -self.max_speed_m_s), self.max_speed_m_s)
                # The line's value now is mean + slope * (t_now - t_mean).
                now = y.mean() + slope * self._tt[-1]
                ahead = now + slope * self.latency_s - y[-1]
            obs[i, REFERENCE] += ahead * MM_PER_M
            obs[i, ERROR] += ahead * MM_PER_M
        action = self._inner_predict(self.inner, obs, starts, deterministic)
        return action
