"""PI with a Smith predictor for latency inside the control loop."""

from __future__ import annotations

import numpy as np

from baselines.base import BatchController, Controller
from baselines.models import discrete_axis
from telesurg_env.observation import ENCODER, ERROR, MM_PER_M
from telesurg_env.params import AxisParams

__all__ = ["SmithPredictor"]


class SmithPredictor(BatchController):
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

    _writes_observation = True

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

    def _allocate(self, n_envs: int) -> None:
        self._state = np.zeros((n_envs, 2))
        self._y_hist = np.zeros((n_envs, self.delay + 1))

    def _restart(self, starts: np.ndarray) -> None:
        assert self._state is not None and self._y_hist is not None
        self._state[starts] = 0.0
        self._y_hist[starts] = 0.0

    def _act(self, obs: np.ndarray, starts: np.ndarray, deterministic: bool) -> np.ndarray:
        assert self._state is not None and self._y_hist is not None
        n = obs.shape[0]
        # Model outputs now: undelayed and delayed by `delay` periods.
        y_hat = self._state[:, 0]
        y_hat_d = self._y_hist[:, 0]
        correction_mm = (y_hat - y_hat_d) * MM_PER_M
        obs[:, ENCODER] += correction_mm
        obs[:, ERROR] -= correction_mm
        action = self._inner_predict(self.inner, obs, starts, deterministic)
        volts = np.asarray(action, dtype=np.float64).reshape(n) * self.params.supply_v
        driven = np.abs(volts) >= self.params.deadzone_v
        u = np.where(driven, volts - self.params.gravity_v, 0.0)
        self._state = self._state @ self._a.T + np.outer(u, self._b)
        self._y_hist = np.concatenate([self._y_hist[:, 1:], self._state[:, :1]], axis=1)
        return action
