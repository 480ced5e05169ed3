"""The recorded input is a measurement: its noise, and the loop law that made it.

A recording's ``u`` is what a logger saw, not what the armature got: a few tens of
millivolts of noise on it look harmless beside a 13.8 V supply, but the paper's deadzone
is a 5 V step, and the integrating PI spends long stretches ramping slowly through the
threshold while the carriage is stuck. There every noisy sample that crosses the
threshold tells the model the motor was driven when it was not (0.02 V of noise on a
ramp of 0.1 V/s misplaces the start of motion by about half a second).

When the recording has the reference the loop tracked, the command is a known function
of the record itself. :func:`reconstruct_input` fits the loop that made it, in two
steps. First a linear PI law, ``u_k = Kp e_k + Ki sum(e) dt + c`` with ``e = ref - x``
(the encoder reading the controller saw) and a constant ``c`` per stretch between
PWM-off runs, by least squares (gains unknown unless given; the controller's
one-sample lag tried). From there, the loop's own law,
:func:`baselines.pi.pi_law` (the integrator clamped at its limit, the output
saturated, the integrator reset while the PWM is off), by robust nonlinear least
squares, with each near-zero run decided as the PWM off or the controller running
through it. The constant per stretch is estimated from that stretch's noisy samples (a
few mV off with 0.1 V of noise, and a few mV on the ramp through the threshold move
every start of motion), and a clamped integrator is no running sum at all: the own law
has neither error. Its output, free of the logger's noise, is used when it explains the
record down to white noise (R^2, the residual's lag-1 correlation, and no samples far
outside its spread, which a derivative's kicks leave); the linear law only when it
explains the record clearly better (then the loop is not that law). Otherwise the
recorded input is used as it is, with the reason, and the diagnosis warns of the
estimated noise (errors-in-variables through the deadzone are then the user's to
judge). Without a reference there is no law to fit: the recorded input is averaged
over 20 ms, centred, between its jumps (:func:`smoothed_input`; a new user's noisy
no-effect records without ref had false effects reported on 5 of 11 with the input
as recorded, 1 smoothed). The choice, the gains and the noise travel in
:class:`InputEstimate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import least_squares

from baselines.pi import pi_law
from telesurg_ident.data import Recording
from telesurg_ident.select import Settings

__all__ = ["InputEstimate", "input_noise_v", "reconstruct_input", "smoothed_input"]

#: The linear law (a constant per stretch) is used instead of the loop's own only if
#: its residual RMS is under this share of the own law's: then the loop is not that
#: law (it holds its integrator, or has no clamp). Its constants fit the noise too, so
#: it always comes out a little lower; 2 % is over that.
LINEAR_BETTER = 0.98
#: A law that explains the record leaves white noise: no sample beyond
#: ``OUTLIER_SIGMAS`` times the residual's robust spread (for Gaussian noise, one in
#: 8e14). More than ``OUTLIER_MIN`` such samples, and more than ``OUTLIER_SHARE`` of
#: them, mean the law misses part of the loop (a PID's derivative kicks; 0 on the
#: benchmark's 125 records that reconstruct_input reads through a law, but for each
#: record's last sample, which its logger repeats).
OUTLIER_SIGMAS = 8.0
#: The exact law is fitted again at its own residual's spread when that is under this
#: share of the scale it was fitted at (the linear law's spread): see
#: :func:`reconstruct_input`.
REFIT_SPREAD_SHARE = 0.5
#: With the gains unknown and the law still under ``Settings.input_min_r2``, it is
#: fitted again from these multiples of the linear law's Ki: see
#: :func:`reconstruct_input`.
KI_RESTARTS = (2.0, 4.0)
#: A fitted integral at the record's first sample is taken as 0 (a controller started
#: from its reset) when 0 raises the law's cost by under chi-squared's 95 % point for one
#: parameter: the data cannot tell them apart. Estimated from noisy samples it comes out
#: a fraction of a millivolt off, and with no PWM-off run to reset it that offset lasts
#: the whole record: a new user's sines (20 mV of noise, gains given) had 0.12 mV,
#: which moved every start of motion through the deadzone enough that the true
#: friction's replay lost 25 times its loss under the clean input.
ZERO_INTEGRAL_CHI2 = 3.84
#: The loop laws tried: the first, and where it does not explain the record the
#: others, the one that explains it with the smallest residual kept. The project's PI
#: (the integrator advanced, clamped at its limit, then the output), conditional
#: integration (the integrator held while the output saturates with the error pushing
#: it further: Astrom and Hagglund, *Advanced PID Control*, 2006, section 3.5), that
#: with the output taken before the advance ("output first"), and the clamp in that
#: order. A new user's loops with conditional integration, output first, were read as
#: no law at all (R^2 98 %, or 99.99 % with a correlated residual), and their noisy
#: input used as recorded.
#: Each by its name: ``(conditional, integrate_first)`` of :func:`baselines.pi.pi_law`.
LAWS: dict[str, tuple[bool, bool]] = {
    "clamp": (False, True),
    "conditional": (True, True),
    "conditional, output first": (True, False),
    "clamp, output first": (False, False),
}
OUTLIER_MIN = 5
OUTLIER_SHARE = 5e-4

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
    method : {"recorded", "loop_law", "smoothed"}
        Which ("smoothed": the recorded input averaged between its jumps, where there
        is no reference for a law: :func:`smoothed_input`).
    noise_rms_v : float
        Noise on the recorded input (V RMS): the loop law's residual, or, without a
        law, a robust estimate from its second differences (:func:`input_noise_v`).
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
    #: The noise left in ``u`` after smoothing (``method`` "smoothed": the noise over
    #: the square root of the window's samples); None for the other methods.
    noise_left_v: float | None = None
    #: The fitted law's kind, a name of :data:`LAWS` ("clamp" is the project's PI:
    #: the integrator clamped at its limit, advanced before the output); None without
    #: a law.
    anti_windup: str | None = None

    def summary(self) -> dict[str, object]:
        """The JSON-able description (every field but the signal)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "u"}


def input_noise_v(u: np.ndarray) -> float:
    """Robust RMS of white noise on ``u``: the median absolute deviation of its second
    differences, scaled for Gaussian noise (a second difference of white noise has six
    times its variance). A command's slope (the loop tracking a moving reference, the
    integrator ramping through the deadzone) cancels in the second difference; its
    encoder steps and jumps are outliers the median passes over. (First differences
    took the slope for noise: on 55 noise-free benchmark records they read a median of
    14.7 mV and up to 123 mV, against 0.23 and 3.9 mV; on their noisy twins they were
    off by a median of 26 %, second differences by 0.8 %.) An isolated step makes two
    outliers of a second difference, not one, so the median passes over steps in up to
    about a quarter of the samples, and content near the Nyquist frequency weighs more."""
    d = np.diff(np.asarray(u, dtype=np.float64), n=2)
    if d.size == 0:
        return 0.0
    return float(np.median(np.abs(d - np.median(d))) / 0.6745 / np.sqrt(6.0))


def _smooth_half(dt: float, settings: Settings) -> int:
    """Samples either side of the centre in :func:`smoothed_input`'s window."""
    return int(round(0.5 * settings.input_smooth_s / dt))


def smoothed_input(u: np.ndarray, dt: float, sigma_v: float, settings: Settings) -> np.ndarray:
    """``u`` averaged over ``settings.input_smooth_s``, centred, within each stretch
    between its jumps (a sample-to-sample step over ``settings.input_jump_sigmas``
    times ``sigma_v``): the window shrinks towards a jump so that it never reaches
    across one, and is a single sample at the jump itself. A linear ramp comes back
    unchanged; white noise of ``sigma_v`` falls by the square root of the window's
    length. Unchanged when ``sigma_v`` is 0 or the window is under three samples."""
    u = np.asarray(u, dtype=np.float64)
    half = _smooth_half(dt, settings)
    if sigma_v <= 0.0 or half < 1 or u.size < 3:
        return u.copy()
    jump = np.abs(np.diff(u)) > settings.input_jump_sigmas * sigma_v
    # Each sample's stretch [start, end): stretches are cut after every jump.
    cut = np.flatnonzero(jump) + 1
    start = np.zeros(u.size, dtype=np.int64)
    end = np.full(u.size, u.size, dtype=np.int64)
    if cut.size:
        idx = np.searchsorted(cut, np.arange(u.size), side="right")
        bounds_lo = np.r_[0, cut]
        bounds_hi = np.r_[cut, u.size]
        start, end = bounds_lo[idx], bounds_hi[idx]
    i = np.arange(u.size)
    h = np.minimum(np.minimum(half, i - start), end - 1 - i)
    c = np.r_[0.0, np.cumsum(u)]
    return (c[i + h + 1] - c[i - h]) / (2 * h + 1)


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


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of each run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _stretch_mean(v: np.ndarray, seg: np.ndarray, use: np.ndarray, n_seg: int) -> np.ndarray:
    """Each sample's stretch's mean of ``v`` over the ``use`` samples (0 where a
    stretch has none)."""
    count = np.maximum(np.bincount(seg[use], minlength=n_seg), 1)
    return (np.bincount(seg[use], v[use], minlength=n_seg) / count)[seg]


def _spread(r: np.ndarray) -> float:
    """The robust spread of residuals ``r`` (1.4826 times their median absolute value:
    the standard deviation for Gaussian noise), at least 1 uV."""
    return max(1.4826 * float(np.median(np.abs(r))), 1e-6)


def _r2(u: np.ndarray, law: np.ndarray, off: np.ndarray) -> float:
    """The share of the recorded input's variance (PWM on) that ``law`` explains."""
    on = ~off
    return 1.0 - float(np.var((u - law)[on])) / (float(np.var(u[on])) or 1.0)


def _robust_cost(r: np.ndarray, scale: float) -> float:
    """``soft_l1``'s cost of residuals ``r`` at ``scale``: the loss the exact law is
    fitted with (a sample far off the law, a glitch, counts linearly)."""
    z = (r / scale) ** 2
    return float(np.sum(2.0 * (np.sqrt(1.0 + z) - 1.0)))


def _robust_fit(
    residual: Callable[[np.ndarray], np.ndarray],
    jacobian: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    scale: float,
    x_scale: np.ndarray,
) -> np.ndarray:
    """The loop law's parameters by scipy's bounded robust least squares (soft-L1 at
    ``scale``, at most 30 evaluations) from ``x0``. The sparse trust-region solver
    (lsmr) works in a 2-D subspace, and with a single free parameter (the clamp's
    limit alone, once the gains are given and the first integral is held at 0) its
    bounded step raised scipy's ``IndexError`` (a new user's record): one parameter
    takes the exact solver."""
    res = least_squares(
        residual,
        x0,
        jac=jacobian,
        bounds=bounds,
        loss="soft_l1",
        f_scale=scale,
        x_scale=x_scale,
        max_nfev=30,
        tr_solver="lsmr" if x0.size > 1 else "exact",
    )
    return res.x


def _exact_law(
    u: np.ndarray,
    e: np.ndarray,
    off: np.ndarray,
    dt: float,
    supply_v: float,
    start: tuple[float, float, float],
    known: bool,
    scale: float,
    conditional: bool = False,
    integrate_first: bool = True,
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """The loop law itself (:func:`baselines.pi.pi_law`: the integrator clamped at
    its limit, the output saturated, the integrator reset while the PWM is off),
    fitted to the recorded ``u`` by robust nonlinear least squares from ``start``
    (Kp, Ki and the integral at the first sample; the limit starts at the supply).

    The linear law's constant per stretch between PWM-off runs stands for what the
    integrator held; it is estimated from that stretch's noisy samples, a few mV off
    on a record with 0.1 V of noise, and a few mV on the ramp through the deadzone
    threshold moves every start of motion. The law has none: after a reset the
    integral is 0, and a clamp is the limit. Each run of near-zero samples is decided
    in order along the record: the PWM off (the output 0, the integrator reset), or
    the controller running through it (a PI passing slowly through zero, or a loop
    that never switches off), whichever explains the run and the stretch after it
    better. ``conditional``, ``integrate_first``: another loop's anti-windup and
    order (see :func:`baselines.pi.pi_law`). Returns the law's output, the off mask it used
    and the gains."""
    n = u.size
    runs = _runs(off)
    running = np.zeros(n, dtype=np.bool_)

    def law(
        err: np.ndarray,
        mask: np.ndarray,
        kp: float,
        ki: float,
        limit: float,
        w0: float,
        jacobian: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return pi_law(
            err,
            mask,
            dt,
            kp,
            ki,
            limit,
            supply_v,
            w0,
            False,
            jacobian,
            conditional,
            integrate_first,
        )

    def decide(kp: float, ki: float, limit: float, w0: float) -> np.ndarray:
        mask = np.zeros(n, dtype=np.bool_)
        w, pos = w0, 0
        for j, (a, b) in enumerate(runs):
            if a > pos:
                w = float(law(e[pos:a], running[pos:a], kp, ki, limit, w)[1][-1])
            stop = runs[j + 1][0] if j + 1 < len(runs) else n
            trial = np.zeros(stop - a, dtype=np.bool_)
            trial[: b - a] = True
            u_off, w_off, _ = law(e[a:stop], trial, kp, ki, limit, w)
            u_on, w_on, _ = law(e[a:stop], running[a:stop], kp, ki, limit, w)
            target = u[a:stop]
            if _robust_cost(u_on - target, scale) < _robust_cost(u_off - target, scale):
                w = float(w_on[b - a - 1])
            else:
                mask[a:b] = True
                w = float(w_off[b - a - 1])
            pos = b
        return mask

    lo = np.array([0.0, 0.0, -supply_v, 0.0])
    hi = np.array([np.inf, np.inf, supply_v, 10.0 * supply_v])

    # Kp, Ki (unless given), the integral at the first sample, the limit.
    free = np.array([2, 3] if known else [0, 1, 2, 3])

    def fit(mask: np.ndarray, p0: np.ndarray, free: np.ndarray = free) -> np.ndarray:
        on = ~mask
        full = p0.copy()

        def run(q: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            full[free] = q
            return law(e, mask, full[0], full[1], full[3], full[2], jacobian)

        out = p0.copy()
        out[free] = _robust_fit(
            lambda q: (run(q, False)[0] - u)[on],
            lambda q: run(q, True)[2][on][:, free],
            np.clip(p0[free], lo[free] + 1e-12, hi[free] - 1e-12),
            (lo[free], hi[free]),
            scale,
            np.maximum(np.abs(p0[free]), 1.0),
        )
        return out

    p = np.array([start[0], start[1], start[2], supply_v])
    mask = decide(p[0], p[1], p[3], p[2])
    for _ in range(2):
        p = fit(mask, p)
        again = decide(p[0], p[1], p[3], p[2])
        if np.array_equal(again, mask):
            break
        mask = again
    out = law(e, mask, p[0], p[1], p[3], p[2])[0]
    if p[2] != 0.0:
        # The integral at the first sample: 0 (a reset) unless the data say otherwise
        # (ZERO_INTEGRAL_CHI2), the other free parameters refitted with it held.
        p0 = p.copy()
        p0[2] = 0.0
        p0 = fit(mask, p0, free[free != 2])
        out0 = law(e, mask, p0[0], p0[1], p0[3], 0.0)[0]
        on = ~mask
        rise = _robust_cost((out0 - u)[on], scale) - _robust_cost((out - u)[on], scale)
        if rise < ZERO_INTEGRAL_CHI2:
            p, out = p0, out0
    return out, mask, (float(p[0]), float(p[1]))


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
        smooth = smoothed_input(u, rec.dt, sigma0, settings)
        if np.array_equal(smooth, u):
            return InputEstimate(
                u, "recorded", sigma0, reason="no reference column: the loop law is unknown"
            )
        n_window = 2 * _smooth_half(rec.dt, settings) + 1
        return InputEstimate(
            smooth,
            "smoothed",
            sigma0,
            noise_left_v=sigma0 / math.sqrt(n_window),
            reason=(
                "no reference column: the loop law is unknown, so the recorded input is "
                f"averaged over {1e3 * settings.input_smooth_s:g} ms between its jumps "
                f"(steps over {settings.input_jump_sigmas:g} times its "
                f"{1e3 * sigma0:.1f} mV of noise)"
            ),
        )
    # The project's law first; where it does not explain the record, the other
    # loops' (LAWS), the one with the smallest residual kept: the two orders of
    # conditional integration are a period's advance of the integral apart, and both
    # can pass.
    own, *other_laws = LAWS
    first, failed = _law_estimate(rec, u, sigma0, kp_v_m, ki_v_m_s, supply_v, settings, own)
    if not failed:
        return first
    others = [
        _law_estimate(rec, u, sigma0, kp_v_m, ki_v_m_s, supply_v, settings, law)[0]
        for law in other_laws
    ]
    read = [o for o in others if o.method == "loop_law"]
    return min(read, key=lambda o: o.noise_rms_v) if read else first


def _law_estimate(
    rec: Recording,
    u: np.ndarray,
    sigma0: float,
    kp_v_m: float | None,
    ki_v_m_s: float | None,
    supply_v: float,
    settings: Settings,
    law: str,
) -> tuple[InputEstimate, bool]:
    """:func:`reconstruct_input`'s loop law of kind ``law`` (one of :data:`LAWS`).
    Returns the estimate and whether a law was fitted that does not explain the record
    (the recorded input used for that reason)."""
    anti_windup = law
    kind = LAWS[law]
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
        use = ~off & ~sat
        use[: lag + 1] = False
        if use.sum() < 50:
            continue
        known = kp_v_m is not None and ki_v_m_s is not None
        for _ in range(2):  # least squares, then again without the outliers
            # A constant per stretch, solved by taking each stretch's mean out of the
            # columns and the target (Frisch-Waugh: the same fit as a column per
            # stretch, without the record-long columns).
            def mean(v: np.ndarray) -> np.ndarray:
                return _stretch_mean(v, seg, use, n_seg)  # noqa: B023 (used at once)

            if known:
                kp, ki = float(kp_v_m), float(ki_v_m_s)  # type: ignore[arg-type]
            else:
                x = np.column_stack([ee - mean(ee), s - mean(s)])
                coef, *_ = np.linalg.lstsq(x[use], (u - mean(u))[use], rcond=None)
                kp, ki = float(coef[0]), float(coef[1])
            c = mean(u - kp * ee - ki * s)
            law = kp * ee + ki * s + c
            r = u - law
            scale = 1.4826 * np.median(np.abs(r[use])) + 1e-12
            use = use & (np.abs(r) <= 5.0 * scale)
        u_lin = np.where(off, 0.0, np.clip(law, -supply_v, supply_v))
        scale = _spread((u - u_lin)[~off])
        c0 = float(c[0])

        def exact(ki0: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
            """The exact law from the linear law's Kp and ``ki0``, refitted at its own
            spread where that is far under the linear law's."""
            start = (kp, ki0, c0)  # noqa: B023 (used at once)
            fitted = _exact_law(u, e, off, dt, supply_v, start, known, scale, *kind)  # noqa: B023
            # The robust loss's scale is the linear law's residual spread. Where that
            # law cannot follow the loop (an integrator clamped for long), it is volts,
            # the soft-L1 fit is then nearly least squares and can stop short: a new
            # user's Kp 500 / Ki 1500 loop was fitted at 530 / 1394 (R^2 77 %, the
            # noisy record used), from Ki 698. Refitted from there at the exact law's
            # own spread it is 500 / 1500 (R^2 99.99 %); kept if it explains the record
            # better at that scale. (Gains given, only the first integral and the limit
            # are fitted, and the first fit holds: refitted, benchmark seed 2105's input
            # came out further from the clean one, 1.25 mV near the threshold against
            # 1.02.)
            spread = _spread((u - fitted[0])[~fitted[1]])
            if not known and spread < REFIT_SPREAD_SHARE * scale:  # noqa: B023
                kp1, ki1 = fitted[2]
                start = (kp1, ki1, c0)  # noqa: B023 (used at once)
                again = _exact_law(u, e, off, dt, supply_v, start, known, spread, *kind)  # noqa: B023
                if _robust_cost((u - again[0])[~again[1]], spread) < _robust_cost(
                    (u - fitted[0])[~fitted[1]], spread
                ):
                    fitted = again
            return fitted

        u_ex, off_ex, (kp_ex, ki_ex) = exact(ki)
        if not known and _r2(u, u_ex, off_ex) < settings.input_min_r2:
            # Still not the law: the gain fit may sit in a local minimum (a new user's
            # Kp 500 / Ki 1500 loop at 504 / 436, R^2 58 %, from the linear law's Ki
            # 376; from twice or four times that Ki, 500 / 1500). A law that explains
            # the record better from a larger Ki is kept. (From a Ki of 0 or below,
            # a multiple is the same start: nothing to try.)
            for factor in KI_RESTARTS if ki > 0.0 else ():
                trial = exact(ki * factor)
                if _r2(u, trial[0], trial[1]) > _r2(u, u_ex, off_ex):
                    u_ex, off_ex, (kp_ex, ki_ex) = trial
        variants = [(u_ex, off_ex, kp_ex, ki_ex), (u_lin, off, kp, ki)]
        chosen: tuple[InputEstimate, float] | None = None
        for u_hat, off_v, kp_v, ki_v in variants:
            r = (u - u_hat)[~off_v]
            var_u = float(np.var(u[~off_v])) or 1.0
            r2 = 1.0 - float(np.var(r)) / var_u
            sigma = float(np.sqrt(np.mean(r * r)))
            rc = r - r.mean()
            rho = float(rc[1:] @ rc[:-1] / max(rc @ rc, 1e-300))
            cand = InputEstimate(u_hat, "loop_law", sigma, kp_v, ki_v, lag, r2)
            # The exact law first; the linear one (a constant per stretch) only if it
            # explains the record clearly better: then the loop is not that law.
            if chosen is None or sigma < LINEAR_BETTER * chosen[0].noise_rms_v:
                chosen = (cand, rho)
        assert chosen is not None
        if best is None or chosen[0].noise_rms_v < best.noise_rms_v:
            best, best_rho = chosen
    if best is None:
        return InputEstimate(
            u,
            "recorded",
            sigma0,
            reason=(
                "too few samples with the PWM on and the output under the supply to fit a "
                "loop law: the recorded input is used as it is"
            ),
        ), False
    known_law = (best.kp_v_m, best.ki_v_m_s, best.lag_samples, best.r2)
    if best.noise_rms_v < settings.input_exact_v:
        return InputEstimate(
            u,
            "recorded",
            best.noise_rms_v,
            *known_law,
            reason="a PI law reproduces the recorded input exactly: used as recorded",
            anti_windup=anti_windup,
        ), False
    r2 = best.r2 or 0.0
    law = (
        f"a PI law u = Kp (ref - x) + Ki int(ref - x) (Kp {best.kp_v_m:.4g}, Ki "
        f"{best.ki_v_m_s:.4g}) explains {100 * r2:.2f} % of the input's variance"
    )
    # Where the law misses part of the loop only now and then (a derivative's kicks,
    # another anti-windup's recovery), the record-wide R^2 and correlation pass:
    # samples far outside the residual's own spread say so.
    on = best.u != 0.0
    res = (u - best.u)[on]
    spread = max(1.4826 * float(np.median(np.abs(res - np.median(res)))), settings.input_exact_v)
    far = int(np.sum(np.abs(res) > OUTLIER_SIGMAS * spread))
    why = ""
    if r2 < settings.input_min_r2:
        why = f"{law}, under the {100 * settings.input_min_r2:g} % needed"
    elif abs(best_rho) > settings.input_max_residual_correlation:
        why = (
            f"{law} but leaves a residual that is not white noise (lag-1 correlation "
            f"{best_rho:.2f})"
        )
    elif far > max(OUTLIER_MIN, OUTLIER_SHARE * res.size):
        why = (
            f"{law} but misses {far} samples by over {OUTLIER_SIGMAS:g} times its "
            f"residual's spread ({1e3 * spread:.1f} mV): white noise would miss none"
        )
    if why:
        return InputEstimate(
            u,
            "recorded",
            sigma0,
            *known_law,
            reason=(
                f"{why}, so the loop is not that law (a derivative term, another "
                "anti-windup, another controller) and the residual is not noise: the "
                "recorded input is used as it is"
            ),
            anti_windup=anti_windup,
        ), True
    return InputEstimate(
        best.u,
        "loop_law",
        best.noise_rms_v,
        *known_law,
        reason=(
            f"the recorded input carries {best.noise_rms_v * 1e3:.1f} mV RMS of white noise "
            f"about a PI law ({law}), whose "
            "output is used instead (noise on u misplaces samples across the deadzone "
            "threshold)"
        ),
        anti_windup=anti_windup,
    ), False
