"""PI with feedforward deadzone (and gravity) compensation."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.pi import ERROR_INDEX, PIController
from telesurg_env.params import PAPER_PI, AxisParams
from telesurg_env.plant import inverse_deadzone_v

__all__ = ["DeadzoneCompensatedPI"]


class DeadzoneCompensatedPI(PIController):
    """The PI plus the inverse of the deadzone.

    ``u = u_PI + V_ff(r)`` with ``r = clip(e / band, -1, 1)`` and ``V_ff`` the plant's
    :func:`~telesurg_env.plant.inverse_deadzone_v`: ``r`` times the smallest voltage
    that moves the carriage at rest in ``r``'s direction (``±deadzone_v`` in both
    directions, the weight included: the threshold is on the armature voltage), so
    that any error beyond the band moves the carriage, up and down alike. Near zero
    error the compensation is smoothed linearly over ``±band_m`` (default one encoder
    count): a full jump of twice the threshold between neighbouring counts would
    chatter; inside the band the output falls below the threshold and the screw's
    self-locking holds the carriage. The integrator restarts whenever the error changes
    sign: an integral of the old sign would otherwise cancel the compensation and stall
    the carriage inside the deadzone (the published gains make the integral dominate).

    Parameters
    ----------
    kp_v_m, ki_v_m_s : float
        PI gains (default: the paper's 55 V/m and 150 V/(m.s)).
    params : AxisParams
        Design knowledge of the axis: deadzone and weight voltage.
    band_m : float, optional
        Smoothing band; default the axis's encoder resolution.
    **kwargs
        Passed to :class:`PIController` (``dt`` is required).
    """

    def __init__(
        self,
        params: AxisParams,
        *,
        kp_v_m: float = PAPER_PI.kp_v_m,
        ki_v_m_s: float = PAPER_PI.ki_v_m_s,
        band_m: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(kp_v_m, ki_v_m_s, **kwargs)
        self.params = params
        self.band_m = float(params.encoder_resolution_m if band_m is None else band_m)
        if not self.band_m > 0:
            raise ValueError(f"band_m must be > 0 m, got {band_m!r}")
        self._prev_err: np.ndarray | None = None

    def _allocate(self, n_envs: int) -> None:
        super()._allocate(n_envs)
        self._prev_err = np.zeros((n_envs, self.n_axes))

    def _restart(self, starts: np.ndarray) -> None:
        super()._restart(starts)
        assert self._prev_err is not None
        self._prev_err[starts] = 0.0

    def _volts(self, err_m: np.ndarray, obs: np.ndarray) -> np.ndarray:
        assert self._integral is not None and self._prev_err is not None
        crossed = np.sign(err_m) * np.sign(self._prev_err) < 0
        self._integral = np.where(crossed, err_m * self.dt, self._integral)
        self._prev_err = err_m.copy()
        pi = super()._volts(err_m, obs)
        ramp = np.clip(err_m / self.band_m, -1.0, 1.0)
        return pi + inverse_deadzone_v(self.params, ramp)


# The index is re-exported for controllers that build on this one.
__all__ += ["ERROR_INDEX"]
