"""The recorded input is a measurement: its noise, and the loop law that made it.

A recording's ``u`` is what a logger saw, not what the armature got: a few tens of
millivolts of noise on it look harmless beside a 13.8 V supply, but the paper's deadzone
is a 5 V step, and the integrating PI spends long stretches ramping slowly through the
threshold while the carriage is stuck. There every noisy sample that crosses the
threshold tells the model the motor was driven when it was not (0.02 V of noise on a
ramp of 0.1 V/s misplaces the start of motion by about half a second).

When the recording has the reference the loop tracked, the command is a known function
of the record itself: a PI's ``u_k = Kp e_k + Ki sum(e) dt + c`` with ``e = ref - x``
(the encoder reading the controller saw). :func:`reconstruct_input` fits that law by
least squares (gains unknown unless given; the integrator restarted after each stretch
in which the PWM was off; the controller's one-sample lag tried), and uses the law's
output, free of the logger's noise, when the law explains the record down to white
noise. Otherwise the recorded input is used as it is, and the estimated noise is
reported with a warning (errors-in-variables through the deadzone are then the user's
to judge). The choice, the gains and the noise travel in :class:`InputEstimate`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from telesurg_ident.data import Recording
from telesurg_ident.select import Settings

__all__ = ["InputEstimate", "input_noise_v", "reconstruct_input"]

# The thresholds that decide between the loop law and the recorded input are fields of
# :class:`~telesurg_ident.select.Settings`, with their reasons: ``input_min_r2``,
# ``input_max_residual_correlation``, ``input_exact_v`` and ``input_off_min_s``.


@dataclass(frozen=True)
class InputEstimate:
    """The input the identification uses, and how it was obtained.

    Attributes
    ----------
    u : ndarray
        The input used (V): the recorded one, or the loop law's output.
    method : {"recorded", "loop_law"}
        Which.
    noise_rms_v : float
        Noise on the recorded input (V RMS): the loop law's residual, or, without a
        law, a robust estimate from the sample-to-sample differences.
    kp_v_m, ki_v_m_s : float or None
        The loop law's gains (fitted, or as given).
    lag_samples : int or None
        The controller's delay from reading to output, in samples (0 or 1).
    r2 : float or None
        Share of the recorded input's variance the law explains.
    reason : str
        Why this method was chosen, in words.
    """

    u: np.ndarray
    method: str
    noise_rms_v: float
    kp_v_m: float | None = None
    ki_v_m_s: float | None = None
    lag_samples: int | None = None
    r2: float | None = None
    reason: str = ""

    def summary(self) -> dict[str, object]:
        """The JSON-able description (every field but the signal)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "u"}


def input_noise_v(u: np.ndarray) -> float:
    """Robust RMS of white noise on ``u``: the median absolute sample-to-sample
    difference (a smooth command and its occasional jumps barely move the median),
    scaled for Gaussian noise (``diff`` doubles the variance)."""
    d = np.diff(np.asarray(u, dtype=np.float64))
    if d.size == 0:
        return 0.0
    return float(np.median(np.abs(d - np.median(d))) / 0.6745 / np.sqrt(2.0))


def _off_runs(u: np.ndarray, tol_v: float, min_len: int) -> np.ndarray:
    """Samples in runs of at least ``min_len`` with ``|u| <= tol_v`` (PWM off)."""
    small = np.abs(u) <= tol_v
    off = np.zeros_like(small)
    edges = np.flatnonzero(np.diff(np.r_[0, small.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a >= min_len:
            off[a:b] = True
    return off


def _law_columns(
    e: np.ndarray, off: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e, integral of e, segment id)``: the integral restarts after each off run (the
    paper's PI resets its integrator while the PWM is off)."""
    seg = np.cumsum(np.r_[False, off[1:] < off[:-1]])  # a new segment after each off run
    ee = np.where(off, 0.0, e)
    s = np.cumsum(ee) * dt
    starts = np.r_[0, np.flatnonzero(np.diff(seg)) + 1]
    base = np.repeat(np.r_[0.0, s[starts[1:] - 1]], np.diff(np.r_[starts, e.size]))
    return ee, s - base, seg


def reconstruct_input(
    rec: Recording,
    *,
    supply_v: float,
    kp_v_m: float | None = None,
    ki_v_m_s: float | None = None,
    settings: Settings | None = None,
) -> InputEstimate:
    """The input to identify with: the loop law's output where it explains the record,
    else the recorded input (see the module's description).

    Parameters
    ----------
    rec : Recording
        Needs ``ref`` for the loop law.
    supply_v : float
        The driver's supply (V): samples at it are saturated, not the law's.
    kp_v_m, ki_v_m_s : float, optional
        The PI's gains when known (from the recording's controller or the user);
        otherwise fitted.
    settings : Settings, optional
        The thresholds (default :class:`~telesurg_ident.select.Settings`).
    """
    settings = Settings() if settings is None else settings
    u = np.asarray(rec.u, dtype=np.float64)
    sigma0 = input_noise_v(u)
    ctrl = rec.controller or {}
    if kp_v_m is None and ctrl.get("kind") == "pi":
        kp_v_m, ki_v_m_s = float(ctrl["kp_v_m"]), float(ctrl["ki_v_m_s"])
    if rec.ref is None:
        return InputEstimate(
            u, "recorded", sigma0, reason="no reference column: the loop law is unknown"
        )
    dt = rec.dt
    min_len = max(3, int(round(settings.input_off_min_s / dt)))
    off = _off_runs(u, max(4.0 * sigma0, 1e-9), min_len)
    sat = np.abs(u) >= 0.97 * supply_v
    best: InputEstimate | None = None
    for lag in (0, 1):
        e_all = rec.ref - rec.x
        e = np.r_[np.zeros(lag), e_all[: e_all.size - lag]]
        ee, s, seg = _law_columns(e, off, dt)
        n_seg = int(seg.max()) + 1
        offsets = np.zeros((u.size, n_seg))
        offsets[np.arange(u.size), seg] = 1.0
        use = ~off & ~sat
        use[: lag + 1] = False
        if use.sum() < 50:
            continue
        known = kp_v_m is not None and ki_v_m_s is not None
        for _ in range(2):  # least squares, then again without the outliers
            if known:
                target = u - kp_v_m * ee - ki_v_m_s * s  # type: ignore[operator]
                coef, *_ = np.linalg.lstsq(offsets[use], target[use], rcond=None)
                kp, ki = float(kp_v_m), float(ki_v_m_s)  # type: ignore[arg-type]
                c = offsets @ coef
            else:
                x = np.column_stack([ee, s, offsets])
                coef, *_ = np.linalg.lstsq(x[use], u[use], rcond=None)
                kp, ki = float(coef[0]), float(coef[1])
                c = offsets @ coef[2:]
            law = kp * ee + ki * s + c
            r = u - law
            scale = 1.4826 * np.median(np.abs(r[use])) + 1e-12
            use = use & (np.abs(r) <= 5.0 * scale)
        u_hat = np.where(off, 0.0, np.clip(law, -supply_v, supply_v))
        r = (u - u_hat)[~off]
        var_u = float(np.var(u[~off])) or 1.0
        r2 = 1.0 - float(np.var(r)) / var_u
        sigma = float(np.sqrt(np.mean(r * r)))
        rc = r - r.mean()
        rho = float(rc[1:] @ rc[:-1] / max(rc @ rc, 1e-300))
        cand = InputEstimate(u_hat, "loop_law", sigma, kp, ki, lag, r2)
        if best is None or (cand.noise_rms_v < best.noise_rms_v):
            best = cand
            best_rho = rho
    if best is None:
        return InputEstimate(
            u, "recorded", sigma0, reason="too few unsaturated samples to fit a loop law"
        )
    if (best.r2 is not None and best.r2 < settings.input_min_r2) or abs(
        best_rho
    ) > settings.input_max_residual_correlation:
        return InputEstimate(
            u,
            "recorded",
            sigma0,
            best.kp_v_m,
            best.ki_v_m_s,
            best.lag_samples,
            best.r2,
            reason=(
                "a PI law u = Kp (ref - x) + Ki int(ref - x) explains "
                f"{100 * (best.r2 or 0.0):.2f} % of the input's variance but leaves a "
                f"residual that is not white noise (lag-1 correlation {best_rho:.2f}), so "
                "the loop is not that law (saturation with anti-windup, another "
                "controller) and the residual is not noise: the recorded input is used as "
                "it is"
            ),
        )
    if best.noise_rms_v < settings.input_exact_v:
        return InputEstimate(
            u,
            "recorded",
            best.noise_rms_v,
            best.kp_v_m,
            best.ki_v_m_s,
            best.lag_samples,
            best.r2,
            reason="a PI law reproduces the recorded input exactly: used as recorded",
        )
    return InputEstimate(
        best.u,
        "loop_law",
        best.noise_rms_v,
        best.kp_v_m,
        best.ki_v_m_s,
        best.lag_samples,
        best.r2,
        reason=(
            f"the recorded input carries {best.noise_rms_v * 1e3:.1f} mV RMS of white noise "
            "about a PI law, whose output is used instead (noise on u misplaces samples "
            "across the deadzone threshold)"
        ),
    )
