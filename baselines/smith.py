"""PI with a Smith predictor for latency inside the control loop."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.base import Controller, as_batch, episode_starts
from baselines.models import discrete_axis
from telesurg_env.params import AxisParams

__all__ = ["SmithPredictor"]


class SmithPredictor:
    """Wrap a controller with a Smith predictor on the axis's linear model.

    The loop's dead time ``d = actuation + sensor latency`` makes the measured
    position react ``d`` late. The predictor runs the zero-order-hold discretisation
    of ``1 / (s (K2 s + K1))`` (python-control), driven by the commanded voltage after
    the known deadzone, twice: undelayed (``y_hat``) and delayed by ``d`` periods
    (``y_hat_d``). The inner controller acts on the corrected measurement
    ``y + y_hat - y_hat_d``: what the encoder will read once the delay has passed.

    Parameters
    ----------
    inner : Controller
        Tracking controller (single-axis observation layout).
    params : AxisParams
        Design model of the axis.
    loop_latency_s : float
        Actuation + sensor latency (s), rounded to whole periods.
    dt : float
        Control period (s).
    """

    def __init__(
        self, inner: Controller, params: AxisParams, *, loop_latency_s: float, dt: float
    ) -> None:
        if not loop_latency_s >= 0:
            raise ValueError(f"loop_latency_s must be >= 0 s, got {loop_latency_s!r}")
        self.inner = inner
        self.params = params
        self.dt = float(dt)
        self.delay = int(round(loop_latency_s / dt))
        sysd = discrete_axis(params, dt)
        self._a = np.asarray(sysd.A)
        self._b = np.asarray(sysd.B)[:, 0]
        self._state: np.ndarray | None = None
        self._y_hist: np.ndarray | None = None

    def _reset(self, n: int) -> None:
        self._state = np.zeros((n, 2))
        self._y_hist = np.zeros((n, self.delay + 1))

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs2, single = as_batch(observation, copy=True)
        n = obs2.shape[0]
        if self._state is None or self._state.shape[0] != n:
            self._reset(n)
        assert self._state is not None and self._y_hist is not None
        starts = episode_starts(episode_start, n)
        self._state[starts] = 0.0
        self._y_hist[starts] = 0.0
        # Model outputs now: undelayed and delayed by `delay` periods.
        y_hat = self._state[:, 0]
        y_hat_d = self._y_hist[:, 0]
        correction_mm = (y_hat - y_hat_d) * 1e3
        obs2[:, 0] += correction_mm
        obs2[:, 2] -= correction_mm
        action, state = self.inner.predict(
            obs2[0] if single else obs2, state, episode_start, deterministic
        )
        volts = np.asarray(action, dtype=np.float64).reshape(n) * self.params.supply_v
        driven = np.abs(volts) >= self.params.deadzone_v
        u = np.where(driven, volts - self.params.gravity_v, 0.0)
        self._state = self._state @ self._a.T + np.outer(u, self._b)
        self._y_hist = np.concatenate([self._y_hist[:, 1:], self._state[:, :1]], axis=1)
        return action, state
