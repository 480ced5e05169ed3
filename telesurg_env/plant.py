"""The lead-screw plant: the one implementation of the physics, compiled (numba).

The paper's state equation ([1], System Modeling)::

    K2 * xdd + K1 * xd + K3 * g = V_m

is first order in the velocity, so for a constant armature voltage over an interval
``h`` (zero-order hold) it has the exact solution, with ``tau = K2 / K1`` and
``v_inf = (V_m - K3 g) / K1``::

    v(t) = v_inf + (v0 - v_inf) exp(-t / tau)
    x(t) = x0 + v_inf t + (v0 - v_inf) tau (1 - exp(-t / tau))

The deadzone is [1]'s static-friction model on the armature voltage: ``V_m = 0`` while
``|V| < deadzone_v``, ``V_m = V`` above it. Inside the deadzone the motor terminals are
at 0 V (back-EMF braking) and the self-locking screw (lead angle < arctan(mu)) carries
the weight, so the gravity term is dropped and a carriage at rest stays at rest.

Effects that depend on the state (Coulomb, Stribeck, direction- or position-dependent
friction, a current limit) make the right-hand side state dependent; those are
integrated in substeps, each exact for the friction held at its start value, with a
stick rule when the velocity crosses zero (see :func:`friction_substep`).

Energy bookkeeping per interval is exact for the nominal model (closed forms of
``integral v dt`` and ``integral v^2 dt``): electrical energy in = copper loss +
friction loss + kinetic energy change + potential energy change, where the friction
loss holds the viscous ``D``, the thread friction of the screw (efficiency ``K/gamma``),
the lock's work when it holds the weight, and the work of any friction effect.

How the code is laid out
------------------------
Everything below is scalar code for one axis, compiled by numba (``cache=True``: the
machine code is kept beside this file, so only the first import on a machine compiles).
The single env calls :func:`step_one` once per control period, the batched env
:func:`step_many` (the same period, looped over its N axes), the identification
:func:`replay` (the same period, looped over a recording's samples). There is no second
copy of any equation: an axis is a row of constants (:func:`constants`, indices
``C_*``), the effects and modes a row of terms (:func:`effect_terms`, indices ``E_*``),
which each effect plug-in fills with its own :meth:`~telesurg_env.effects.Effect.
kernel_terms`. The friction law is the sum of the terms in :func:`friction_v`: a
level per direction, a Stribeck bump and a band of the travel.

References
----------
.. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
from numba import njit

from telesurg_env.params import AxisParams

__all__ = [
    "FRICTION_TERMS",
    "constants",
    "effect_terms",
    "free_segment",
    "friction_substep",
    "friction_v",
    "piece",
    "replay",
    "segment_energy",
    "step_many",
    "step_many_fixed",
    "step_one",
    "turning_position",
]

# ------------------------------------------------------------- axis constants
C_K1 = 0  # K1 (V s/m)
C_TAU = 1  # K2 / K1 (s)
C_GRAVITY = 2  # K3 g (V)
C_DEADZONE = 3  # (V)
C_SUPPLY = 4  # (V)
C_INV_R = 5  # 1 / R_a (S)
C_KBK = 6  # K_b / K: volts per (m/s) of carriage speed
C_TORQUE_FORCE = 7  # K_a / (R_a K): carriage force per volt of friction voltage (N/V)
C_MASS = 8  # carriage mass (kg)
C_WEIGHT = 9  # m g (N)
C_DAMPING = 10  # D (N s/m)
C_THREAD_LOSS = 11  # gamma / K - 1: thread friction per unit of load power
C_TRAVEL_MIN = 12  # (m)
C_TRAVEL_MAX = 13  # (m)
C_RESOLUTION = 14  # encoder resolution (m)
C_HOME = 15  # home switch (m)
N_CONSTANTS = 16

# ------------------------------------------------------ effects and modes
E_SUBSTEP_S = 0  # largest substep (s)
E_SUBSTEPS = 1  # 1: state-dependent effects, integrate in substeps
E_SINGLE_CHANNEL = 2  # 1: the paper's single-channel encoder
E_COAST = 3  # 1: the driver opens the motor inside the deadzone
E_AUTO_HOME = 4  # 1: re-zero the encoder when the home switch is crossed
E_CURRENT_LIMIT_A = 5  # armature current limit (A), 0 for none
E_FRICTION = 6  # 1: a friction effect is present
E_LEVEL_POSITIVE_V = 7  # friction level moving in +x (V)
E_LEVEL_NEGATIVE_V = 8  # friction level moving in -x (V)
E_STRIBECK_EXCESS_V = 9  # breakaway minus running level (V)
E_STRIBECK_VELOCITY = 10  # Stribeck velocity (m/s)
E_BAND_EXTRA_V = 11  # extra friction inside a band of the travel (V)
E_BAND_CENTER_M = 12
E_BAND_WIDTH_M = 13
N_TERMS = 14

#: The friction vocabulary of :func:`friction_v`: the terms an effect's
#: ``kernel_terms`` may set, and whether two effects' values add up (levels) or
#: must be unique (the shape of one bump, one band).
FRICTION_TERMS: dict[str, tuple[int, bool]] = {
    "level_positive_v": (E_LEVEL_POSITIVE_V, True),
    "level_negative_v": (E_LEVEL_NEGATIVE_V, True),
    "stribeck_excess_v": (E_STRIBECK_EXCESS_V, False),
    "stribeck_velocity_m_s": (E_STRIBECK_VELOCITY, False),
    "band_extra_v": (E_BAND_EXTRA_V, False),
    "band_center_m": (E_BAND_CENTER_M, False),
    "band_width_m": (E_BAND_WIDTH_M, False),
}

#: Stribeck velocity and band width when absent (never divided by, never matched).
_UNUSED = 1.0


def constants(p: AxisParams) -> np.ndarray:
    """The row of constants of one axis (indices ``C_*``), from its parameters."""
    k = p.pitch_constant_m_rad
    c = np.empty(N_CONSTANTS)
    c[C_K1] = p.k1_v_s_m
    c[C_TAU] = p.time_constant_s
    c[C_GRAVITY] = p.gravity_v
    c[C_DEADZONE] = p.deadzone_v
    c[C_SUPPLY] = p.supply_v
    c[C_INV_R] = 1.0 / p.armature_resistance_ohm
    c[C_KBK] = p.back_emf_v_s_rad / k
    c[C_TORQUE_FORCE] = p.torque_constant_n_m_a / (p.armature_resistance_ohm * k)
    c[C_MASS] = p.carriage_mass_kg
    c[C_WEIGHT] = p.carriage_mass_kg * p.gravity_m_s2
    c[C_DAMPING] = p.viscous_friction_n_s_m
    c[C_THREAD_LOSS] = p.gamma_m / k - 1.0
    c[C_TRAVEL_MIN] = p.travel_min_m
    c[C_TRAVEL_MAX] = p.travel_max_m
    c[C_RESOLUTION] = p.encoder_resolution_m
    c[C_HOME] = p.home_switch_m
    return c


def effect_terms(
    friction: Iterable[Mapping[str, float]],
    *,
    substep_s: float,
    substeps: bool,
    single_channel: bool,
    coast: bool,
    auto_home: bool,
    current_limit_a: float | None,
) -> np.ndarray:
    """The row of effect terms and modes (indices ``E_*``); ``friction`` holds each
    friction effect's :data:`FRICTION_TERMS` values."""
    e = np.zeros(N_TERMS)
    e[E_SUBSTEP_S] = substep_s
    e[E_SUBSTEPS] = float(substeps)
    e[E_SINGLE_CHANNEL] = float(single_channel)
    e[E_COAST] = float(coast)
    e[E_AUTO_HOME] = float(auto_home)
    e[E_CURRENT_LIMIT_A] = 0.0 if current_limit_a is None else float(current_limit_a)
    e[E_STRIBECK_VELOCITY] = _UNUSED
    e[E_BAND_WIDTH_M] = _UNUSED
    taken: set[str] = set()
    for terms in friction:
        e[E_FRICTION] = 1.0
        for name, value in terms.items():
            if name not in FRICTION_TERMS:
                raise ValueError(f"unknown friction term {name!r}; known: {list(FRICTION_TERMS)}")
            idx, adds = FRICTION_TERMS[name]
            if adds:
                e[idx] += float(value)
            elif name in taken:
                raise ValueError(f"two effects set the friction term {name!r}: one of each shape")
            else:
                e[idx] = float(value)
                taken.add(name)
    return e


# ------------------------------------------------------------------ physics
@njit(cache=True)
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True)
def _count(x: float, res: float) -> float:
    """The encoder count at ``x`` (nearest count, the reading of a quantiser)."""
    return math.floor(x / res + 0.5)


@njit(cache=True)
def free_segment(
    x0: float, v0: float, u_v: float, h_s: float, decay: float, k1: float, tau: float
) -> tuple[float, float, float]:
    """Exact solution over ``h_s`` for a constant net voltage ``u_v``.

    ``u_v`` is the voltage left after gravity and friction (``K2 xdd + K1 xd = u``);
    ``decay = exp(-h_s / tau)``, with ``k1`` and ``tau`` the velocity coefficient and
    time constant (a current-limited or open motor has others than the plant's).
    Returns ``(x1, v1, integral of v^2 dt)``.
    """
    v_inf = u_v / k1
    dv = v0 - v_inf
    one_minus = 1.0 - decay
    x1 = x0 + v_inf * h_s + dv * tau * one_minus
    v1 = v_inf + dv * decay
    v2_int = (
        v_inf * v_inf * h_s
        + 2.0 * v_inf * dv * tau * one_minus
        + dv * dv * 0.5 * tau * (1.0 - decay * decay)
    )
    return x1, v1, v2_int


@njit(cache=True)
def turning_position(
    c: np.ndarray, x0: float, v0: float, u_v: float, h_s: float, x1: float
) -> float:
    """Where the carriage turns round inside the interval, else ``x1``.

    The velocity is monotonic on a constant-input interval, so it changes sign at most
    once, at ``t* = tau ln(1 - v0 / v_inf)`` when ``v0`` and ``v_inf`` have opposite
    signs; there ``x* = x0 + tau v0 + v_inf t*``. The single-channel encoder needs it:
    it counts every sector edge crossed, in both legs.
    """
    v_inf = u_v / c[C_K1]
    if v0 * v_inf < 0.0:
        t_star = c[C_TAU] * math.log(1.0 - v0 / v_inf)
        if t_star < h_s:
            return x0 + c[C_TAU] * v0 + v_inf * t_star
    return x1


@njit(cache=True)
def _edges(x0: float, xt: float, x1: float, res: float) -> float:
    """Sector edges crossed going ``x0 -> xt -> x1`` (both legs of a turn)."""
    return abs(_count(xt, res) - _count(x0, res)) + abs(_count(x1, res) - _count(xt, res))


@njit(cache=True)
def segment_energy(
    c: np.ndarray,
    v_m: float,
    driven: float,
    x0: float,
    x1: float,
    v0: float,
    v1: float,
    v2_int: float,
    h_s: float,
    friction_work_j: float,
) -> tuple[float, float, float]:
    """Electrical energy in, copper loss and friction loss over one interval (J).

    With ``I = (V_m - (K_b/K) v) / R_a``:

    * electrical: ``integral V_m I dt = V_m (V_m h - (K_b/K) dx) / R_a``
    * copper: ``integral R_a I^2 dt``, from ``integral v dt = dx`` and ``integral v^2 dt``
    * friction: ``D int v^2 + (gamma/K - 1) int F_w v dt`` (thread friction of the load
      force ``F_w = D v + m g + m a`` [1]) ``- m g dx`` when the lock holds the weight
      (not driven), plus ``friction_work_j`` of the friction effects.

    Kinetic energy ``m_eq v^2 / 2`` and potential energy ``m g x`` close the balance.
    """
    dx = x1 - x0
    kbk = c[C_KBK]
    inv_r = c[C_INV_R]
    e_elec = v_m * (v_m * h_s - kbk * dx) * inv_r
    e_cu = (v_m * v_m * h_s - 2.0 * v_m * kbk * dx + kbk * kbk * v2_int) * inv_r
    load_work = (
        c[C_DAMPING] * v2_int + c[C_WEIGHT] * dx * driven + 0.5 * c[C_MASS] * (v1 * v1 - v0 * v0)
    )
    e_fric = (
        c[C_DAMPING] * v2_int
        + c[C_THREAD_LOSS] * load_work
        - c[C_WEIGHT] * dx * (1.0 - driven)
        + friction_work_j
    )
    return e_elec, e_cu, e_fric


@njit(cache=True)
def friction_v(e: np.ndarray, speed: float, direction: float, x: float) -> float:
    """The friction magnitude (V equivalent, >= 0) of the effects in ``e`` at ``speed``
    >= 0 moving in ``direction`` (+1 / -1) at position ``x``: the level of that
    direction, plus a Stribeck bump ``excess exp(-(speed / v_s)^2)`` (Armstrong-
    Helouvry et al., Automatica 30(7), 1994), plus the band's extra friction inside it."""
    f = e[E_LEVEL_POSITIVE_V] if direction > 0.0 else e[E_LEVEL_NEGATIVE_V]
    if e[E_STRIBECK_EXCESS_V] != 0.0:
        r = speed / e[E_STRIBECK_VELOCITY]
        f += e[E_STRIBECK_EXCESS_V] * math.exp(-r * r)
    if e[E_BAND_EXTRA_V] != 0.0 and abs(x - e[E_BAND_CENTER_M]) <= 0.5 * e[E_BAND_WIDTH_M]:
        f += e[E_BAND_EXTRA_V]
    return f


@njit(cache=True)
def friction_substep(
    c: np.ndarray,
    e: np.ndarray,
    x0: float,
    v0: float,
    drive_v: float,
    h_s: float,
    decay: float,
    k1: float,
    tau: float,
) -> tuple[float, float, float, float, float]:
    """One substep with the friction (:func:`friction_v`) held at its start value.

    ``drive_v`` is the armature voltage less gravity. Moving, friction opposes the
    velocity; at rest it opposes the drive up to the breakaway level ``friction_v(0,
    sign(drive), x)`` (stiction: a drive below it leaves the carriage at rest). If the
    velocity reaches zero inside the substep the carriage sticks there (exact stop
    point; the next substep decides breakaway). The error is first order in ``h_s``;
    the convergence test halves ``h_s``. ``k1``, ``tau``: as in :func:`free_segment`.

    Returns ``(x1, v1, integral v^2 dt, friction work in J, moving)`` with ``moving``
    the direction of motion times the fraction of the substep spent moving (0 when the
    carriage stays stuck; the stop point is exact): the friction the substep really saw.
    """
    moving = v0 != 0.0
    direction = _sign(v0) if moving else _sign(drive_v)
    f_mag = friction_v(e, abs(v0), direction, x0)
    if moving:
        f_v = direction * f_mag
    else:
        f_v = min(max(drive_v, -f_mag), f_mag)
    u = drive_v - f_v
    x1, v1, v2_int = free_segment(x0, v0, u, h_s, decay, k1, tau)
    frac = 1.0 if v1 != 0.0 else 0.0
    if moving and v1 * v0 <= 0.0:
        # Stop point: v(t*) = 0 with exp(-t*/tau) = v_inf / (v_inf - v0). (Clipped: if
        # v1 only underflowed to 0 with v_inf = 0 the stop is at the end.)
        v_inf = u / k1
        decay_star = min(max(v_inf / (v_inf - v0), 1e-300), 1.0)
        t_star = -tau * math.log(decay_star)
        x1, _, v2_int = free_segment(x0, v0, u, t_star, decay_star, k1, tau)
        v1 = 0.0
        frac = t_star / h_s if h_s > 0.0 else 0.0
    work = f_v * c[C_TORQUE_FORCE] * (x1 - x0)
    return x1, v1, v2_int, work, direction * frac


@njit(cache=True)
def _record(
    probe: np.ndarray,
    n: int,
    h: float,
    v0: float,
    moving: float,
    x0: float,
    drive_v: float,
    driven: float,
) -> int:
    """One row of a replay's record (``h``, start speed, moving, start position,
    terminal voltage, driven), if ``probe`` has room (the env's steps pass none)."""
    if n < probe.shape[0]:
        probe[n, 0] = h
        probe[n, 1] = v0
        probe[n, 2] = moving
        probe[n, 3] = x0
        probe[n, 4] = drive_v
        probe[n, 5] = driven
        return n + 1
    return n


@njit(cache=True)
def _substeps(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    v_m: float,
    driven: float,
    h: float,
    direction: float,
    probe: np.ndarray,
    n_probe: int,
) -> tuple[float, float, float, float, float, float, float, float, int]:
    """State-dependent effects: substeps of at most ``E_SUBSTEP_S``, each exact for the
    friction (and the current-limit mode) held at its start. Returns ``(x, v,
    electrical_j, copper_j, friction_j, peak_w, terminal_v, ticks, n_probe)``."""
    n_sub = max(1, math.ceil(h / e[E_SUBSTEP_S] - 1e-9))
    hs = h / n_sub
    tau, k1, kbk = c[C_TAU], c[C_K1], c[C_KBK]
    inv_r, res, gravity = c[C_INV_R], c[C_RESOLUTION], c[C_GRAVITY]
    single = e[E_SINGLE_CHANNEL] > 0.0
    has_friction = e[E_FRICTION] > 0.0
    i_lim = e[E_CURRENT_LIMIT_A]
    limited = i_lim > 0.0
    span = i_lim / inv_r  # R_a * I_max
    k1_lim = k1 - kbk  # velocity coefficient at constant current
    tau_lim = tau * k1 / k1_lim if limited else tau
    decay_lim = math.exp(-hs / tau_lim)
    # Open circuit inside the deadzone: no current, no back-EMF braking.
    open_motor = e[E_COAST] > 0.0 and driven == 0.0
    k1_off = k1 - kbk if open_motor else k1
    tau_off = tau * k1 / k1_off
    decay_off = math.exp(-hs / tau_off)
    e_el = e_cu = e_fr = peak = ticks = 0.0
    v_term = v_m
    for _ in range(n_sub):
        x0, v0 = x, v
        active = False
        sgn = 0.0
        if limited:
            over = v_m - kbk * v0
            active = abs(over) > span and not open_motor  # an open motor draws no current
            sgn = _sign(over)
        if active:
            drive_v, k1_i, tau_i, decay = sgn * span - gravity * driven, k1_lim, tau_lim, decay_lim
        else:
            drive_v, k1_i, tau_i, decay = v_m - gravity * driven, k1_off, tau_off, decay_off
        if has_friction:
            x, v, v2, work, moving = friction_substep(c, e, x0, v0, drive_v, hs, decay, k1_i, tau_i)
            xt = x
        else:
            x, v, v2 = free_segment(x0, v0, drive_v, hs, decay, k1_i, tau_i)
            work = 0.0
            moving = _sign(v0) if v0 != 0.0 else _sign(v)
            # (With a current limit the substeps are short enough that a turn inside
            # one, at near-zero speed, moves the carriage far below a count.)
            xt = turning_position(c, x0, v0, drive_v, hs, x) if single and not limited else x
        de_el, de_cu, de_fr = segment_energy(c, v_m, driven, x0, x, v0, v, v2, hs, work)
        p_peak = max(abs(v_m * (v_m - kbk * v0)), abs(v_m * (v_m - kbk * v))) * inv_r
        v_term = v_m
        vm_eff = v_m
        if active:
            # Constant current sgn * I_max: V = (K_b/K) v + sgn R_a I_max.
            de_el = sgn * i_lim * kbk * (x - x0) + i_lim * span * hs
            de_cu = i_lim * span * hs
            p_peak = i_lim * max(abs(kbk * v0 + sgn * span), abs(kbk * v + sgn * span))
            v_term = kbk * v + sgn * span
            # The terminal voltage follows the back-EMF, at the substep's mean speed:
            # K2 v' + K1 v = V - K3g holds in both modes.
            vm_eff = kbk * 0.5 * (v0 + v) + sgn * span
        if open_motor:
            de_cu = 0.0
            v_term = kbk * v
        e_el += de_el
        e_cu += de_cu
        e_fr += de_fr
        peak = max(peak, p_peak)
        n_probe = _record(probe, n_probe, hs, v0, moving, x0, vm_eff, driven)
        if single:
            ticks += direction * _edges(x0, xt, x, res)
    return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, n_probe


@njit(cache=True)
def _piece(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    volts: float,
    h: float,
    direction: float,
    probe: np.ndarray,
    n_probe: int,
) -> tuple[float, float, float, float, float, float, float, float, float, int]:
    """Integrate one constant-command piece of length ``h`` (``volts`` saturated).

    Returns ``(x, v, electrical_j, copper_j, friction_j, peak_w, terminal_v_end,
    encoder_ticks, direction, n_probe)``; ``ticks`` are the single-channel encoder's
    counts, ``direction`` the command's it counts in.
    """
    driven = 1.0 if abs(volts) >= c[C_DEADZONE] else 0.0
    v_m = volts * driven
    single = e[E_SINGLE_CHANNEL] > 0.0
    if single and volts != 0.0:
        direction = _sign(volts)
    if v == 0.0 and driven == 0.0:
        # At rest and not driven: the self-locking screw holds the carriage (no drive,
        # so no friction and no current either), exactly, whatever the effects: nothing
        # moves, no energy flows.
        n_probe = _record(probe, n_probe, h, 0.0, 0.0, x, 0.0, 0.0)
        return x, v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, direction, n_probe
    if e[E_SUBSTEPS] > 0.0:
        x, v, e_el, e_cu, e_fr, peak, v_term, ticks, n_probe = _substeps(
            c, e, x, v, v_m, driven, h, direction, probe, n_probe
        )
        return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, direction, n_probe
    x0, v0 = x, v
    u = v_m - c[C_GRAVITY] * driven
    kbk = c[C_KBK]
    k1, tau = c[C_K1], c[C_TAU]
    open_motor = e[E_COAST] > 0.0 and driven == 0.0
    if open_motor:
        # Open circuit inside the deadzone: no current, no back-EMF braking.
        k1 = k1 - kbk
        tau = c[C_TAU] * c[C_K1] / k1
    x, v, v2 = free_segment(x0, v0, u, h, math.exp(-h / tau), k1, tau)
    e_el, e_cu, e_fr = segment_energy(c, v_m, driven, x0, x, v0, v, v2, h, 0.0)
    v_term = v_m
    if open_motor:
        e_cu = 0.0
        v_term = kbk * v
    peak = max(abs(v_m * (v_m - kbk * v0)), abs(v_m * (v_m - kbk * v))) * c[C_INV_R]
    moving = _sign(v0) if v0 != 0.0 else _sign(v)
    n_probe = _record(probe, n_probe, h, v0, moving, x0, v_m, driven)
    ticks = 0.0
    if single:
        xt = turning_position(c, x0, v0, u, h, x)
        ticks = direction * _edges(x0, xt, x, c[C_RESOLUTION])
    return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, direction, n_probe


@njit(cache=True)
def piece(
    c: np.ndarray, e: np.ndarray, x: float, v: float, volts: float, h: float, direction: float
) -> tuple[float, float, float, float]:
    """One constant-command piece, outside any period (the homing run): ``(x, v,
    encoder_ticks, direction)``."""
    out = _piece(c, e, x, v, volts, h, direction, np.empty((0, 6)), 0)
    return out[0], out[1], out[7], out[8]


@njit(cache=True)
def _period(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    direction: float,
    count: float,
    hs: np.ndarray,
    volts: np.ndarray,
    n_pieces: int,
    probe: np.ndarray,
    n_probe: int,
) -> tuple[float, float, float, float, float, float, float, float, float, float, int]:
    """One control period: its constant-voltage pieces, the end stops (the carriage
    stops dead at the travel limits) and the encoder.

    Returns ``(x, v, direction, count, electrical_j, copper_j, friction_j, peak_w,
    current_a, hit_stop, n_probe)``; energies over the period, ``peak_w`` the largest
    ``|V_m I|`` inside it (exact: monotonic on each constant-voltage piece), the
    current at its end.
    """
    x_start = x
    e_el = e_cu = e_fr = peak = v_m = ticks = 0.0
    for p in range(n_pieces):
        if hs[p] <= 0.0:
            continue
        x, v, de_el, de_cu, de_fr, p_peak, v_m, dticks, direction, n_probe = _piece(
            c, e, x, v, volts[p], hs[p], direction, probe, n_probe
        )
        e_el += de_el
        e_cu += de_cu
        e_fr += de_fr
        peak = max(peak, p_peak)
        ticks += dticks
    hit = x < c[C_TRAVEL_MIN] or x > c[C_TRAVEL_MAX]
    if hit:
        x = min(max(x, c[C_TRAVEL_MIN]), c[C_TRAVEL_MAX])
        v = 0.0
    # v_m is the terminal voltage at the end of the period (after any current limit).
    current = (v_m - c[C_KBK] * v) * c[C_INV_R]
    res = c[C_RESOLUTION]
    if e[E_SINGLE_CHANNEL] > 0.0:
        count = count + ticks
    else:
        count = _count(x, res)
    if e[E_AUTO_HOME] > 0.0 and (x_start - c[C_HOME]) * (x - c[C_HOME]) <= 0.0:
        count = _count(x, res)
    return x, v, direction, count, e_el, e_cu, e_fr, peak, current, 1.0 if hit else 0.0, n_probe


@njit(cache=True)
def _table_period(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    direction: float,
    count: float,
    k: int,
    v_cmd: float,
    dur: np.ndarray,
    src: np.ndarray,
    cmd: np.ndarray,
    enc_hist: np.ndarray,
    probe: np.ndarray,
    n_probe: int,
) -> tuple[float, float, float, float, float, float, float, float, float, float, int]:
    """Period ``k`` of an axis whose links were drawn at reset: ``dur[k]`` and
    ``src[k]`` give each piece's length and the command it applies (-1: none yet);
    records the command and the encoder's reading."""
    cmd[k] = v_cmd
    n_p = dur.shape[1]
    hs = np.empty(n_p)
    volts = np.empty(n_p)
    for p in range(n_p):
        hs[p] = dur[k, p]
        s = src[k, p]
        volts[p] = cmd[s] if s >= 0 else 0.0
    out = _period(c, e, x, v, direction, count, hs, volts, n_p, probe, n_probe)
    enc_hist[k + 1] = out[3] * c[C_RESOLUTION]
    return out


@njit(cache=True)
def step_one(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    direction: float,
    count: float,
    k: int,
    v_cmd: float,
    dur: np.ndarray,
    src: np.ndarray,
    cmd: np.ndarray,
    enc_hist: np.ndarray,
) -> tuple[float, float, float, float, float, float, float, float, float, float, int]:
    """Period ``k`` of one axis (the single env's step): see :func:`_period`."""
    return _table_period(
        c, e, x, v, direction, count, k, v_cmd, dur, src, cmd, enc_hist, np.empty((0, 6)), 0
    )


@njit(cache=True)
def _store(
    out: np.ndarray,
    b: int,
    r: tuple[float, float, float, float, float, float, float, float, float, float, int],
) -> None:
    """``out[b] = (x, v, electrical_j, copper_j, friction_j, peak_w, current_a,
    hit_stop)`` from a :func:`_period` result."""
    out[b, 0] = r[0]
    out[b, 1] = r[1]
    out[b, 2] = r[4]
    out[b, 3] = r[5]
    out[b, 4] = r[6]
    out[b, 5] = r[7]
    out[b, 6] = r[8]
    out[b, 7] = r[9]


@njit(cache=True)
def step_many(
    c: np.ndarray,
    e: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    direction: np.ndarray,
    count: np.ndarray,
    k: np.ndarray,
    v_cmd: np.ndarray,
    dur: np.ndarray,
    src: np.ndarray,
    cmd: np.ndarray,
    enc_hist: np.ndarray,
    out: np.ndarray,
) -> None:
    """One period of N axes with their own link tables (``c[b]``, ``dur[b]``, ...):
    the state arrays are updated in place, ``out[b]`` gets ``(x, v, electrical_j,
    copper_j, friction_j, peak_w, current_a, hit_stop)``."""
    empty = np.empty((0, 6))
    for b in range(x.size):
        r = _table_period(
            c[b],
            e,
            x[b],
            v[b],
            direction[b],
            count[b],
            k[b],
            v_cmd[b],
            dur[b],
            src[b],
            cmd[b],
            enc_hist[b],
            empty,
            0,
        )
        x[b], v[b], direction[b], count[b] = r[0], r[1], r[2], r[3]
        k[b] += 1
        _store(out, b, r)


@njit(cache=True)
def step_many_fixed(
    c: np.ndarray,
    e: np.ndarray,
    x: np.ndarray,
    v: np.ndarray,
    direction: np.ndarray,
    count: np.ndarray,
    g: int,
    v_cmd: np.ndarray,
    hs: np.ndarray,
    lags: np.ndarray,
    cmd_ring: np.ndarray,
    enc_ring: np.ndarray,
    out: np.ndarray,
) -> None:
    """One period of N axes whose links are fixed (no jitter, no loss): every axis
    sees the same pieces ``hs``, the command issued ``lags`` periods ago, kept in ring
    buffers indexed by the global step ``g`` (so long episodes need no tables)."""
    n_ring = cmd_ring.shape[0]
    n_p = hs.size
    volts = np.empty(n_p)
    empty = np.empty((0, 6))
    for b in range(x.size):
        cmd_ring[g % n_ring, b] = v_cmd[b]
        for p in range(n_p):
            volts[p] = cmd_ring[(g - lags[p]) % n_ring, b]
        r = _period(c[b], e, x[b], v[b], direction[b], count[b], hs, volts, n_p, empty, 0)
        x[b], v[b], direction[b], count[b] = r[0], r[1], r[2], r[3]
        enc_ring[(g + 1) % n_ring, b] = r[3] * c[b, C_RESOLUTION]
        _store(out, b, r)


@njit(cache=True)
def replay(
    c: np.ndarray,
    e: np.ndarray,
    x0: float,
    u: np.ndarray,
    anchor: np.ndarray,
    x_meas: np.ndarray,
    dur: np.ndarray,
    src: np.ndarray,
    max_rows: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One axis driven by a recorded input ``u`` (one command per period, saturated),
    from rest at ``x0``; where ``anchor[k]`` the position is set to ``x_meas[k]`` at
    the period's start (the velocity carries on). Returns ``(x, v, starts, probe)``:
    the position and velocity at each sample time (``n + 1``), the first probe row of
    each period (``n + 1``) and the record of every piece and substep (see
    :func:`_record`)."""
    n = u.size
    cmd = np.zeros(n + 1)
    enc_hist = np.zeros(n + 1)
    probe = np.empty((max_rows, 6))
    xs = np.empty(n + 1)
    vs = np.empty(n + 1)
    starts = np.empty(n + 1, dtype=np.int64)
    x, v, direction = x0, 0.0, 1.0
    count = _count(x0, c[C_RESOLUTION])
    n_probe = 0
    for k in range(n):
        xs[k], vs[k] = x, v  # where the model arrives at t_k
        if anchor[k]:
            x = x_meas[k]
        starts[k] = n_probe
        r = _table_period(
            c, e, x, v, direction, count, k, u[k], dur, src, cmd, enc_hist, probe, n_probe
        )
        x, v, direction, count, n_probe = r[0], r[1], r[2], r[3], r[10]
    xs[n], vs[n] = x, v
    starts[n] = n_probe
    return xs, vs, starts, probe[:n_probe]
