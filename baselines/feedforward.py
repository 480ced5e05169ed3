"""PI with feedforward deadzone (and gravity) compensation."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.pi import ERROR_INDEX, PIController
from telesurg_env.params import AxisParams

__all__ = ["DeadzoneCompensatedPI"]


class DeadzoneCompensatedPI(PIController):
    """The PI plus the inverse of the deadzone (and, on z, the weight).

    ``u = u_PI + sign(u_PI) * min(|e| / band, 1) * (V_dz + K3 g)``: the inverse of the
    deadzone is added in the direction of the PI's output (so the integral and the
    compensation never cancel inside the deadzone), plus the voltage that holds the
    carriage's weight (``K3 g``, zero on x and y), so that any PI output moves the
    carriage. Near zero error the compensation is smoothed linearly over ``±band_m``
    (default one encoder count): a full jump of 2 V_dz between neighbouring counts
    would chatter. Inside the band the output falls below the threshold and the
    screw's self-locking holds the carriage.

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
        kp_v_m: float = 55.0,
        ki_v_m_s: float = 150.0,
        band_m: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(kp_v_m, ki_v_m_s, **kwargs)
        self.params = params
        self.band_m = float(params.encoder_resolution_m if band_m is None else band_m)
        if not self.band_m > 0:
            raise ValueError(f"band_m must be > 0 m, got {band_m!r}")
        self.offset_v = params.deadzone_v + params.gravity_v

    def _volts(self, err_m: np.ndarray, obs: np.ndarray) -> np.ndarray:
        pi = super()._volts(err_m, obs)
        ramp = np.minimum(np.abs(err_m) / self.band_m, 1.0)
        return pi + self.offset_v * np.sign(pi) * ramp


# The index is re-exported for controllers that build on this one.
__all__ += ["ERROR_INDEX"]
