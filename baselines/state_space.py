"""State-space design: LQI (LQR with integral action) and an observer, python-control."""

from __future__ import annotations

import control
import numpy as np

from baselines.base import BatchController
from baselines.models import discrete_axis
from telesurg_env.observation import ENCODER, M_PER_MM, REFERENCE
from telesurg_env.params import AxisParams
from telesurg_env.plant import inverse_deadzone_v

__all__ = ["LQIController"]


class LQIController(BatchController):
    """Discrete LQI on the linear model, a Kalman observer, and deadzone compensation.

    Design (python-control): the ZOH model ``x_{k+1} = A x_k + B u_k`` (states
    position, velocity) is augmented with the integral of the tracking error and
    :func:`control.dlqr` gives ``u = -K [x - r, v, z]`` (``z``: integral of
    ``r - x``); weights: ``Q = diag(1/e^2,
    1/v^2, q_i)`` with ``e`` = 1 mm, ``v`` = 0.25 m/s, ``R = 1/V_max^2``. The velocity
    is estimated by the steady-state Kalman filter of :func:`control.dlqe` (encoder
    quantisation as measurement noise). The deadzone's inverse
    (:func:`~telesurg_env.plant.inverse_deadzone_v`, the smallest voltage that moves the
    carriage at rest) is added in the direction of the error, smoothed over one
    encoder count of error.

    Parameters
    ----------
    params : AxisParams
        Design model.
    dt : float
        Control period (s).
    error_weight_m, speed_weight_m_s, integral_weight : float
        LQR weights (see above).
    """

    def __init__(
        self,
        params: AxisParams,
        *,
        dt: float,
        error_weight_m: float = 1e-3,
        speed_weight_m_s: float = 0.25,
        integral_weight: float = 1e3,
    ) -> None:
        self.params = params
        self.dt = float(dt)
        sysd = discrete_axis(params, dt)
        a, b = np.asarray(sysd.A), np.asarray(sysd.B)
        a_aug = np.block([[a, np.zeros((2, 1))], [-dt * np.array([[1.0, 0.0]]), np.eye(1)]])
        b_aug = np.vstack([b, [[0.0]]])
        q = np.diag(
            [1 / error_weight_m**2, 1 / speed_weight_m_s**2, integral_weight / error_weight_m**2]
        )
        r = np.array([[1 / params.supply_v**2]])
        k, _, _ = control.dlqr(a_aug, b_aug, q, r)
        self.gain = np.asarray(k)[0]
        res = params.encoder_resolution_m
        l_gain, _, _ = control.dlqe(
            a, np.eye(2), np.array([[1.0, 0.0]]), np.diag([1e-8, 1e-4]), np.array([[res**2 / 12]])
        )
        self._a, self._b = a, b[:, 0]
        self._l = np.asarray(l_gain)[:, 0]
        self._xhat: np.ndarray | None = None
        self._z: np.ndarray | None = None

    def _allocate(self, n_envs: int) -> None:
        self._xhat = np.zeros((n_envs, 2))
        self._z = np.zeros(n_envs)

    def _restart(self, starts: np.ndarray) -> None:
        assert self._xhat is not None and self._z is not None
        self._xhat[starts] = 0.0
        self._z[starts] = 0.0

    def _act(self, obs: np.ndarray, starts: np.ndarray, deterministic: bool) -> np.ndarray:
        assert self._xhat is not None and self._z is not None
        y = obs[:, ENCODER] * M_PER_MM
        r = obs[:, REFERENCE] * M_PER_MM
        # The observer's estimate (predictor form of control.dlqe:
        # x_next = A x + B u + L (y - C x)), used for the control now.
        xhat = self._xhat
        innov = y - xhat[:, 0]
        err = r - xhat[:, 0]
        self._z = self._z + self.dt * err
        k = self.gain
        u = -(k[0] * (xhat[:, 0] - r) + k[1] * xhat[:, 1] + k[2] * self._z)
        p = self.params
        ramp = np.clip(err / p.encoder_resolution_m, -1.0, 1.0)
        volts = np.clip(u + inverse_deadzone_v(p, ramp), -p.supply_v, p.supply_v)
        # Anti-windup: undo the integration while saturated in the error's direction.
        sat = (np.abs(u) > p.supply_v) & (np.sign(u) == np.sign(err))
        self._z = np.where(sat, self._z - self.dt * err, self._z)
        # Time update with the voltage that moves the carriage (after the deadzone).
        u_eff = np.where(np.abs(volts) >= p.deadzone_v, volts - p.gravity_v, 0.0)
        self._xhat = xhat @ self._a.T + np.outer(u_eff, self._b) + np.outer(innov, self._l)
        return (volts / p.supply_v).astype(np.float32)[:, None]
