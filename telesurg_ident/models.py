"""The nominal structures and the candidate effects, as regressions.

Every model is linear in its amplitudes ``beta`` once its nonlinear parameters
``theta`` (deadzone threshold, time constant, Stribeck velocity, band position, dead
time, current limit) are fixed: ``y(theta) = X(theta) beta + e``. ``theta`` is found by
a grid search (the time constant by a bounded scalar search), ``beta`` by least squares
(with its covariance).

Nominal structures:

* ``"paper"``: the simulator's own model, ``K2 xdd + K1 xd = V_m - K3g * driven`` with
  the un-shifted deadzone ``V_m = u [|u| >= dz]`` ([1]); ``theta = (dz, tau = K2/K1)``.
  Fitted in position-increment form, an output error over short windows
  (:func:`_design_increments`): a coarse encoder's counts are used as they are.
* ``"linear"``: ``F = M a + Fv v + offset`` (EMPS's plain linear model), an inverse
  dynamic model on the force channel with filtered derivatives.

Candidate effects are the plug-ins of :data:`telesurg_env.effects.CANDIDATES`; each
declares its identification hooks in its own class (amplitudes and their columns,
nonlinear parameters with their grid and search range), and this module only
assembles them: the friction columns oppose the motion, switched by the model's own
motion for ``"paper"`` (computed by the simulator, :class:`Signals.motion`), or by
``sign(v)`` smoothed over ``V_EPS`` before there is one.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from scipy.optimize import lsq_linear, minimize, minimize_scalar

from telesurg_env.effects import CANDIDATES, EFFECTS, Effect, TransportDelay, make_effect
from telesurg_env.simulator import Replay
from telesurg_ident.signals import Signals, delayed, positions_range, signals

# (Signals, signals, delayed and positions_range are the signals stage's,
# :mod:`telesurg_ident.signals`; imported here for the structures, and for callers that
# import them from this module.)
__all__ = [
    "CANDIDATES",
    "Fit",
    "ModelSpec",
    "Signals",
    "fit_model",
    "is_scale",
    "pins_gravity",
    "signals",
    "simulated_travel",
]

#: Speed below which the carriage counts as still (m/s), for the sign columns.
V_EPS = 2e-3


def _lag_weights(sig: Signals, tau_s: float) -> tuple[float, np.ndarray, np.ndarray]:
    """``(a, own, tail)`` of :func:`lag_increments`: the lag's decay per sample and the
    weight of a window's ``p``-th sample in its own travel and in the next start."""
    return _lag_weights_at(sig.dt, sig.window, tau_s)


@functools.lru_cache(maxsize=1024)
def _lag_weights_at(dt: float, window: int, tau_s: float) -> tuple[float, np.ndarray, np.ndarray]:
    # (Kept: every design and its shared columns ask for the same time constant's.)
    a = math.exp(-dt / max(tau_s, 1e-9))
    tail = a ** (window - 1 - np.arange(window))
    own = dt - tau_s * (1.0 - a) * tail
    tail.flags.writeable = False
    own.flags.writeable = False
    return a, own, tail


@njit(cache=True)
def _lag_combine(
    own: np.ndarray, into_next: np.ndarray, v_first: np.ndarray, a: float, w: int, tau_s: float
) -> np.ndarray:
    """The window increments from their sums: the lag's state at each window start by
    the recursion ``v[j+1] = a^W v[j] + (1 - a) into_next[j]`` from ``v_first``."""
    n_w, k = own.shape
    a_w = a**w
    out = np.empty((n_w, k))
    for i in range(k):
        v = (1.0 - a) * v_first[i]
        for j in range(n_w):
            out[j, i] = own[j, i] + tau_s * (1.0 - a_w) * v
            v = a_w * v + (1.0 - a) * into_next[j, i]
    return out


@njit(cache=True)
def _lag_columns(
    cols: np.ndarray, first: int, n_w: int, w: int, a: float, own_w: np.ndarray,
    tail: np.ndarray, tau_s: float,
) -> np.ndarray:  # fmt: skip
    k = cols.shape[1]
    own, into_next, v_first = np.zeros((n_w, k)), np.zeros((n_w, k)), np.zeros(k)
    for s in range(first):
        for i in range(k):
            v_first[i] += a ** (first - 1 - s) * cols[s, i]
    for j in range(n_w):
        lo = first + j * w
        for i in range(k):
            # Each window's sums in sample order, in registers (adding into the arrays,
            # the compiler must store and reload them at every sample: 1.6-4 times as
            # slow); the same sums to the bit.
            acc_own = acc_next = 0.0
            for p in range(w):
                col = cols[lo + p, i]
                acc_own += col * own_w[p]
                acc_next += col * tail[p]
            own[j, i] = acc_own
            into_next[j, i] = acc_next
    return _lag_combine(own, into_next, v_first, a, w, tau_s)


@njit(cache=True, inline="always")
def _drive(
    u0: float, u1: float, dz: float, phi: float, emf: float, span: float, free: float,
    back: float,
) -> float:  # fmt: skip
    """One sample's drive of :func:`_lag_drives` (``u0``, ``u1``: the input as many
    samples back as the dead time's whole samples, and one more)."""
    g = u0 if abs(u0) >= dz else 0.0
    if phi > 0.0:
        g = (1.0 - phi) * g + phi * (u1 if abs(u1) >= dz else 0.0)
    if span < math.inf:
        over = g - emf
        g = g - np.sign(over) * max(abs(over) - span, 0.0)
    return g * free + back


@njit(cache=True)
def _lag_drives(
    u_pad: np.ndarray, dz: np.ndarray, phi: float, emf: np.ndarray, span: float,
    free: np.ndarray, back: np.ndarray, first: int, n_w: int, w: int, a: float,
    own_w: np.ndarray, tail: np.ndarray, tau_s: float,
) -> np.ndarray:  # fmt: skip
    """:func:`lag_increments` of the drive at each deadzone threshold ``dz[i]``,
    without its columns: sample ``k``'s drive is ``delayed(u * (|u| >= dz[i]))[k]``
    (the dead time's whole samples are the zeros that ``u_pad`` starts with, less
    one; ``phi`` its fraction of a sample, as :func:`delayed`), less what exceeds
    ``emf[k] +- span`` (a current limit's constant-current mode; ``span = inf``:
    none), times ``free[k]``, plus ``back[k]``."""
    m = dz.size
    # Each window's sums run over its samples in order.
    own, into_next, v_first = np.zeros((n_w, m)), np.zeros((n_w, m)), np.zeros(m)
    for s in range(first):
        for i in range(m):
            g = _drive(u_pad[s + 1], u_pad[s], dz[i], phi, emf[s], span, free[s], back[s])
            v_first[i] += a ** (first - 1 - s) * g
    if m <= 2:
        # A threshold at a time, its sums in registers (most calls ask for one: 2-3
        # times as fast); from three on, one pass over the input for all of them.
        for j in range(n_w):
            lo = first + j * w
            for i in range(m):
                d_i = dz[i]
                acc_o = acc_n = 0.0
                for p in range(w):
                    s = lo + p
                    g = _drive(u_pad[s + 1], u_pad[s], d_i, phi, emf[s], span, free[s], back[s])
                    acc_o += g * own_w[p]
                    acc_n += g * tail[p]
                own[j, i] = acc_o
                into_next[j, i] = acc_n
        return _lag_combine(own, into_next, v_first, a, w, tau_s)
    acc_own, acc_next = np.zeros(m), np.zeros(m)
    for j in range(n_w):
        lo = first + j * w
        acc_own[:] = 0.0
        acc_next[:] = 0.0
        for p in range(w):
            s = lo + p
            u0, u1, e, f, bk, wo, wt = (
                u_pad[s + 1],
                u_pad[s],
                emf[s],
                free[s],
                back[s],
                own_w[p],
                tail[p],
            )
            for i in range(m):
                g = _drive(u0, u1, dz[i], phi, e, span, f, bk)
                acc_own[i] += g * wo
                acc_next[i] += g * wt
        own[j, :] = acc_own
        into_next[j, :] = acc_next
    return _lag_combine(own, into_next, v_first, a, w, tau_s)


def lag_increments(sig: Signals, tau_s: float, cols: np.ndarray) -> np.ndarray:
    """Window position increments of ``v`` where ``tau v' + v = c`` (per column of
    ``cols``, held over each sample: zero-order hold, integrated exactly).

    Per sample ``k``: ``v[k+1] = a v[k] + (1 - a) c[k]`` with ``a = exp(-dt / tau)``,
    and the travel over the sample is ``c[k] dt + (v[k] - c[k]) tau (1 - a)``. Summed
    over a window of ``W`` samples starting at ``s`` this is exactly::

        I = sum_p c[s + p] (dt - tau (1 - a) a^(W-1-p)) + tau (1 - a^W) v[s]

    and the lag's state at the window starts obeys ``v[s + W] = a^W v[s] + (1 - a)
    sum_p a^(W-1-p) c[s + p]``: two weighted sums per window and a recursion over the
    windows, instead of a filter over every sample (the regression calls this
    thousands of times per fit), in one compiled pass.
    """
    a, own_w, tail = _lag_weights(sig, tau_s)
    b = sig.bounds
    cols = np.ascontiguousarray(cols, dtype=float)
    return _lag_columns(cols, int(b[0]), b.size - 1, sig.window, a, own_w, tail, tau_s)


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
        """``sqrt(sse / n)``: the RMS error when ``sse`` is a sum of squares (a
        regression's, or a simulated score with ``Settings.fit_loss_power`` 2)."""
        return math.sqrt(self.sse / self.n)


# ----------------------------------------------------------------- building
def design(
    sig: Signals, spec: ModelSpec, theta: dict[str, float], base: dict[str, float]
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(y, X, column names)`` for a structure at ``theta``.

    ``"paper"`` is fitted in position-increment form (:func:`_design_increments`): the
    target, the measured travel, is the same whatever the deadzone threshold, dead time
    or current limit, so every candidate is compared on one target. ``"linear"`` is
    regressed on the force channel, ``F = M a + Fv v + offset + friction`` (EMPS's
    inverse dynamic model), with the filtered derivatives of a fine encoder.
    """
    d = theta.get("delay_s", 0.0) / sig.dt
    if spec.nominal == "paper":
        if not sig.window:
            raise ValueError("the paper's model needs windowed signals: signals(..., window_s=)")
        return _design_increments(sig, spec, theta, base, d)
    u = delayed(sig.u, d)
    y = sig.filt(sig.gain * u)
    cols = [sig.a, sig.v, np.ones_like(sig.v)]
    names = ["inertia", "damping", "offset"]
    fcols, fnames = _friction_columns(spec, theta, sig.v, sig.x, cache=sig.column_cache)
    return y, np.column_stack([*cols, *fcols]), names + fnames


def _friction_columns(
    spec: ModelSpec,
    theta: dict[str, float],
    v: np.ndarray,
    x: np.ndarray,
    motion: Replay | None = None,
    cache: dict[Any, list[np.ndarray]] | None = None,
) -> tuple[list[np.ndarray], list[str]]:
    """The candidates' friction columns, opposing the motion: the switch (the model's
    own direction times the fraction of each sample it moves, from ``motion``; without
    one, ``sign(v)`` smoothed) times each effect's shape, averaged over the pieces and
    substeps the simulator took (a Stribeck bump lasts about a millisecond)."""
    cache = {} if cache is None else cache
    cols: list[np.ndarray] = []
    names: list[str] = []
    for name in spec.effects:
        cls = EFFECTS[name]
        key = (name, *(theta.get(f) for f in cls.nonlinear_fields()))
        if key not in cache:
            if motion is not None:
                cache[key] = [
                    motion.per_sample(c)
                    for c in cls.columns(theta, motion.moving, motion.speed_m_s, motion.x_m)
                ]
            else:
                if "sgn" not in cache:
                    cache["sgn"] = [_sgn(v)]
                cache[key] = cls.columns(theta, cache["sgn"][0], np.abs(v), x)
        cols += cache[key]
        names += [col for col, _ in cls.amplitudes]
    return cols, names


def _design_increments(
    sig: Signals, spec: ModelSpec, theta: dict[str, float], base: dict[str, float], d: float
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The paper's model in position-increment form (output error over short windows).

    ``tau v' + v = (V_m - K3g w - friction) / K1`` with ``tau = K2 / K1`` (``w`` the
    weight's share: see below) is linear
    in its amplitudes once ``tau`` and the friction's state dependence are fixed, so the
    travel over each window is ``sum_j beta_j I_j`` where ``I_j`` is the window integral
    of column ``j`` passed through the lag (:func:`lag_increments`). The target is the
    measured travel over the window, ``x[end] - x[start]``: the encoder reading itself,
    neither filtered nor differentiated, so a coarse encoder's counts only add their
    rounding (``res / sqrt(6)`` per window) instead of the stair-step velocity that a
    derivative makes of them, which friction terms would fit. The friction columns are
    switched by the model's own motion in the simulator (``Signals.motion``), for the
    same reason; without it (a first pass), by the measured velocity.

    One threshold: :func:`design_thresholds` with one value.
    """
    y, xs, names = design_thresholds(sig, spec, theta, base, d, [theta["deadzone_v"]])
    return y, xs[0], names


def design_thresholds(
    sig: Signals,
    spec: ModelSpec,
    theta: dict[str, float],
    base: dict[str, float],
    d: float,
    thresholds_v: Sequence[float],
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """:func:`_design_increments` at each of several deadzone thresholds, the rest of
    ``theta`` held: ``(y, X[i], names)`` with ``X[i]`` the design at
    ``thresholds_v[i]``. Only the drive column depends on the threshold: the shared
    columns' window integrals are kept per time constant and friction, and every
    threshold's drive is integrated in one compiled pass over the input
    (:func:`_lag_drives`; the threshold searches try dozens of values on every fit)."""
    dz = np.asarray(thresholds_v, dtype=float)
    u = sig.u
    motion = sig.motion
    v_m: np.ndarray | None = None  # the drive when it is the same at every threshold
    zeros = sig.column_cache.setdefault("zeros", [np.zeros(u.size)])[0]
    span, emf = math.inf, zeros
    if any(EFFECTS[e].acts_on_terminal_voltage for e in spec.effects):
        # Constant-current mode: the voltage beyond R_a I_max + the back-EMF does not
        # drive the carriage. The armature voltage the simulator applied, per piece and
        # substep (the limited mode changes the speed fast, ~80 m/s^2 at 10 A), the same
        # whatever the threshold; without the model's motion, at the measured speed.
        if motion is not None:
            v_m = _cached(sig, "drive_v", motion.drive_v)
        else:
            span = theta["limit_a"] * base["armature_resistance_ohm"]
            emf = base["back_emf_v_s_m"] * sig.v
    # The weight acts while the carriage moves: fully raising, by ``gamma_b / gamma``
    # (< 0 on a self-locking screw) while the load back-drives the screw. The model's
    # own share per period; before there is a model, by the measured direction.
    if "weight" not in sig.column_cache:
        sig.column_cache["weight"] = [
            motion.per_sample(motion.weight)
            if motion is not None
            else np.where(sig.v > 0.0, 1.0, np.where(sig.v < 0.0, base["weight_back"], 0.0))
        ]
    weight = sig.column_cache["weight"][0]
    # (The measured velocity switches the friction only without the model's motion.)
    fcols, fnames = _friction_columns(spec, theta, sig.v, sig.x, motion, cache=sig.column_cache)
    if fcols:
        # Static friction: while the carriage sticks, the friction cancels the drive
        # (up to the breakaway level), so the drive acts only for the time it moves. A
        # drive column without this mask asks a stuck, driven carriage to move, and
        # the least squares answer with a negative friction. The moving time is the
        # model's own (every piece and substep); before there is a model, the measured
        # velocity's.
        if "free" not in sig.column_cache:
            sig.column_cache["free"] = [
                motion.per_sample(np.abs(motion.moving))
                if motion is not None
                else np.abs(sig.column_cache.setdefault("sgn", [_sgn(sig.v)])[0])
            ]
        free = sig.column_cache["free"][0]
    else:
        free = sig.column_cache.setdefault("ones", [np.ones(u.size)])[0]
    # Where the load back-drives the screw the model's K1 and K2 are its back-driven
    # ones; in the raising mode's equation that is a known extra drive.
    back = zeros if motion is None else _cached(sig, "back_v", motion.back_v)
    tau = theta["tau_s"]
    # The weight's and the friction's columns do not depend on the threshold or the
    # dead time: their window integrals are kept for each time constant and friction.
    key = ("lagged", tau, *_friction_key(spec, theta))
    if key not in sig.column_cache:
        sig.column_cache[key] = [lag_increments(sig, tau, np.column_stack([weight, *fcols]))]
    shared = sig.column_cache[key][0]
    if v_m is None:
        # Compiled, one pass for every threshold (the threshold searches try dozens).
        a, own_w, tail = _lag_weights(sig, tau)
        shift = int(math.floor(d)) if d > 0 else 0
        phi = d - shift if d > 0 and d - shift >= 1e-9 else 0.0
        shift = min(shift, u.size)
        if ("u_pad", shift) not in sig.column_cache:
            sig.column_cache[("u_pad", shift)] = [
                np.concatenate([np.zeros(shift + 1), u[: u.size - shift]])
            ]
        u_pad = sig.column_cache[("u_pad", shift)][0]
        b0 = sig.bounds
        # The same drives are asked for again by every friction shape of a grid (a
        # band's centres and widths, a Stribeck velocity): they depend only on these.
        emf_k = base["back_emf_v_s_m"] if span < math.inf else 0.0
        dkey = ("drive", tau, shift, phi, span, emf_k, bool(fcols), dz.tobytes())
        if dkey not in sig.column_cache:
            drive = _lag_drives(
                u_pad, dz, phi, emf, span, free, back, int(b0[0]), b0.size - 1, sig.window,
                a, own_w, tail, tau,
            )  # fmt: skip
            drive.flags.writeable = False
            sig.column_cache[dkey] = [drive]
        drive = sig.column_cache[dkey][0]
    else:
        dkey = ("drive_v", tau, bool(fcols))
        if dkey not in sig.column_cache:
            lagged = lag_increments(sig, tau, (v_m * free + back)[:, None])
            lagged.flags.writeable = False
            sig.column_cache[dkey] = [lagged]
        drive = np.repeat(sig.column_cache[dkey][0], dz.size, axis=1)
    if "gravity_v" in theta:
        # The weight pinned at its known value (see :func:`pins_gravity`).
        drive = drive - theta["gravity_v"] * shared[:, :1]
        shared = shared[:, 1:]
        dnames = ["inv_k1"]
    else:
        dnames = ["inv_k1", "gravity_over_k1"]
    if "travel" not in sig.column_cache:
        x_raw = sig.x_raw
        assert x_raw is not None
        b = sig.bounds
        y = x_raw[b[1:]] - x_raw[b[:-1]]
        if motion is not None and motion.single_channel:
            # The record's single-channel encoder counted its coasting after reversals
            # backwards: the target is the travel less what the model's own encoder
            # miscounted over the window (its reading against its position at the
            # window's end; both start at the record's reading).
            y = y - (motion.reading[b[1:]] - motion.x[b[1:]])
        y = y if sig.keep is None else y[sig.keep]
        y.flags.writeable = False
        sig.column_cache["travel"] = [y]
    y = sig.column_cache["travel"][0]
    if sig.keep is not None:
        drive, shared = drive[sig.keep], shared[sig.keep]
    xs = np.empty((dz.size, y.size, 1 + shared.shape[1]))
    xs[:, :, 0] = drive.T
    xs[:, :, 1:] = shared[None, :, :]
    return y, xs, [*dnames, *fnames]


def _friction_key(spec: ModelSpec, theta: dict[str, float]) -> tuple[Any, ...]:
    """What a structure's friction columns depend on: its effects' nonlinear
    parameters."""
    return tuple(
        (name, *(theta.get(f) for f in EFFECTS[name].nonlinear_fields())) for name in spec.effects
    )


def _cached(sig: Signals, key: str, per_piece: np.ndarray) -> np.ndarray:
    """``sig.motion.per_sample(per_piece)``, computed once per motion."""
    if key not in sig.column_cache:
        assert sig.motion is not None
        sig.column_cache[key] = [sig.motion.per_sample(per_piece)]
    return sig.column_cache[key][0]


def simulated_travel(sig: Signals) -> tuple[np.ndarray, np.ndarray]:
    """``(measured, simulated)`` travel over the kept windows: the simulator's own
    motion of the model in ``sig.motion`` (anchored at each window's start) against
    the record. This, not the regression, is what every verdict is judged on."""
    if sig.motion is None or sig.x_raw is None:
        raise ValueError("simulated_travel needs signals with the model's motion")
    b = sig.bounds
    y = sig.x_raw[b[1:]] - sig.x_raw[b[:-1]]
    # What the model's encoder reads: a single-channel one counts its carriage's
    # coasting after a reversal backwards, as the record's does.
    x_sim = sig.motion.reading if sig.motion.single_channel else sig.motion.x
    y_sim = x_sim[b[1:]] - sig.x_raw[b[:-1]]
    if sig.keep is not None:
        y, y_sim = y[sig.keep], y_sim[sig.keep]
    return y, y_sim


def pins_gravity(spec: ModelSpec) -> bool:
    """Whether ``spec`` needs the weight term pinned at its known value.

    Friction that differs by direction, ``f+`` up and ``f-`` down, is exactly Coulomb
    friction ``(f+ + f-) / 2`` plus a constant ``(f+ - f-) / 2`` while moving, and on
    the paper's self-locking screw the weight ``K3 g`` also acts only while driven, that
    is while moving: with the weight free the two are one model. So the asymmetric
    candidate takes the weight from the carriage's mass (``K3 g`` of ``base_params``:
    the mass is a number one weighs; zero on a horizontal axis).
    """
    return spec.nominal == "paper" and any(EFFECTS[e].direction_dependent for e in spec.effects)


#: Regression amplitudes that are friction levels (must come out >= 0 as volts).
FRICTION_KEYS = tuple(dict.fromkeys(col for c in EFFECTS.values() for col, _ in c.amplitudes))


@dataclass(frozen=True)
class Physical:
    """A fitted model in physical units (what :func:`physical` returns).

    The paper's structure has ``k1_v_s_m``, ``k2_v_s2_m`` and ``k3g_v`` (its K1, K2 and
    K3 g); the linear (EMPS) one ``mass_kg``, ``viscous_n_s_m`` and ``offset_n``; the
    other three are NaN. ``friction`` holds the friction levels by their regression
    name (V for the paper's structure, N for the linear one).
    """

    nominal: str
    k1_v_s_m: float = math.nan
    k2_v_s2_m: float = math.nan
    k3g_v: float = math.nan
    mass_kg: float = math.nan
    viscous_n_s_m: float = math.nan
    offset_n: float = math.nan
    friction: Mapping[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, float]:
        """The report's and the JSON's keys (``K1_v_s_m``, ``M_kg``, ... and the friction
        levels), documented in ``docs/identification.md``."""
        if self.nominal == "paper":
            out = {"K1_v_s_m": self.k1_v_s_m, "K2_v_s2_m": self.k2_v_s2_m, "K3g_v": self.k3g_v}
        else:
            out = {"M_kg": self.mass_kg, "Fv_n_s_m": self.viscous_n_s_m, "offset_n": self.offset_n}
        return out | dict(self.friction)


def physical(
    fit_beta: dict[str, float], nominal: str, theta: dict[str, float] | None = None
) -> Physical:
    """Regression amplitudes (and ``theta``'s time constant) -> physical parameters
    (volts / N, positive friction)."""
    b = dict(fit_beta)
    if nominal == "paper":
        k1 = 1.0 / b["inv_k1"] if b["inv_k1"] != 0.0 else math.inf
        k2 = theta["tau_s"] * k1 if theta is not None and "tau_s" in theta else math.nan
        g = (
            theta["gravity_v"]
            if theta is not None and "gravity_v" in theta
            else -b["gravity_over_k1"] * k1
        )
        levels = {key: -b[key] * k1 for key in FRICTION_KEYS if key in b}
        return Physical(nominal, k1_v_s_m=k1, k2_v_s2_m=k2, k3g_v=g, friction=levels)
    levels = {key: b[key] for key in FRICTION_KEYS if key in b}
    return Physical(
        nominal,
        mass_kg=b["inertia"],
        viscous_n_s_m=b["damping"],
        offset_n=b["offset"],
        friction=levels,
    )


#: Search range of the deadzone threshold (V), and the steps of its fine search below
#: the grid's 0.1 V.
DEADZONE_RANGE_V = (0.0, 8.0)
DEADZONE_STEPS_V = (0.02, 0.004, 0.001)
#: At most this many sample-value midpoints are tried in the last, exact stage.
DEADZONE_MIDPOINTS = 40
#: The lag ``tau = K2/K1``'s search range (s) around the paper's axes (3.5-3.9 ms), and
#: its grid's first pass (s); an axis whose own lag is outside is searched around it
#: too (:func:`lag_range`, :func:`lag_grid`).
LAG_RANGE_S = (1e-3, 1e-2)
LAG_GRID_S = tuple(float(t) for t in np.arange(1.5e-3, 8.01e-3, 5e-4))
#: How far either way of the axis's own lag the search reaches (2.5: the paper's axes,
#: 3.5-3.9 ms, stay inside 1-10 ms).
LAG_AXIS_FACTOR = 2.5


def lag_range(base: dict[str, float]) -> tuple[float, float]:
    """Where the lag is searched: :data:`LAG_RANGE_S`, widened to take in
    :data:`LAG_AXIS_FACTOR` times either way of the axis's own lag (``base``'s
    ``time_constant_s``) where that is slower or faster (a user's 50 ms axis ended at
    the 10 ms bound). The paper's axes keep 1-10 ms."""
    lo, hi = LAG_RANGE_S
    t = base.get("time_constant_s")
    if t is None:
        return lo, hi
    return min(lo, t / LAG_AXIS_FACTOR), max(hi, t * LAG_AXIS_FACTOR)


def lag_grid(base: dict[str, float]) -> list[float]:
    """The lag's first-pass grid: :data:`LAG_GRID_S`, and where the axis's own lag is
    outside it, a grid around that lag (halves to doubles, in steps of sqrt 2)."""
    grid = list(LAG_GRID_S)
    t = base.get("time_constant_s")
    if t is not None and not grid[0] <= t <= grid[-1]:
        lo, hi = lag_range(base)
        grid += [t * 2.0 ** (k / 2) for k in range(-2, 3) if lo <= t * 2.0 ** (k / 2) <= hi]
    return sorted(grid)


#: The dead time's search range (s), declared by its plug-in.
DELAY_RANGE_S = TransportDelay.RANGE_S


def is_scale(bounds: tuple[float, float]) -> bool:
    """Whether a search range is a scale, searched and judged in log: positive and a
    decade or more wide (a Stribeck velocity of 2-200 mm/s, a current limit of
    1-16 A). The polish steps through it in log and :func:`~telesurg_ident.select.at_edge`
    measures its ends in log, so a 5 mm/s velocity is as far from the end as a 50 mm/s
    one is from the other."""
    lo, hi = bounds
    return lo > 0.0 and hi >= 10.0 * lo


def search_ranges(spec: ModelSpec, sig: Signals) -> dict[str, tuple[float, float]]:
    """The search range of each nonlinear parameter of ``spec`` that a fit can run into
    (grid and refinement alike), as its effects declare them: a fit at an end of one is
    not a measurement."""
    out: dict[str, tuple[float, float]] = {}
    for name in spec.effects:
        out.update(EFFECTS[name].search_ranges(positions_range(sig), sig.dt))
    return out


def _grids(
    spec: ModelSpec,
    sig: Signals,
    base: dict[str, float],
    fixed: dict[str, float],
    around: dict[str, float] | None = None,
) -> list[dict[str, float]]:
    axes: dict[str, Sequence[float]] = {}
    if spec.nominal == "paper":
        axes["deadzone_v"] = (
            [fixed["deadzone_v"]]
            if "deadzone_v" in fixed
            else list(np.arange(DEADZONE_RANGE_V[0], DEADZONE_RANGE_V[1] + 0.01, 0.1))
        )
        if sig.window:
            axes["tau_s"] = [fixed["tau_s"]] if "tau_s" in fixed else lag_grid(base)
    for name in spec.effects:
        axes.update(EFFECTS[name].grid(positions_range(sig), sig.dt))
    # A held parameter is one point, not an axis of the product.
    axes.update({k: [fixed[k]] for k in axes if k in fixed})
    for k, vals in axes.items():
        if around and k in around and len(vals) > 5:
            # A local search: the five grid values nearest the previous estimate.
            arr = np.asarray(vals, dtype=float)
            axes[k] = sorted(arr[np.argsort(np.abs(arr - around[k]))[:5]].tolist())
    keys = list(axes)
    return [
        dict(zip(keys, vals, strict=True)) for vals in itertools.product(*(axes[k] for k in keys))
    ] or [{}]


def _lstsq(y: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ beta
    sse = float(r @ r)
    return beta, sse, r


def _lstsq_physical(
    y: np.ndarray, x: np.ndarray, names: list[str], nominal: str
) -> tuple[np.ndarray, float]:
    """Least squares with the friction levels kept physical (>= 0), when the plain
    solution is not: a friction that came out negative (the first pass's switch, on the
    measured velocity, is where a coarse encoder is worst) is held at zero instead, so
    the refinement on the model's own motion can start from a model it can simulate."""
    beta, sse, _ = _lstsq(y, x)
    # The paper's columns oppose the motion with amplitude -level / K1; the linear
    # model's are levels.
    sign = -1.0 if nominal == "paper" else 1.0
    fr = np.array([n in FRICTION_KEYS for n in names])
    if not np.any(fr & (sign * beta < 0)):
        return beta, sse
    lo = np.where(fr & (sign < 0), -np.inf, np.where(fr, 0.0, -np.inf))
    hi = np.where(fr & (sign < 0), 0.0, np.inf)
    sol = lsq_linear(x, y, bounds=(lo, hi), method="bvls")
    r = y - x @ sol.x
    return sol.x, float(r @ r)


def _grid_search(
    sig: Signals,
    spec: ModelSpec,
    base: dict[str, float],
    fixed: dict[str, float],
    around: dict[str, float] | None = None,
) -> dict[str, float]:
    """The ``theta`` on the grid (``fixed`` held; only near ``around`` if given) with
    the least squared error."""
    grid = [
        {k: v for k, v in g.items() if k not in fixed}
        for g in _grids(spec, sig, base, fixed, around)
    ]
    grid = [dict(t) for t in sorted({tuple(sorted(g.items())) for g in grid})] or [{}]
    best: tuple[float, dict[str, float]] | None = None
    if spec.nominal != "paper" or not sig.window:
        for theta in grid:
            y, x, _ = design(sig, spec, {**fixed, **theta}, base)
            _, sse, _ = _lstsq(y, x)
            if best is None or sse < best[0]:
                best = (sse, theta)
    else:
        # The thresholds of each point of the rest of the grid in one batch.
        groups: dict[tuple[tuple[str, float], ...], list[float]] = {}
        for theta in grid:
            rest = tuple((k, v) for k, v in theta.items() if k != "deadzone_v")
            groups.setdefault(rest, []).append(theta.get("deadzone_v", fixed.get("deadzone_v")))
        for rest, dzs in groups.items():
            errs = sse_thresholds(sig, spec, {**fixed, **dict(rest)}, base, dzs)
            i = int(np.argmin(errs))
            if best is None or errs[i] < best[0]:
                theta = dict(rest)
                if "deadzone_v" not in fixed:
                    theta["deadzone_v"] = float(dzs[i])
                best = (float(errs[i]), theta)
    assert best is not None
    return {**fixed, **best[1]}


#: Thresholds per batch of :func:`design_thresholds` (bounds its memory: one drive
#: column per threshold and sample).
THRESHOLD_BATCH = 24


def sse_thresholds(
    sig: Signals,
    spec: ModelSpec,
    theta: dict[str, float],
    base: dict[str, float],
    thresholds_v: Sequence[float],
) -> np.ndarray:
    """The regression's squared error at each deadzone threshold, the rest of
    ``theta`` held (position-increment form)."""
    d = theta.get("delay_s", 0.0) / sig.dt
    out: list[float] = []
    for i in range(0, len(thresholds_v), THRESHOLD_BATCH):
        chunk = thresholds_v[i : i + THRESHOLD_BATCH]
        y, xs, _ = design_thresholds(sig, spec, theta, base, d, chunk)
        out += list(_sse_shared(y, xs[:, :, 0].T, xs[0, :, 1:]))
    return np.array(out)


def _sse_shared(y: np.ndarray, drives: np.ndarray, shared: np.ndarray) -> np.ndarray:
    """The least-squares error of ``y`` on ``[drives[:, i], shared]`` for each column
    ``i`` at once: ``y`` and the drives projected off the shared columns' span (their
    SVD, rank as :func:`numpy.linalg.lstsq` counts it), then one column each; a drive
    with nothing left of it (a threshold above every sample) adds nothing."""
    ry, rd = y, drives
    if shared.shape[1]:
        u, sv, _ = np.linalg.svd(shared, full_matrices=False)
        tol = np.finfo(float).eps * max(shared.shape) * (sv[0] if sv.size else 0.0)
        u = u[:, sv > tol]
        ry = y - u @ (u.T @ y)
        rd = drives - u @ (u.T @ drives)
    yy = float(ry @ ry)
    dd = np.einsum("ij,ij->j", rd, rd)
    dy = rd.T @ ry
    scale = np.einsum("ij,ij->j", drives, drives)
    ok = dd > (np.finfo(float).eps * max(drives.shape)) ** 2 * np.maximum(scale, 1e-300)
    gain = np.where(ok, dy**2 / np.where(ok, dd, 1.0), 0.0)
    return np.maximum(yy - gain, 0.0)


def fit_model(
    sig: Signals,
    spec: ModelSpec,
    base: dict[str, float],
    *,
    fixed: dict[str, float] | None = None,
    n_eff_factor: float = 1.0,
    free_tau: bool = False,
    around: dict[str, float] | None = None,
) -> Fit:
    """Fit ``spec`` to ``sig``: grid over ``theta``, least squares for ``beta``;
    standard errors from ``sigma^2 (X'X)^-1`` with the number of independent samples
    reduced by ``n_eff_factor`` (the filter's correlation).

    In the position-increment form the time constant ``tau_s`` (bounded scalar search,
    1-10 ms), the deadzone threshold (the grid's nearest values) and a dead time (between
    its grid neighbours) are then refined by coordinate descent, with the grid searched
    again around the result; ``free_tau`` frees the ``tau_s`` and ``deadzone_v`` given
    in ``fixed`` as the starting point (an effect the nominal lacks distorts both).
    ``around`` restricts the grid to the values nearest a previous estimate.
    """
    fixed = dict(fixed or {})
    theta = _grid_search(sig, spec, base, fixed, around)
    paper = bool(sig.window) and spec.nominal == "paper"
    free = {k for k in ("tau_s", "deadzone_v") if paper and (free_tau or k not in fixed)}
    if "delay_s" in theta and "delay_s" not in fixed:
        free.add("delay_s")
    pinned = {k: v for k, v in fixed.items() if k not in free}
    friction = any(EFFECTS[e].amplitudes for e in spec.effects)

    def sse_with(key: str, value: float) -> float:
        y, x, _ = design(sig, spec, {**theta, key: value}, base)
        return _lstsq(y, x)[1]

    # Coordinate descent on the continuous parameters (the nominal's and the dead
    # time), each with the rest held, then the grid again around the result: the
    # nominal's threshold and time constant come out distorted by an effect it lacks.
    for sweep in range(2 if free else 0):
        if "deadzone_v" in free:
            # With friction, first the whole threshold grid: static friction and the deadzone
            # trade off (a threshold too high stands in for a breakaway level), and from
            # the nominal's threshold the nearest grid values are a local trap.
            theta = _grid_search(
                sig,
                spec,
                base,
                {k: v for k, v in theta.items() if k != "deadzone_v"},
                None if friction and sweep == 0 else theta,
            )
            # Then finer than the grid: an integrating PI ramps slowly through the
            # threshold while the carriage is stuck, so a threshold 10 mV off starts
            # the model's motion tenths of a second early or late at every start.
            for step in DEADZONE_STEPS_V:
                trial = theta["deadzone_v"] + step * np.arange(-5, 6)
                trial = trial[(trial >= 0.0) & (trial <= DEADZONE_RANGE_V[1])]
                errs = sse_thresholds(sig, spec, theta, base, trial.tolist())
                theta = {**theta, "deadzone_v": float(trial[int(np.argmin(errs))])}
            # Last, exactly: the error changes only where the threshold passes a sample's
            # |u|, so the candidates are the midpoints between the nearest such values.
            dz0 = theta["deadzone_v"]
            mags = np.unique(np.abs(sig.u))
            near = mags[np.abs(mags - dz0) <= DEADZONE_STEPS_V[-1]]
            if near.size > 1:
                mids = 0.5 * (near[1:] + near[:-1])
                mids = mids[np.argsort(np.abs(mids - dz0))[:DEADZONE_MIDPOINTS]]
                errs = sse_thresholds(sig, spec, theta, base, [*mids.tolist(), dz0])
                if min(errs[:-1]) < errs[-1]:
                    theta = {**theta, "deadzone_v": float(mids[int(np.argmin(errs[:-1]))])}
        if "tau_s" in free:
            res = minimize_scalar(
                lambda tau: sse_with("tau_s", tau), bounds=lag_range(base), method="bounded"
            )
            theta = {**theta, "tau_s": float(res.x)}
        if "delay_s" in free:
            # The whole dead-time grid again at the new threshold and time constant (it
            # trades off with both), then continuous: a sample is split where it ends.
            theta = _grid_search(
                sig, spec, base, {k: v for k, v in theta.items() if k != "delay_s"}
            )
            step = max(sig.dt, 1e-3)
            d0 = theta["delay_s"]
            res = minimize_scalar(
                lambda dl: sse_with("delay_s", dl),
                bounds=(max(d0 - step, DELAY_RANGE_S[0]), min(d0 + step, DELAY_RANGE_S[1])),
                method="bounded",
            )
            if res.fun < sse_with("delay_s", d0):
                theta = {**theta, "delay_s": float(res.x)}
        if {"tau_s", "delay_s"} <= free:
            # A lag and a dead time trade off along a valley (tau + delay nearly fixed):
            # both at once.
            def sse_pair(p: np.ndarray, at: dict[str, float] = theta) -> float:
                y, x, _ = design(sig, spec, {**at, "tau_s": p[0], "delay_s": p[1]}, base)
                return _lstsq(y, x)[1]

            res = minimize(
                sse_pair,
                np.array([theta["tau_s"], theta["delay_s"]]),
                method="Powell",
                bounds=[lag_range(base), DELAY_RANGE_S],
            )
            if res.fun < sse_pair(np.array([theta["tau_s"], theta["delay_s"]])):
                theta = {**theta, "tau_s": float(res.x[0]), "delay_s": float(res.x[1])}
        keep = {k: theta[k] for k in ("tau_s", "delay_s", "deadzone_v") if k in theta}
        theta = _grid_search(sig, spec, base, {**pinned, **keep}, theta)
    y, x, names = design(sig, spec, theta, base)
    beta, sse = _lstsq_physical(y, x, names, spec.nominal)
    n = y.size
    # Standard errors: sigma^2 (X'X)^-1, inflated by 1 / n_eff_factor because the
    # filtered samples are correlated (about 2 fc / fs of them are independent).
    sigma2 = sse / max(n - x.shape[1], 1)
    try:
        cov = np.linalg.inv(x.T @ x) * sigma2 / max(n_eff_factor, 1e-9)
        std = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std = np.full(x.shape[1], np.nan)
    # Amplitudes + every nonlinear parameter (fixed or not; a pinned weight is known).
    k = x.shape[1] + len([k_ for k_ in theta if k_ != "gravity_v"])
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
    y, x, names = design(sig, fit.spec, fit.theta, base)
    beta = np.array([fit.beta[n] for n in names])
    y_hat = x @ beta
    r = y - y_hat
    return float(r @ r), y, y_hat


def channel_residual(
    sig: Signals, fit: Fit, base: dict[str, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Residual and target on the force/voltage channel (V for "paper", N for
    "linear"): for the paper's model the window's travel residual as a mean voltage
    error (times K1 over the window's length), against the window-mean ``V_m``."""
    if fit.spec.nominal == "paper" and sig.motion is not None:
        y, y_hat = simulated_travel(sig)
    else:
        _, y, y_hat = evaluate(sig, fit, base)
    if fit.spec.nominal == "linear":
        return y - y_hat, y
    k1 = 1.0 / fit.beta["inv_k1"]
    u = sig.u
    v_m = delayed(
        u * (np.abs(u) >= fit.theta["deadzone_v"]), fit.theta.get("delay_s", 0.0) / sig.dt
    )
    # Window travel error -> mean voltage error over the window.
    return k1 * (y - y_hat) / (sig.window * sig.dt), sig.per_window(v_m)


def effect_params(name: str, f: Fit) -> dict[str, float]:
    """The parameters of effect ``name`` in a fitted model, as the plug-in takes them
    (its own :meth:`~telesurg_env.effects.Effect.from_fit`)."""
    phys = physical(f.beta, f.spec.nominal, f.theta)
    cls = EFFECTS[name]
    levels = {col: phys.friction[col] for col, _ in cls.amplitudes}
    return {fld: levels[col] for col, fld in cls.amplitudes} | {
        k: f.theta[k] for k in cls.nonlinear_fields()
    }


def effects_of(f: Fit) -> list[Effect]:
    """A fitted model's effects as the simulator's plug-ins (friction amplitudes
    clipped to the plug-ins' range, 0 to the 13.8 V supply: a candidate that does not
    fit may come out outside it)."""
    out = []
    for name in f.spec.effects:
        params = effect_params(name, f)
        if name.endswith("friction"):
            params = {
                k: (min(max(v, 0.0), 13.8) if k.endswith("_v") else v) for k, v in params.items()
            }
        out.append(make_effect({"name": name, **params}))
    return out


def physically_valid(fit: Fit) -> bool:
    """Friction amplitudes must come out >= 0 (else the structure is not what it
    claims to be), inertia and K2 > 0."""
    phys = physical(fit.beta, fit.spec.nominal, fit.theta)
    if fit.spec.nominal == "paper" and not (
        0 < phys.k1_v_s_m < math.inf and 0 < phys.k2_v_s2_m < math.inf
    ):
        return False
    return all(v >= 0 for v in phys.friction.values())
