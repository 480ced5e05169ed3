"""Inverse-dynamics regressions: the nominal structures and the candidate effects.

Every model is linear in its amplitudes ``beta`` once its nonlinear parameters
``theta`` (deadzone threshold, Stribeck velocity, band position, dead time, current
limit) are fixed: ``y(theta) = X(theta) beta + e`` on the force/voltage channel, with
``y`` and the columns of ``X`` filtered by the same zero-phase low-pass. ``theta`` is
found by a grid search, ``beta`` by least squares (with its covariance).

Nominal structures:

* ``"paper"``: the simulator's own model, ``V_m = K2 a + K1 v + K3g * driven`` with the
  un-shifted deadzone ``V_m = u [|u| >= dz]`` ([1]); ``theta = dz``.
* ``"linear"``: ``F = M a + Fv v + offset`` (EMPS's plain linear model).

Candidate effects (names as in :data:`telesurg_env.effects.EFFECTS`), each adding
columns (or changing ``y``) on top of the nominal; the friction columns oppose the
motion (``sign(v)``, smoothed over ``v_eps``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, sosfiltfilt

from telesurg.ident.data import Recording

__all__ = ["CANDIDATES", "Fit", "ModelSpec", "Signals", "fit_model", "signals"]

#: Speed below which the carriage counts as still (m/s), for the sign columns.
V_EPS = 2e-3


@dataclass(frozen=True)
class Signals:
    """Filtered signals of a recording, and the filter to apply to new columns."""

    t: np.ndarray
    u: np.ndarray  # raw input (V)
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    gain: float
    sos: np.ndarray
    dt: float
    #: Velocity predicted by the fitted nominal model from the input alone (open-loop
    #: simulation, filtered), where a candidate needs to know when a state-dependent
    #: condition holds without using the measured velocity it tries to explain.
    v_model: np.ndarray | None = None

    def filt(self, s: np.ndarray) -> np.ndarray:
        return sosfiltfilt(self.sos, s)


def simulate_velocity(
    u: np.ndarray, dt: float, phys: dict[str, float], deadzone_v: float
) -> np.ndarray:
    """Open-loop velocity of the paper's model driven by ``u`` (zero-order hold, exact):
    stable (first order), so it needs no measured state."""
    k1, k2, g = phys["K1_v_s_m"], max(phys["K2_v_s2_m"], 1e-6), phys["K3g_v"]
    decay = math.exp(-dt * k1 / k2)
    driven = np.abs(u) >= deadzone_v
    v_inf = np.where(driven, (u - g) / k1, 0.0)
    out = np.empty_like(u)
    v = 0.0
    for k, vi in enumerate(v_inf.tolist()):
        out[k] = v
        v = vi + (v - vi) * decay
    return out


def signals(rec: Recording, cutoff_hz: float | None = None) -> Signals:
    """Filter a recording (4th-order zero-phase Butterworth) and differentiate.

    The input ``u[k]`` is the command held over ``[t_k, t_k+1)`` (zero-order hold), so
    the signals are aligned at the middle of each interval: velocity ``(x[k+1] -
    x[k]) / dt`` (exact for the interval), position and acceleration there; the last
    sample is dropped. Aligning at ``t_k`` instead would put every input half a sample
    late, which at the deadzone's 5 V jumps is a systematic error comparable to the
    effects looked for.
    """
    fs = 1.0 / rec.dt
    fc = min(50.0, 0.2 * fs / 2) if cutoff_hz is None else float(cutoff_hz)
    sos = butter(4, fc, btype="low", fs=fs, output="sos")
    xf = sosfiltfilt(sos, rec.x)
    dt = np.diff(rec.t)
    v = np.diff(xf) / dt
    x_mid = 0.5 * (xf[1:] + xf[:-1])
    t_mid = 0.5 * (rec.t[1:] + rec.t[:-1])
    a = np.gradient(v, t_mid)
    return Signals(t_mid, rec.u[:-1], x_mid, v, a, rec.force_gain, sos, rec.dt)


def _sgn(v: np.ndarray) -> np.ndarray:
    return np.tanh(v / V_EPS)


@dataclass(frozen=True)
class ModelSpec:
    """A model structure: the nominal plus zero or more effects."""

    nominal: str
    effects: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return "+".join(self.effects) if self.effects else "nominal"


@dataclass
class Fit:
    """A fitted model: structure, nonlinear parameters, amplitudes, errors."""

    spec: ModelSpec
    theta: dict[str, float]
    beta: dict[str, float]
    beta_std: dict[str, float]
    sse: float
    n: int
    n_params: int
    columns: list[str] = field(default_factory=list)

    def rms(self) -> float:
        return math.sqrt(self.sse / self.n)


# ----------------------------------------------------------------- building
def _design(
    sig: Signals, spec: ModelSpec, theta: dict[str, float], base: dict[str, float]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(y, X, column names)`` for a structure at ``theta``.

    ``"paper"`` is regressed in velocity form, ``v = (V_m - K3g driven - friction -
    K2 a) / K1``: the target (the measured velocity) is the same whatever the deadzone
    threshold, dead time or current limit, so every candidate is compared on one
    target (regressing ``V_m`` itself would reward a threshold above every input), and
    velocity is far less noisy than acceleration from an encoder. ``"linear"`` is
    regressed on the force channel, ``F = M a + Fv v + offset + friction`` (EMPS's
    inverse dynamic model).
    """
    u = sig.u
    delay = int(round(theta.get("delay_s", 0.0) / sig.dt))
    if delay > 0:
        u = np.r_[np.zeros(delay), u[:-delay]]
    s = _sgn(sig.v)
    if spec.nominal == "paper":
        dz = theta["deadzone_v"]
        driven = (np.abs(u) >= dz) * 1.0
        v_m = u * driven
        if "current_limit" in spec.effects:
            # Constant-current mode: the voltage beyond R_a I_max + back-EMF does not
            # drive the carriage. When the limit binds is judged on the nominal model's
            # predicted velocity (the measured one would explain itself: K_b/K is 99 %
            # of K1).
            if sig.v_model is None:
                raise ValueError("current_limit needs Signals.v_model (the nominal prediction)")
            span = theta["limit_a"] * base["armature_resistance_ohm"]
            over = v_m - base["back_emf_v_s_m"] * sig.v_model
            lost = np.sign(over) * np.maximum(np.abs(over) - span, 0.0)
            drive_col = sig.filt(v_m - lost)
        else:
            drive_col = sig.filt(v_m)
        y = sig.v
        cols: list[np.ndarray] = [drive_col, sig.filt(driven), sig.a]
        names = ["inv_k1", "gravity_over_k1", "k2_over_k1"]
    else:
        y = sig.filt(sig.gain * u)
        cols = [sig.a, sig.v, np.ones_like(sig.v)]
        names = ["inertia", "damping", "offset"]
    for eff in spec.effects:
        if eff == "coulomb_friction":
            cols.append(s)
            names.append("level")
        elif eff == "stribeck_friction":
            r = sig.v / theta["stribeck_velocity_m_s"]
            cols += [s, s * np.exp(-r * r)]
            names += ["running", "breakaway_excess"]
        elif eff == "asymmetric_friction":
            cols += [np.maximum(s, 0.0), np.minimum(s, 0.0)]
            names += ["positive", "negative"]
        elif eff == "position_dependent_friction":
            inside = np.abs(sig.x - theta["center_m"]) <= 0.5 * theta["width_m"]
            cols.append(s * inside)
            names.append("extra")
        elif eff in ("transport_delay", "current_limit"):
            pass  # these act through the input above
        else:
            raise ValueError(f"unknown effect {eff!r}")
    return y, np.column_stack(cols), names


def physical(fit_beta: dict[str, float], nominal: str) -> dict[str, float]:
    """Regression amplitudes -> physical parameters (volts / N, positive friction)."""
    b = dict(fit_beta)
    if nominal == "paper":
        k1 = 1.0 / b["inv_k1"]
        out = {
            "K1_v_s_m": k1,
            "K2_v_s2_m": -b["k2_over_k1"] * k1,
            "K3g_v": -b["gravity_over_k1"] * k1,
        }
        for key in ("level", "running", "breakaway_excess", "positive", "negative", "extra"):
            if key in b:
                out[key] = -b[key] * k1
        return out
    out = {"M_kg": b["inertia"], "Fv_n_s_m": b["damping"], "offset_n": b["offset"]}
    for key in ("level", "running", "breakaway_excess", "positive", "negative", "extra"):
        if key in b:
            out[key] = b[key]
    return out


def _grids(
    spec: ModelSpec, sig: Signals, base: dict[str, float], fixed: dict[str, float]
) -> list[dict[str, float]]:
    axes: dict[str, Sequence[float]] = {}
    if spec.nominal == "paper":
        axes["deadzone_v"] = (
            [fixed["deadzone_v"]] if "deadzone_v" in fixed else list(np.arange(0.0, 8.01, 0.1))
        )
    if "stribeck_friction" in spec.effects:
        axes["stribeck_velocity_m_s"] = list(np.geomspace(2e-3, 0.05, 12))
    if "position_dependent_friction" in spec.effects:
        lo, hi = np.percentile(sig.x, [1, 99])
        axes["center_m"] = list(np.arange(lo, hi, 2.5e-3))
        axes["width_m"] = [0.01, 0.015, 0.02, 0.03, 0.04]
    if "transport_delay" in spec.effects:
        # From 5 ms: shorter dead times are indistinguishable from the lag of a coarse
        # encoder's counts (0.3125 mm at 0.1 m/s is one count per 3 ms).
        axes["delay_s"] = list(np.arange(0.005, 0.0801, max(sig.dt, 0.002)))
    if "current_limit" in spec.effects:
        axes["limit_a"] = list(np.arange(2.0, 16.01, 0.5))
    keys = list(axes)
    return [
        dict(zip(keys, vals, strict=True)) for vals in itertools.product(*(axes[k] for k in keys))
    ] or [{}]


def _lstsq(y: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ beta
    sse = float(r @ r)
    return beta, sse, r


def fit_model(
    sig: Signals,
    spec: ModelSpec,
    base: dict[str, float],
    *,
    fixed: dict[str, float] | None = None,
    n_eff_factor: float = 1.0,
) -> Fit:
    """Fit ``spec`` to ``sig``: grid over ``theta`` (two-stage for 2-D grids), least
    squares for ``beta``; standard errors from ``sigma^2 (X'X)^-1`` with the number of
    independent samples reduced by ``n_eff_factor`` (the filter's correlation)."""
    fixed = dict(fixed or {})
    grid = [{k: v for k, v in g.items() if k not in fixed} for g in _grids(spec, sig, base, fixed)]
    grid = [dict(t) for t in {tuple(sorted(g.items())) for g in grid}] or [{}]
    best: tuple[float, dict[str, float]] | None = None
    for theta in grid:
        y, x, _ = _design(sig, spec, {**fixed, **theta}, base)
        _, sse, _ = _lstsq(y, x)
        if best is None or sse < best[0]:
            best = (sse, theta)
    assert best is not None
    theta = {**fixed, **best[1]}
    y, x, names = _design(sig, spec, theta, base)
    beta, sse, _ = _lstsq(y, x)
    n = y.size
    # Standard errors: sigma^2 (X'X)^-1, inflated by 1 / n_eff_factor because the
    # filtered samples are correlated (about 2 fc / fs of them are independent).
    sigma2 = sse / max(n - x.shape[1], 1)
    try:
        cov = np.linalg.inv(x.T @ x) * sigma2 / max(n_eff_factor, 1e-9)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std = np.full(x.shape[1], np.nan)
    k = x.shape[1] + len(theta)  # amplitudes + every nonlinear parameter (fixed or not)
    return Fit(
        spec,
        {k_: float(v) for k_, v in theta.items()},
        dict(zip(names, map(float, beta), strict=True)),
        dict(zip(names, map(float, std), strict=True)),
        sse,
        n,
        k,
        names,
    )


def evaluate(
    sig: Signals, fit: Fit, base: dict[str, float]
) -> tuple[float, np.ndarray, np.ndarray]:
    """Held-out SSE of a fitted model on other signals; also ``(y, y_hat)``."""
    y, x, names = _design(sig, fit.spec, fit.theta, base)
    beta = np.array([fit.beta[n] for n in names])
    y_hat = x @ beta
    r = y - y_hat
    return float(r @ r), y, y_hat


def channel_residual(
    sig: Signals, fit: Fit, base: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Residual and target on the force/voltage channel (V for "paper", N for
    "linear"): for the paper's model the velocity residual times K1."""
    _, y, y_hat = evaluate(sig, fit, base)
    if fit.spec.nominal == "linear":
        return y - y_hat, y
    k1 = 1.0 / fit.beta["inv_k1"]
    u = sig.u
    delay = int(round(fit.theta.get("delay_s", 0.0) / sig.dt))
    if delay > 0:
        u = np.r_[np.zeros(delay), u[:-delay]]
    v_m = sig.filt(u * (np.abs(u) >= fit.theta["deadzone_v"]))
    return k1 * (y - y_hat), v_m


def physically_valid(fit: Fit) -> bool:
    """Friction amplitudes must come out >= 0 (else the structure is not what it
    claims to be), inertia and K2 > 0."""
    phys = physical(fit.beta, fit.spec.nominal)
    if fit.spec.nominal == "paper" and not phys["K1_v_s_m"] > 0:
        return False
    return all(
        phys[k] >= 0
        for k in ("level", "running", "breakaway_excess", "positive", "negative", "extra")
        if k in phys
    )


#: The candidate effects the workflow tries, by the names tools read.
CANDIDATES = (
    "coulomb_friction",
    "stribeck_friction",
    "asymmetric_friction",
    "transport_delay",
    "position_dependent_friction",
    "current_limit",
)
