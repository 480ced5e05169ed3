"""The paper's PI controller ([1], "Controller design"), and its general form.

[1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012:
"a proportional gain and integrator, with gain constants of Ki = 150 V/m/s and
Kp = 55 V/m ... The integrator is limited in order to prevent integrator wind-up ...
All of the axes are controlled with identical controllers ... The reduction of power
consumption is achieved by switching the PWM off when the position error is within a
1 mm error band for a duration of 5 s."
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from baselines.base import BatchController
from telesurg_env.observation import ERROR, M_PER_MM
from telesurg_env.params import PAPER_PI

__all__ = ["PIController", "PaperPI", "pi_law"]

#: Index of "received reference - encoder reading" (mm) in an axis's observation block
#: (:data:`telesurg_env.observation.ERROR`).
ERROR_INDEX = ERROR


class PIController(BatchController):
    """A discrete PI controller on the observed tracking error, with anti-windup and
    the paper's PWM power-saving rule. Reads only the observation.

    ``u = Kp e + Ki * integral(e)``, the integral advanced by forward Euler each
    period and clamped so that ``|Ki * integral| <= integrator_limit_v`` (the paper's
    "limited integrator"); the output is saturated to the supply and returned as the
    env's normalised action ``u / supply_v``. Power saving: once the error has stayed
    inside ``±power_save_band_m`` for ``power_save_after_s`` (counted in whole
    periods: 500 at 10 ms), the output is 0 (PWM off) from the next period until the
    error leaves the band; the integrator is then reset.

    Parameters
    ----------
    kp_v_m : float
        Proportional gain (V/m), >= 0.
    ki_v_m_s : float
        Integral gain (V/(m.s)), >= 0.
    dt : float
        Control period of the env (s), ``env.unwrapped.dt``.
    supply_v : float
        Voltage that the action 1.0 stands for (13.8 V).
    integrator_limit_v : float
        Largest integral contribution (V); default the supply.
    power_save_band_m, power_save_after_s : float
        The paper's 1 mm band and 5 s; ``power_save_after_s=inf`` disables the rule.
    n_axes : int
        Axes in the observation (1 single-axis env; 3 for x, y, z of the 4-DOF env,
        whose theta is driven by :meth:`theta_action`).
    block_size : int
        Length of one axis's observation block (4 + ref_history:
        :class:`telesurg_env.observation.ObservationLayout`).
    """

    def __init__(
        self,
        kp_v_m: float,
        ki_v_m_s: float,
        *,
        dt: float,
        supply_v: float = 13.8,
        integrator_limit_v: float | None = None,
        power_save_band_m: float = PAPER_PI.power_save_band_m,
        power_save_after_s: float = PAPER_PI.power_save_after_s,
        n_axes: int = 1,
        block_size: int = 8,
    ) -> None:
        for name, value in (("kp_v_m", kp_v_m), ("ki_v_m_s", ki_v_m_s)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(
                    f"{name} must be a finite gain >= 0 (V/m or V/(m.s)), got {value!r}"
                )
        if not dt > 0:
            raise ValueError(f"dt must be > 0 s, got {dt!r}")
        self.kp_v_m = float(kp_v_m)
        self.ki_v_m_s = float(ki_v_m_s)
        self.dt = float(dt)
        self.supply_v = float(supply_v)
        self.integrator_limit_v = float(
            supply_v if integrator_limit_v is None else integrator_limit_v
        )
        self.power_save_band_m = float(power_save_band_m)
        self.power_save_after_s = float(power_save_after_s)
        self.n_axes = int(n_axes)
        self.block_size = int(block_size)
        # Periods (an integer count: no float round-off) after which the PWM goes off.
        self._save_after_periods = (
            np.inf
            if np.isinf(self.power_save_after_s)
            else max(1, round(self.power_save_after_s / self.dt))
        )
        self._integral: np.ndarray | None = None
        self._in_band_periods: np.ndarray | None = None
        #: Each axis's tracking error in the observation.
        self._error_index = ERROR_INDEX + self.block_size * np.arange(self.n_axes)

    def _allocate(self, n_envs: int) -> None:
        self._integral = np.zeros((n_envs, self.n_axes))
        self._in_band_periods = np.zeros((n_envs, self.n_axes), dtype=np.int64)  # periods in band

    def _restart(self, starts: np.ndarray) -> None:
        assert self._integral is not None and self._in_band_periods is not None
        self._integral[starts] = 0.0
        self._in_band_periods[starts] = 0

    def _act(self, obs: np.ndarray, starts: np.ndarray, deterministic: bool) -> np.ndarray:
        # (In place, on arrays of a few elements: np.clip and np.where cost several
        # times the arithmetic here, and this runs once per control period.)
        periods, integral = self._in_band_periods, self._integral
        assert integral is not None and periods is not None
        err_m = self._error_m(obs)
        # Power saving: PWM off after power_save_after_s inside the band.
        periods += 1
        periods[np.abs(err_m) > self.power_save_band_m] = 0
        sleeping = periods > self._save_after_periods
        lim = self.integrator_limit_v / self.ki_v_m_s if self.ki_v_m_s > 0 else 0.0
        integral += err_m * self.dt
        np.minimum(integral, lim, out=integral)
        np.maximum(integral, -lim, out=integral)
        integral[sleeping] = 0.0
        volts = self._volts(err_m, obs)
        volts = np.minimum(volts, self.supply_v)
        np.maximum(volts, -self.supply_v, out=volts)
        volts[sleeping] = 0.0
        volts /= self.supply_v
        return volts.astype(np.float32)

    def _error_m(self, obs: np.ndarray) -> np.ndarray:
        """The tracking error the controller acts on, per env and axis (m)."""
        return obs[:, self._error_index] * M_PER_MM

    def _volts(self, err_m: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Armature voltage before saturation (the integral is already updated)."""
        assert self._integral is not None
        return self.kp_v_m * err_m + self.ki_v_m_s * self._integral


class PaperPI(PIController):
    """The paper's PI exactly as published: Kp = 55 V/m, Ki = 150 V/(m.s), no
    derivative term, a limited integrator, PWM off after 5 s inside a 1 mm band [1]
    (the numbers live in :data:`telesurg_env.params.PAPER_PI`)."""

    KP_V_M = PAPER_PI.kp_v_m
    KI_V_M_S = PAPER_PI.ki_v_m_s

    def __init__(self, *, dt: float, **kwargs: Any) -> None:
        super().__init__(self.KP_V_M, self.KI_V_M_S, dt=dt, **kwargs)


@njit(cache=True)
def pi_law(
    err_m: np.ndarray,
    off: np.ndarray,
    dt: float,
    kp_v_m: float,
    ki_v_m_s: float,
    integrator_limit_v: float,
    supply_v: float,
    integral_v: float = 0.0,
    hold: bool = False,
    jacobian: bool = False,
    conditional: bool = False,
    integrate_first: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:class:`PIController`'s output (V, before it is normalised) over a whole record
    of tracking errors ``err_m``, one per period, with its PWM off where ``off`` is
    True (the power-saving rule's decision, given rather than re-derived, so that a
    loop with another rule can be read too).

    The same law as :meth:`PIController._act`: the integral contribution ``w = Ki *
    integral`` advanced by forward Euler and clamped to ``+-integrator_limit_v``, the
    output ``Kp e + w`` saturated to the supply, and while off the output 0 and the
    integral reset (``hold=True`` keeps it instead, for a loop that freezes its
    integrator). ``integral_v`` is ``w`` before the first period (0 from a reset).
    ``conditional=True`` is another loop's anti-windup, conditional integration (Astrom
    and Hagglund, *Advanced PID Control*, 2006, section 3.5): the integral is not
    advanced in a period whose output before the advance, ``Kp e + w``, is saturated
    with the error pushing it further (the clamp still applies); :class:`PIController`
    does not do this. ``integrate_first=False`` is another loop's order: the output
    ``Kp e + w`` with the integral before this period's advance, then the advance
    (:class:`PIController` advances first).

    Returns ``(u, w, jac)``: the output and the integral contribution after each
    period, and with ``jacobian`` the output's derivatives by ``(Kp, Ki, integral_v,
    integrator_limit_v)``, one row per period (else an empty array). The
    identification fits a recording's loop with it
    (:func:`telesurg_ident.inputs.reconstruct_input`); a test holds it to the
    controller's own actions, period for period."""
    n = err_m.size
    u = np.empty(n)
    w_out = np.empty(n)
    jac = np.zeros((n if jacobian else 0, 4))
    w = integral_v
    # dw by (Kp, Ki, integral_v, limit); Kp never enters w.
    dw_ki, dw_w0, dw_lim = 0.0, 1.0, 0.0
    for k in range(n):
        e = err_m[k]
        if off[k]:
            if not hold:
                w = 0.0
                dw_ki = dw_w0 = dw_lim = 0.0
            u[k] = 0.0
            w_out[k] = w
            continue
        v0 = kp_v_m * e + w
        # The integral the output is taken from, and its derivatives: as it was (the
        # output first) or after this period's advance.
        out_w, out_ki, out_w0, out_lim = w, dw_ki, dw_w0, dw_lim
        pre = w + ki_v_m_s * e * dt
        if conditional and ((v0 > supply_v and e > 0.0) or (v0 < -supply_v and e < 0.0)):
            pass  # held: w and its derivatives as they were
        elif pre > integrator_limit_v:
            w, dw_ki, dw_w0, dw_lim = integrator_limit_v, 0.0, 0.0, 1.0
        elif pre < -integrator_limit_v:
            w, dw_ki, dw_w0, dw_lim = -integrator_limit_v, 0.0, 0.0, -1.0
        else:
            w = pre
            dw_ki += e * dt
        if integrate_first:
            out_w, out_ki, out_w0, out_lim = w, dw_ki, dw_w0, dw_lim
        v = kp_v_m * e + out_w
        if v > supply_v:
            u[k] = supply_v
        elif v < -supply_v:
            u[k] = -supply_v
        else:
            u[k] = v
            if jacobian:
                jac[k, 0] = e
                jac[k, 1] = out_ki
                jac[k, 2] = out_w0
                jac[k, 3] = out_lim
        w_out[k] = w
    return u, w_out, jac
