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
stick rule when the velocity crosses zero (see :func:`_advance`).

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
:func:`step_many` or :func:`fixed_axes` (the same period, looped over its N axes; with
fixed links the env's step runs :func:`fixed_axes` and its report in one compiled pass),
the identification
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
import warnings
from collections.abc import Iterable, Mapping

import numpy as np
from numba import njit, prange

from telesurg_env.params import AxisParams

#: The integrator's compiled functions that allocate nothing (every array is the
#: caller's): compiled without numba's reference counting (``_nrt=False``). With it,
#: each array passed down or sliced per period (``c[b]``, ``dur[k]``) cost an atomic
#: increment and decrement of the array's count, the kernel's hot spot (the at-rest
#: period spent most of its 150 ns there; on two threads the axes' counts of the one
#: shared ``c`` also bounced between the cores). Allocating here is a compile error.
#: ``_nrt`` is an underscored flag of numba's (its own tests use it); should a release
#: drop it, this line is the one place to change (``njit(cache=True)`` computes the
#: same numbers, more slowly).
kernel = njit(cache=True, _nrt=False)
#: The thin layers of a period (its pieces, substeps and record) are compiled into
#: their caller (numba's IR inlining): a call passes every array as seven words and
#: returns a tuple of a dozen floats, and the replay of a 60 s, 1 kHz record spent a
#: third of its time in those calls (25-37 % faster inlined, the same numbers to the
#: bit). :func:`_advance` stays a call: inlined too, the kernels took 30-70 s to
#: compile instead of 4-12 s, for about 15 % more.
inlined = njit(cache=True, _nrt=False, inline="always")


def _in_replay(expr: object, caller: object, callee: object) -> bool:
    """numba's inlining decision for :func:`_advance`: compiled into the replay's loop
    (the identification runs hundreds of replays a record: 15 % faster), a call
    everywhere else (the env's steps compile in seconds, not half a minute). ``caller``
    is the IR of the function being compiled, whatever was inlined into it already."""
    func_id = getattr(caller, "func_id", None)
    if func_id is None:
        warnings.warn(
            "numba's inlining cost model got a caller without func_id: the replay is "
            "compiled without _advance inlined (the same numbers, about 15 % slower)",
            RuntimeWarning,
            stacklevel=2,
        )
        return False
    return bool(func_id.func_name == _replay_periods.py_func.__name__)


__all__ = [
    "FRICTION_TERMS",
    "constants",
    "effect_terms",
    "fixed_axes",
    "friction_v",
    "piece",
    "replay",
    "step_many",
    "step_many_fixed",
    "step_many_fixed_threads",
    "step_many_threads",
    "step_one",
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
C_K2 = 16  # K2 (V s^2/m)
C_K1_B = 17  # K1 while the load back-drives the screw (V s/m)
C_K2_B = 18  # K2 back-driven (V s^2/m)
C_GRAVITY_B = 19  # K3 g back-driven (V; < 0 for a self-locking screw)
C_THREAD_LOSS_B = 20  # gamma_b / K - 1 (<= -1 for a self-locking screw)
C_N0 = 21  # R_a J_l g / (K_a K): the mode test's constant (V)
C_N1 = 22  # R_a J_l D / (K_a K m): the mode test's slope (V s/m)
C_SELF_LOCK = 23  # 1: the load cannot back-drive the screw
C_MASS_EQ = 24  # carriage + screw rotation (kg): kinetic energy lost at an end stop
C_RHO = 25  # gamma_b / gamma: the weight's term back-driven, per unit of K3 g raising
N_CONSTANTS = 26

# ------------------------------------------------------ effects and modes
E_SUBSTEP_S = 0  # largest substep (s)
E_SUBSTEPS = 1  # 1: state-dependent effects, integrate in substeps
E_SINGLE_CHANNEL = 2  # 1: the paper's single-channel encoder
E_COAST = 3  # the driver: 0 brake ([1]), 1 open inside the deadzone, 2 fast decay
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

#: A mode's switch (or a fast-decay bridge's) sooner than this is the last switch's
#: round-off (s): see :func:`_advance`.
_SWITCH_S = 1e-13

#: Padding (8-byte words) that puts each thread's scratch row on cache lines of its own.
PAD = 16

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
    c[C_K2] = p.k2_v_s2_m
    c[C_K1_B] = p.k1_back_v_s_m
    c[C_K2_B] = p.k2_back_v_s2_m
    c[C_GRAVITY_B] = p.gravity_back_v
    c[C_THREAD_LOSS_B] = p.gamma_back_m / k - 1.0
    c[C_N0] = p.screw_inertia_v_s2_m * p.gravity_m_s2
    c[C_N1] = p.screw_inertia_v_s2_m * p.viscous_friction_n_s_m / p.carriage_mass_kg
    c[C_SELF_LOCK] = float(p.self_locking)
    c[C_MASS_EQ] = p.equivalent_mass_kg
    c[C_RHO] = p.gamma_back_m / p.gamma_m
    return c


def effect_terms(
    friction: Iterable[Mapping[str, float]],
    *,
    substep_s: float,
    substeps: bool,
    single_channel: bool,
    coast: int,
    auto_home: bool,
    current_limit_a: float | None,
) -> np.ndarray:
    """The row of effect terms and modes (indices ``E_*``); ``friction`` holds each
    friction effect's :data:`FRICTION_TERMS` values."""
    e = np.zeros(N_TERMS)
    e[E_SUBSTEP_S] = substep_s
    e[E_SUBSTEPS] = float(substeps)
    e[E_SINGLE_CHANNEL] = float(single_channel)
    e[E_COAST] = float(coast)  # (an int mode: see ``_piece``)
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
@kernel
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@kernel
def _count(x: float, res: float) -> float:
    """The encoder count at ``x`` (nearest count, the reading of a quantiser)."""
    return math.floor(x / res + 0.5)


@kernel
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


@inlined
def _record(
    probe: np.ndarray,
    n: int,
    h: float,
    v0: float,
    moving: float,
    x0: float,
    drive_v: float,
    driven: float,
    weight: float,
    back_v: float,
) -> int:
    """One column of a replay's record (``h``, start speed, moving, start position,
    terminal voltage, driven, weight: the share of ``K3 g`` that acted, 1 raising and
    ``gamma_b / gamma`` back-driven, time-weighted; back_v: the mean of ``(K2 - K2_b)
    a + (K1 - K1_b) v`` over the back-driven time, the voltage by which the raising
    mode's equation misses the back-driven one), if ``probe`` has room (the env's steps
    pass none)."""
    if n < probe.shape[1]:
        probe[0, n] = h
        probe[1, n] = v0
        probe[2, n] = moving
        probe[3, n] = x0
        probe[4, n] = drive_v
        probe[5, n] = driven
        probe[6, n] = weight
        probe[7, n] = back_v
        return n + 1
    return n


@kernel
def _at_rest(c: np.ndarray, src: float, f_pos: float, f_neg: float) -> float:
    """The direction a carriage at rest breaks away in (+1, -1), or 0: it stays.

    ``src`` is the motor's drive in volts (the terminal voltage, or ``R_a I`` at a
    current limit), ``f_pos`` / ``f_neg`` the friction effects' breakaway levels. It
    moves up if the net voltage of the mode that motion would be in (see
    :func:`_advance`) is positive, down if negative; a self-locking screw undriven
    satisfies neither and holds its weight. The two cannot both hold.
    """
    g_up = c[C_GRAVITY] if c[C_N0] + src - f_pos > 0.0 else c[C_GRAVITY_B]
    if src - g_up - f_pos > 0.0:
        return 1.0
    g_down = c[C_GRAVITY] if c[C_N0] + src + f_neg < 0.0 else c[C_GRAVITY_B]
    if src - g_down + f_neg < 0.0:
        return -1.0
    return 0.0


@kernel
def _e1(lam: float, t: float) -> float:
    """``E1(t) = (1 - e^(-lam t)) / lam``: the share of the initial acceleration a
    velocity of ``K2 v' + k1 v = u`` has taken up after ``t`` (``v = v0 + a0 E1``, ``lam =
    k1 / K2``, any sign; ``E1 = t`` at ``lam = 0``). Increasing in ``t``, so the order of
    the velocity's events is the order of their ``E1``. With ``z = lam t``: ``1 / lam``
    from ``z = 38`` (``e^-z`` is below half an ulp of 1 there: the value to the bit,
    and the common case, a stretch of many time constants), ``1 - e^-z`` from ``|z| =
    0.5`` (no cancellation: within 3 ulp; ``exp`` costs half of ``expm1``), ``expm1``
    down to 0.01 and its Taylor series (to ``z^4``, relative error < 1.4e-13) below."""
    z = lam * t
    if z >= 38.0:
        return 1.0 / lam
    if abs(z) >= 0.5:
        return (1.0 - math.exp(-z)) / lam
    if abs(z) < 1e-2:
        z2 = z * z
        return t * (1.0 - z / 2.0 + z2 / 6.0 - z2 * z / 24.0 + z2 * z2 / 120.0)
    return -math.expm1(-z) / lam


@kernel
def _time_of(lam: float, e1: float) -> float:
    """The time at which :func:`_e1` reaches ``e1`` (> 0, below ``1 / lam`` when ``lam >
    0``): ``-log1p(-lam e1) / lam``, ``e1`` itself at ``lam = 0``; ``log(1 - lam e1)``
    from ``lam e1 = 0.5``, where the subtraction is exact (Sterbenz) and ``log`` costs
    half of ``log1p``."""
    if lam == 0.0:
        return e1
    y = lam * e1
    if y >= 0.5:
        return -math.log(1.0 - y) / lam
    return -math.log1p(-y) / lam


@kernel
def _path(
    x0: float, v0: float, a0: float, lam: float, t: float, e1: float
) -> tuple[float, float, float]:
    """The exact solution of ``K2 v' + k1 v = u`` over ``t`` from ``(x0, v0)``, given its
    initial acceleration ``a0 = (u - k1 v0) / K2``, ``lam = k1 / K2`` (any sign: a mode's
    damping can be negative or nearly zero; back-driven at a constant current, the
    carriage's share of the damping passes the thread with ``gamma_b < 0``, and such a
    mode ends where the thread force does) and ``e1 = E1(t)`` (:func:`_e1`; the
    integrator knows it already, having found the stretch's end by it).

    ``v = v0 + a0 E1``, ``x = x0 + v0 t + a0 E2``, ``int v^2 = v0^2 t + 2 v0 a0 E2 + a0^2
    E3`` with ``E2 = int E1 = (t - E1) / lam`` and ``E3 = int E1^2 = (t - E1 - lam
    E1^2 / 2) / lam^2``: closed forms for ``|lam t| >= 0.01``, the Taylor series (to
    ``z^4``, relative error < 1.4e-13) below, so no ``u / k1`` cancels against another
    (the form ``v_inf t + ...`` lost 1e-7 of the energy at ``k1 -> 0``). Just above
    ``|z| = 0.01`` the closed ``E3`` cancels to ``t z^2 / 3``: up to 7e-12 relative
    there (the form with ``expm1(-2z)`` lost 4e-11). Returns ``(x1, v1, integral of
    v^2 dt)``."""
    z = lam * t
    if abs(z) < 1e-2:
        z2 = z * z
        e2 = t * t * (0.5 - z / 6.0 + z2 / 24.0 - z2 * z / 120.0 + z2 * z2 / 720.0)
        e3 = t**3 * (
            1.0 / 3.0 - z / 4.0 + 7.0 * z2 / 60.0 - z2 * z / 24.0 + 31.0 * z2 * z2 / 2520.0
        )
    else:
        inv_lam = 1.0 / lam
        e2 = (t - e1) * inv_lam
        e3 = (t - e1 - 0.5 * lam * e1 * e1) * (inv_lam * inv_lam)
    return (
        x0 + v0 * t + a0 * e2,
        v0 + a0 * e1,
        v0 * v0 * t + 2.0 * v0 * a0 * e2 + a0 * a0 * e3,
    )


@kernel
def _motion(
    x0: float, v0: float, u_v: float, k1: float, k2: float, t: float
) -> tuple[float, float, float]:
    """:func:`_path` over ``t`` at the net voltage ``u_v``, velocity coefficient ``k1``
    and ``K2 = k2``: ``(x1, v1, integral of v^2 dt)``."""
    lam = k1 / k2
    return _path(x0, v0, (u_v - k1 * v0) / k2, lam, t, _e1(lam, t))


@kernel
def _impact_time(
    x0: float, v0: float, u_v: float, t_max: float, k1: float, k2: float, wall: float
) -> float:
    """When the monotonic path of :func:`_motion` from ``x0`` reaches ``wall`` inside
    ``t_max`` (bisection to 1e-15 of it: an impact is rare, exactness matters)."""
    lo, hi = 0.0, t_max
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        xm, _, _ = _motion(x0, v0, u_v, k1, k2, mid)
        if (xm - wall) * (x0 - wall) > 0.0:
            lo = mid
        else:
            hi = mid
    return hi


@njit(cache=True, _nrt=False, inline=_in_replay)
def _advance(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    src_in: float,
    volt_in: bool,
    h: float,
    f_run: float,
    has_friction: bool,
    clamp: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float]:
    """Integrate ``h`` seconds at a constant drive, exactly, through the screw's modes.

    The drive is ``src`` volts: the terminal voltage when ``volt`` (the back-EMF then
    brakes), else ``R_a I`` at a constant current (a current limit; 0 for an open
    motor). Friction effects (``has_friction``) are held at ``f_run`` while moving; at
    rest at the start, the breakaway test of :func:`_at_rest` with the friction's
    breakaway levels there decides whether the carriage moves; where the velocity
    reaches zero (the stop point is exact) it stays for the rest of ``h`` and the next
    substep decides (so a substep moves one way only, which the identification's
    friction columns rely on). Without friction the carriage turns round at once.

    ``clamp`` (+1 / -1, 0 for none) is a fast-decay bridge's commanded direction: the
    current flows only that way, so wherever the back-EMF exceeds the terminal voltage
    the motor floats (open, no current) until the speed falls back under ``src / (K_b /
    K)``; the switch is an event like the others.

    The screw's two modes ([1]'s state equation, with ``gamma`` or ``gamma_b``: see
    :attr:`~telesurg_env.params.AxisParams.gamma_back_m`): the motor drives the load
    while the thread force ``F_w = D v + m g + m a`` does work on it (``F_w v > 0``),
    the load back-drives the screw otherwise. Both are linear, so each stretch has
    the exponential solution of :func:`_path`; the motor torque fixes the sign
    of ``F_w`` in both at once, through ``n = R_a J_l (g + D v / m) / (K_a K) + drive
    - friction`` (linear in ``v``), so the modes switch where ``v`` crosses 0 or the
    ``v`` at which ``n = 0`` (there ``F_w = 0`` and the acceleration is continuous).
    The end stops are reached at their exact time; the impact destroys the kinetic
    energy and a carriage driven into a stop stays there (stalled).

    Returns ``(x, v, electrical_j, copper_j, friction_j, peak_w, edges, moving_s,
    first_direction, hit, weight_s, back_vs)``: ``friction_j`` holds the viscous, thread, effect and
    impact losses, ``edges`` the encoder counts crossed (every stretch is monotonic),
    ``moving_s`` the time spent moving, ``first_direction`` that of the first motion,
    ``weight_s`` the time integral of the weight's share (1 raising, ``gamma_b /
    gamma`` back-driven), ``back_vs`` that of ``(K2 - K2_b) a + (K1 - K1_b) v`` over
    the back-driven stretches (exact: ``(K2 - K2_b) dv + (K1 - K1_b) dx``).
    """
    kbk, inv_r, res = c[C_KBK], c[C_INV_R], c[C_RESOLUTION]
    lo, hi = c[C_TRAVEL_MIN], c[C_TRAVEL_MAX]
    e_el = e_cu = e_fr = peak = edges = moving = first = hit = w_grav = back = 0.0
    t_left = h
    f_mag = f_run
    force_mode = 0  # after a switch at n = 0: +1 forward, -1 back-driven (no re-test)
    force_elec = 0  # after a switch of a fast-decay bridge: +1 conducting, -1 open
    v_c = src_in / kbk  # where a fast-decay bridge's current changes sign
    n_x, counted = 0.0, False  # the encoder count at x, once it moves
    for it in range(256):
        if t_left <= 0.0:
            break
        src, volt = src_in, volt_in
        conducting = True
        if clamp != 0.0 and volt_in:
            if force_elec != 0:
                conducting = force_elec > 0
            else:
                conducting = (src_in - kbk * v) * clamp >= 0.0
            if not conducting:
                src, volt = 0.0, False
        force_elec = 0
        n1 = c[C_N1] - (kbk if volt else 0.0)
        if v == 0.0:
            f_pos = friction_v(e, 0.0, 1.0, x) if has_friction else 0.0
            f_neg = friction_v(e, 0.0, -1.0, x) if has_friction else 0.0
            d = _at_rest(c, src, f_pos, f_neg)
            if (d > 0.0 and x >= hi) or (d < 0.0 and x <= lo):
                hit = 1.0  # driven into the stop: stalled
                d = 0.0
            if d == 0.0:
                # At rest for the rest of ``h``: the current of a stalled motor.
                e_el += src * src * inv_r * t_left
                e_cu += src * src * inv_r * t_left
                peak = max(peak, src * src * inv_r)
                break
            f_mag = f_pos if d > 0.0 else f_neg
        else:
            d = 1.0 if v > 0.0 else -1.0
        fs = d * f_mag
        n0 = c[C_N0] + src - fs
        forward = (n0 + n1 * v) * d > 0.0 if force_mode == 0 else force_mode > 0
        force_mode = 0
        if forward:
            k1, k2, gv, loss = c[C_K1], c[C_K2], c[C_GRAVITY], c[C_THREAD_LOSS]
        else:
            k1, k2, gv, loss = c[C_K1_B], c[C_K2_B], c[C_GRAVITY_B], c[C_THREAD_LOSS_B]
        if not volt:
            k1 -= kbk
        u = src - gv - fs
        inv_k2 = 1.0 / k2
        lam = k1 * inv_k2
        a0 = (u - k1 * v) * inv_k2
        # The first event: the velocity reaching zero, or the mode's boundary. The
        # velocity is ``v + a0 E1(t)`` with ``E1`` increasing (:func:`_e1`), so an event
        # whose target needs ``E1 = r`` comes inside the stretch if ``0 < r < E1(t_left)``
        # and the first event is the one of least ``r``: one exponential tells which,
        # and only the event taken needs its time (a logarithm).
        e1_end = _e1(lam, t_left)
        e1_seg = e1_end
        kind = 0
        v_n = -n0 / n1 if n1 != 0.0 else 0.0
        if a0 != 0.0 and it < 255:
            # A stop is never skipped, however soon (a velocity left at 1e-14 m/s by the
            # brake still turns round, in the mode of its new direction); a mode's
            # switch within 0.1 ps (``E1 = t`` there) is round-off of the last one's and
            # not taken again. (The last pass takes no event: ``h`` is always
            # integrated to its end.)
            inv_a0 = 1.0 / a0
            r = -v * inv_a0
            if 0.0 < r < e1_seg:
                e1_seg, kind = r, 1
            if v_n * d > 0.0:
                r = (v_n - v) * inv_a0
                if _SWITCH_S < r < e1_seg:
                    e1_seg, kind = r, 2
            if clamp != 0.0 and volt_in and v_c * d > 0.0:
                r = (v_c - v) * inv_a0
                if _SWITCH_S < r < e1_seg:
                    e1_seg, kind = r, 4
        t_seg = t_left
        if kind != 0:
            t_event = _time_of(lam, e1_seg)
            if t_event < t_left:
                t_seg = t_event
            else:
                # Within round-off of the stretch's end: no event here (as when events
                # were compared by time), so no state is snapped to a mode's boundary
                # that the next call could not tell which side of.
                kind, e1_seg = 0, e1_end
        x1, v1, v2 = _path(x, v, a0, lam, t_seg, e1_seg)
        wall = hi if d > 0.0 else lo
        if (x1 - wall) * d > 0.0:
            t_seg = _impact_time(x, v, u, t_seg, k1, k2, wall)
            x1, v1, v2 = _motion(x, v, u, k1, k2, t_seg)
            x1 = wall
            kind = 3
        elif kind == 1:
            v1 = 0.0
        elif kind == 2:
            v1 = v_n
        elif kind == 4:
            v1 = v_c
        dx = x1 - x
        if volt:
            e_el += src * (src * t_seg - kbk * dx) * inv_r
            e_cu += (src * src * t_seg - 2.0 * src * kbk * dx + kbk * kbk * v2) * inv_r
            p_peak = max(abs(src * (src - kbk * v)), abs(src * (src - kbk * v1))) * inv_r
        else:
            e_el += src * (src * t_seg + kbk * dx) * inv_r
            e_cu += src * src * t_seg * inv_r
            p_peak = max(abs(src * (src + kbk * v)), abs(src * (src + kbk * v1))) * inv_r
        peak = max(peak, p_peak)
        load = c[C_DAMPING] * v2 + c[C_WEIGHT] * dx + 0.5 * c[C_MASS] * (v1 * v1 - v * v)
        e_fr += c[C_DAMPING] * v2 + loss * load + fs * c[C_TORQUE_FORCE] * dx
        n_x1 = _count(x1, res)
        if not counted:
            n_x, counted = _count(x, res), True
        edges += abs(n_x1 - n_x)
        n_x = n_x1
        moving += t_seg
        if forward:
            w_grav += t_seg
        else:
            w_grav += t_seg * c[C_RHO]
            back += (c[C_K2] - c[C_K2_B]) * (v1 - v) + (c[C_K1] - c[C_K1_B]) * dx
        if first == 0.0:
            first = d
        x, v = x1, v1
        t_left -= t_seg
        if kind == 3:
            # The impact: the carriage stops dead, its kinetic energy is lost.
            e_fr += 0.5 * c[C_MASS_EQ] * v * v
            v = 0.0
            hit = 1.0
        elif kind == 2:
            force_mode = -1 if forward else 1
        elif kind == 4:
            force_elec = -1 if conducting else 1
            force_mode = 1 if forward else -1  # the screw's mode carries on
        elif kind == 1 and has_friction:
            # Stuck until the next substep, which decides the breakaway; a driven motor
            # is stalled meanwhile.
            e_el += src * src * inv_r * t_left
            e_cu += src * src * inv_r * t_left
            peak = max(peak, src * src * inv_r)
            t_left = 0.0
    return x, v, e_el, e_cu, e_fr, peak, edges, moving, first, hit, w_grav, back


@inlined
def _substeps(
    c: np.ndarray,
    e: np.ndarray,
    x: float,
    v: float,
    v_m: float,
    driven: float,
    h: float,
    direction: float,
    open_motor: bool,
    clamp: float,
    probe: np.ndarray,
    n_probe: int,
) -> tuple[float, float, float, float, float, float, float, float, float, int]:
    """State-dependent effects: substeps of at most ``E_SUBSTEP_S``, each exact for the
    friction (and the current-limit mode) held at its start (see :func:`_advance`).
    Returns ``(x, v, electrical_j, copper_j, friction_j, peak_w, terminal_v, ticks,
    hit, n_probe)``."""
    n_sub = max(1, math.ceil(h / e[E_SUBSTEP_S] - 1e-9))
    hs = h / n_sub
    kbk, inv_r = c[C_KBK], c[C_INV_R]
    has_friction = e[E_FRICTION] > 0.0
    i_lim = e[E_CURRENT_LIMIT_A]
    span = i_lim / inv_r  # R_a * I_max
    e_el = e_cu = e_fr = peak = ticks = hit = 0.0
    v_term = v_m
    for _ in range(n_sub):
        x0, v0 = x, v
        over = v_m - kbk * v0
        active = i_lim > 0.0 and abs(over) > span and not open_motor
        sgn = _sign(over)
        if active and sgn * clamp < 0.0:
            src, volt = 0.0, False  # a fast-decay bridge: no current against the command
        elif active:
            src, volt = sgn * span, False
        elif open_motor:
            src, volt = 0.0, False
        else:
            src, volt = v_m, True
        s_f, x_f = abs(v0), x0
        # The friction held at the substep's mid speed and position (a predictor step
        # at the start's): second order in the substep, where the start's friction is
        # first order (stick-slip under a PI moved a 50 mm step by 2 counts per
        # halving). Where the mid friction is the start's (a constant level; a band
        # not crossed), the predictor was the step itself. (One call of
        # :func:`_advance` in the loop: the replay compiles it in once.)
        predict = has_friction and v0 != 0.0
        f_run = friction_v(e, s_f, _sign(v0), x0) if predict else 0.0
        while True:
            step = _advance(c, e, x0, v0, src, volt, hs, f_run, has_friction, clamp)
            if not predict:
                break
            predict = False
            f_mid = f_run
            if step[1] * v0 > 0.0:
                s_f, x_f = 0.5 * (abs(v0) + abs(step[1])), 0.5 * (x0 + step[0])
                f_mid = friction_v(e, s_f, _sign(v0), x_f)
            if f_mid == f_run:
                break
            f_run = f_mid
        x, v, de_el, de_cu, de_fr, p_peak, edges, t_mov, first, dhit, w_grav, back = step
        e_el += de_el
        e_cu += de_cu
        e_fr += de_fr
        peak = max(peak, p_peak)
        hit = max(hit, dhit)
        v_term = v_m
        vm_eff = v_m
        if active:
            # Constant current sgn * I_max: V = (K_b/K) v + sgn R_a I_max; the
            # terminal voltage follows the back-EMF, at the substep's mean speed.
            v_term = kbk * v + sgn * span
            vm_eff = kbk * 0.5 * (v0 + v) + sgn * span
        elif open_motor or (volt and (v_m - kbk * v) * clamp < 0.0):
            v_term = kbk * v
        n_probe = _record(
            probe, n_probe, hs, s_f, first * t_mov / hs, x_f, vm_eff, driven, w_grav / hs, back / hs
        )
        ticks += direction * edges
    return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, hit, n_probe


@inlined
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
) -> tuple[float, float, float, float, float, float, float, float, float, float, int]:
    """Integrate one constant-command piece of length ``h`` (``volts`` saturated).

    Returns ``(x, v, electrical_j, copper_j, friction_j, peak_w, terminal_v_end,
    encoder_ticks, direction, hit, n_probe)``; ``ticks`` are the single-channel
    encoder's counts, ``direction`` the command's it counts in, ``hit`` 1 when the
    carriage met an end stop.
    """
    driven = 1.0 if abs(volts) >= c[C_DEADZONE] else 0.0
    v_m = volts * driven
    if e[E_SINGLE_CHANNEL] > 0.0 and volts != 0.0:
        direction = _sign(volts)
    if v == 0.0 and driven == 0.0 and c[C_SELF_LOCK] > 0.0:
        # At rest and not driven: the self-locking screw holds the carriage (no drive,
        # so no friction and no current either), exactly, whatever the effects: nothing
        # moves, no energy flows.
        n_probe = _record(probe, n_probe, h, 0.0, 0.0, x, 0.0, 0.0, 0.0, 0.0)
        return x, v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, direction, 0.0, n_probe
    # The driver (``E_COAST``): 0 drives the terminals at V_m (brake / slow decay, [1]'s
    # model); 1 leaves the motor open inside the deadzone; 2 is a fast-decay bridge:
    # open only at an exact 0 V (PWM off), and current only in the command's direction.
    mode = e[E_COAST]
    open_motor = (mode == 1.0 and driven == 0.0) or (mode == 2.0 and volts == 0.0)
    clamp = _sign(volts) if mode == 2.0 else 0.0
    if e[E_SUBSTEPS] > 0.0:
        x, v, e_el, e_cu, e_fr, peak, v_term, ticks, hit, n_probe = _substeps(
            c, e, x, v, v_m, driven, h, direction, open_motor, clamp, probe, n_probe
        )
        return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, direction, hit, n_probe
    x0, v0 = x, v
    src = 0.0 if open_motor else v_m
    x, v, e_el, e_cu, e_fr, peak, edges, t_mov, first, hit, w_grav, back = _advance(
        c, e, x0, v0, src, not open_motor, h, 0.0, False, clamp
    )
    floating = open_motor or (v_m - c[C_KBK] * v) * clamp < 0.0
    v_term = c[C_KBK] * v if floating else v_m
    n_probe = _record(
        probe, n_probe, h, v0, first * t_mov / h, x0, v_m, driven, w_grav / h, back / h
    )
    ticks = direction * edges if e[E_SINGLE_CHANNEL] > 0.0 else 0.0
    return x, v, e_el, e_cu, e_fr, peak, v_term, ticks, direction, hit, n_probe


@njit(cache=True)
def piece(
    c: np.ndarray, e: np.ndarray, x: float, v: float, volts: float, h: float, direction: float
) -> tuple[float, float, float, float]:
    """One constant-command piece, outside any period (the homing run): ``(x, v,
    encoder_ticks, direction)``."""
    out = _piece(c, e, x, v, volts, h, direction, np.empty((8, 0)), 0)
    return out[0], out[1], out[7], out[8]


@inlined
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
    """One control period: its constant-voltage pieces (the end stops inside them: see
    :func:`_advance`) and the encoder.

    Returns ``(x, v, direction, count, electrical_j, copper_j, friction_j, peak_w,
    current_a, hit_stop, n_probe)``; energies over the period, ``peak_w`` the largest
    ``|V_m I|`` inside it (exact: monotonic on each constant-voltage piece), the
    current at its end.
    """
    x_start = x
    e_el = e_cu = e_fr = peak = v_m = ticks = hit = 0.0
    for p in range(n_pieces):
        if hs[p] <= 0.0:
            continue
        x, v, de_el, de_cu, de_fr, p_peak, v_m, dticks, direction, dhit, n_probe = _piece(
            c, e, x, v, volts[p], hs[p], direction, probe, n_probe
        )
        e_el += de_el
        e_cu += de_cu
        e_fr += de_fr
        peak = max(peak, p_peak)
        ticks += dticks
        hit = max(hit, dhit)
    # v_m is the terminal voltage at the end of the period (after any current limit).
    current = (v_m - c[C_KBK] * v) * c[C_INV_R]
    res = c[C_RESOLUTION]
    if e[E_SINGLE_CHANNEL] > 0.0:
        count = count + ticks
    else:
        count = _count(x, res)
    if e[E_AUTO_HOME] > 0.0 and (x_start - c[C_HOME]) * (x - c[C_HOME]) <= 0.0:
        count = _count(x, res)
    return x, v, direction, count, e_el, e_cu, e_fr, peak, current, hit, n_probe


@inlined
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
    volts: np.ndarray,
) -> tuple[float, float, float, float, float, float, float, float, float, float, int]:
    """Period ``k`` of an axis whose links were drawn at reset: ``dur[k]`` and
    ``src[k]`` give each piece's length and the command it applies (-1: none yet);
    records the command and the encoder's reading. ``volts`` is scratch space of
    ``dur.shape[1]`` (the caller's, allocated once rather than per period)."""
    cmd[k] = v_cmd
    n_p = dur.shape[1]
    for p in range(n_p):
        s = src[k, p]
        volts[p] = cmd[s] if s >= 0 else 0.0
    out = _period(c, e, x, v, direction, count, dur[k], volts, n_p, probe, n_probe)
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
        c,
        e,
        x,
        v,
        direction,
        count,
        k,
        v_cmd,
        dur,
        src,
        cmd,
        enc_hist,
        np.empty((8, 0)),
        0,
        np.empty(dur.shape[1]),
    )


@kernel
def _store(
    out: np.ndarray,
    b: int,
    r: tuple[float, float, float, float, float, float, float, float, float, float, int],
) -> None:
    """Column ``b`` of ``out`` (one row per quantity: ``x, v, electrical_j, copper_j,
    friction_j, peak_w, current_a, hit_stop``) from a :func:`_period` result."""
    out[0, b] = r[0]
    out[1, b] = r[1]
    out[2, b] = r[4]
    out[3, b] = r[5]
    out[4, b] = r[6]
    out[5, b] = r[7]
    out[6, b] = r[8]
    out[7, b] = r[9]


@kernel
def _table_axes(
    first: int,
    stop: int,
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
    empty: np.ndarray,
    volts: np.ndarray,
) -> None:
    """Axes ``first`` to ``stop - 1`` of :func:`step_many` (``empty``: a probe without
    rows; ``volts``: scratch of ``dur.shape[2]``, the caller's)."""
    for b in range(first, stop):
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
            volts,
        )
        x[b], v[b], direction[b], count[b] = r[0], r[1], r[2], r[3]
        k[b] += 1
        _store(out, b, r)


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
    the state arrays are updated in place, column ``out[:, b]`` gets ``(x, v,
    electrical_j, copper_j, friction_j, peak_w, current_a, hit_stop)``. On threads:
    :func:`step_many_threads`."""
    _table_axes(
        0,
        x.size,
        c,
        e,
        x,
        v,
        direction,
        count,
        k,
        v_cmd,
        dur,
        src,
        cmd,
        enc_hist,
        out,
        np.empty((8, 0)),
        np.empty(dur.shape[2]),
    )


@njit(cache=True, parallel=True)
def step_many_threads(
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
    n_threads: int,
) -> None:
    """:func:`step_many` with the axes split into ``n_threads`` contiguous chunks, one
    per thread (numba's ``prange``; the axes are independent, the result the same)."""
    n = x.size
    chunk = (n + n_threads - 1) // n_threads
    empty = np.empty((8, 0))
    # Each thread's scratch on cache lines of its own (rows padded by PAD): written
    # for every axis, a line two threads shared bounced between their cores.
    scratch = np.empty((n_threads, dur.shape[2] + PAD))
    for j in prange(n_threads):
        _table_axes(
            j * chunk,
            min(n, (j + 1) * chunk),
            c,
            e,
            x,
            v,
            direction,
            count,
            k,
            v_cmd,
            dur,
            src,
            cmd,
            enc_hist,
            out,
            empty,
            scratch[j],
        )


@kernel
def fixed_axes(
    first: int,
    stop: int,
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
    empty: np.ndarray,
    volts: np.ndarray,
    slots: np.ndarray,
) -> None:
    """Axes ``first`` to ``stop - 1`` of :func:`step_many_fixed` (``empty``, ``volts``:
    as :func:`_table_axes`, ``volts`` and the ints ``slots`` of ``hs.size``). Also the
    batched env's own entry (its step runs these axes and reads their results in one
    compiled pass: :mod:`telesurg_env.envs.vector`)."""
    n_ring = cmd_ring.shape[0]
    n_p = hs.size
    # The ring's slots are every axis's (the same step g): found once, not per axis.
    now, later = g % n_ring, (g + 1) % n_ring
    for p in range(n_p):
        slots[p] = (g - lags[p]) % n_ring
    for b in range(first, stop):
        cmd_ring[now, b] = v_cmd[b]
        for p in range(n_p):
            volts[p] = cmd_ring[slots[p], b]
        r = _period(c[b], e, x[b], v[b], direction[b], count[b], hs, volts, n_p, empty, 0)
        x[b], v[b], direction[b], count[b] = r[0], r[1], r[2], r[3]
        enc_ring[later, b] = r[3] * c[b, C_RESOLUTION]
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
    buffers indexed by the global step ``g`` (so long episodes need no tables). On
    threads: :func:`step_many_fixed_threads`."""
    fixed_axes(
        0,
        x.size,
        c,
        e,
        x,
        v,
        direction,
        count,
        g,
        v_cmd,
        hs,
        lags,
        cmd_ring,
        enc_ring,
        out,
        np.empty((8, 0)),
        np.empty(hs.size),
        np.empty(hs.size, dtype=np.int64),
    )


@njit(cache=True, parallel=True)
def step_many_fixed_threads(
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
    n_threads: int,
) -> None:
    """:func:`step_many_fixed` with the axes split into ``n_threads`` contiguous chunks,
    one per thread (the result the same)."""
    n = x.size
    chunk = (n + n_threads - 1) // n_threads
    empty = np.empty((8, 0))
    scratch = np.empty((n_threads, hs.size + PAD))  # lines of its own: see step_many_threads
    slots = np.empty((n_threads, hs.size + PAD), dtype=np.int64)
    for j in prange(n_threads):
        fixed_axes(
            j * chunk,
            min(n, (j + 1) * chunk),
            c,
            e,
            x,
            v,
            direction,
            count,
            g,
            v_cmd,
            hs,
            lags,
            cmd_ring,
            enc_ring,
            out,
            empty,
            scratch[j],
            slots[j],
        )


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
    max_pieces: int,
    skip: np.ndarray,
    checks: np.ndarray,
    origins: np.ndarray,
    targets: np.ndarray,
    budget: float,
    power: float,
    use_reading: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """One axis driven by a recorded input ``u`` (one command per period, saturated),
    from rest at ``x0``; where ``anchor[k]`` the position is set to ``x_meas[k]`` at
    the period's start (the velocity carries on), and the encoder's count to that
    position's. Returns ``(x, v, reading, starts, probe, stop)``: the position, velocity and
    encoder reading at each sample time (``n + 1``; the reading counts the way the
    axis's encoder does, so a single-channel one counts the coasting after a reversal
    backwards), the first probe column of each period (``n + 1``) and the record of every
    piece and substep (see :func:`_record`).

    Periods where ``skip[k]`` are not simulated: the state is held as it was (their
    commands are still recorded, for the links' and a dead time's later pieces). A
    caller that scores only some stretches of a record skips the rest and starts each
    stretch early enough, at an anchor, for the held velocity to have died out.

    A caller that only needs to know whether the motion misses the record by more than
    ``budget`` gives the sample indices ``checks`` (increasing), and the measured
    positions ``targets`` there and ``origins`` where each travel starts: the replay
    sums the error of the model's travel ``d = (x - origin) - (target - origin)`` as
    ``|d| ** power`` (2 the squared error, 1 the absolute; ``x`` its reading if
    ``use_reading``, else its position) as it goes, and stops at
    the first sample where that sum exceeds ``budget`` (``inf``: never). The last value
    returned is that sample, ``m`` (``n`` if it ran to the end): the arrays then hold
    the first ``m`` periods (``x``, ``v``, ``reading`` and ``starts`` up to index
    ``m``), nothing after."""
    n = u.size
    probe = np.empty((8, max_pieces))
    xs = np.empty(n + 1)
    vs = np.empty(n + 1)
    reading = np.empty(n + 1)
    starts = np.empty(n + 1, dtype=np.int64)
    n_probe, stop = _replay_periods(
        c,
        e,
        x0,
        u,
        anchor,
        x_meas,
        dur,
        src,
        skip,
        checks,
        origins,
        targets,
        budget,
        power,
        use_reading,
        np.zeros(n + 1),
        np.zeros(n + 1),
        np.empty(dur.shape[1]),
        probe,
        xs,
        vs,
        reading,
        starts,
    )
    return xs, vs, reading, starts, probe[:, :n_probe], stop


@kernel
def _replay_periods(
    c: np.ndarray,
    e: np.ndarray,
    x0: float,
    u: np.ndarray,
    anchor: np.ndarray,
    x_meas: np.ndarray,
    dur: np.ndarray,
    src: np.ndarray,
    skip: np.ndarray,
    checks: np.ndarray,
    origins: np.ndarray,
    targets: np.ndarray,
    budget: float,
    power: float,
    use_reading: bool,
    cmd: np.ndarray,
    enc_hist: np.ndarray,
    volts: np.ndarray,
    probe: np.ndarray,
    xs: np.ndarray,
    vs: np.ndarray,
    reading: np.ndarray,
    starts: np.ndarray,
) -> tuple[int, int]:
    """:func:`replay`'s periods, into its arrays (``cmd``, ``enc_hist``: zeros of ``n +
    1``; ``volts``: scratch); returns the probe columns written and the sample it stopped
    at (``n``: the end)."""
    n = u.size
    res = c[C_RESOLUTION]
    x, v, direction = x0, 0.0, 1.0
    count = _count(x0, res)
    n_probe = 0
    j, missed = 0, 0.0  # the next check; the deviation's loss summed so far
    for k in range(n):
        xs[k], vs[k] = x, v  # where the model arrives at t_k
        reading[k] = count * res
        while j < checks.size and checks[j] == k:
            # (The identification's travel error, term for term.)
            d = abs(((reading[k] if use_reading else x) - origins[j]) - (targets[j] - origins[j]))
            missed += d * d if power == 2.0 else (d if power == 1.0 else d**power)
            j += 1
        if missed > budget:
            starts[k] = n_probe
            return n_probe, k
        if anchor[k]:
            x = x_meas[k]
            count = _count(x, res)
        starts[k] = n_probe
        if skip[k]:
            cmd[k] = u[k]
            enc_hist[k + 1] = count * res
            continue
        r = _table_period(
            c, e, x, v, direction, count, k, u[k], dur, src, cmd, enc_hist, probe, n_probe, volts
        )
        x, v, direction, count, n_probe = r[0], r[1], r[2], r[3], r[10]
    xs[n], vs[n] = x, v
    reading[n] = count * res
    starts[n] = n_probe
    return n_probe, n


# ------------------------------------------------------ the deadzone's inverse
#: Relative margin of :func:`inverse_deadzone_v` above the threshold: twice float32's
#: largest relative rounding (2**-24), so the env's float32 action (the voltage over the
#: supply) still lands on the moving side of the threshold.
_INVERSE_MARGIN = 2.0**-22
#: Thresholds already found, by (axis, breakaway levels, current limit).
_THRESHOLDS: dict[tuple[AxisParams, float, float, float], tuple[float, float]] = {}


def _rest_thresholds(
    p: AxisParams, f_pos: float, f_neg: float, span_v: float
) -> tuple[float, float]:
    """The smallest ``|V|`` that moves a carriage at rest up, and down: the deadzone
    (``|V| >= deadzone_v`` drives the motor, :func:`_piece`), then the plant's own rest
    rule :func:`_at_rest` on the drive (``V``, or ``R_a I_max`` at a current limit
    ``span_v``), bisected to the last bit above the deadzone."""
    key = (p, f_pos, f_neg, span_v)
    if key not in _THRESHOLDS:
        c = constants(p)
        out = []
        for d in (1.0, -1.0):

            def moves(mag: float, d: float = d) -> bool:
                return _at_rest(c, d * min(mag, span_v), f_pos, f_neg) == d

            lo = hi = p.deadzone_v
            if not moves(hi):
                while not moves(hi):
                    if hi > 1e6:
                        raise ValueError(
                            f"no voltage moves the carriage from rest {'up' if d > 0 else 'down'}"
                            f" (breakaway {f_pos if d > 0 else f_neg} V, current limit's "
                            f"R_a I_max {span_v} V)"
                        )
                    lo, hi = hi, 2.0 * hi
                while np.nextafter(lo, hi) < hi:
                    mid = 0.5 * (lo + hi)
                    if mid in (lo, hi):
                        break
                    lo, hi = (lo, mid) if moves(mid) else (mid, hi)
            out.append(hi)
        _THRESHOLDS[key] = (out[0], out[1])
    return _THRESHOLDS[key]


def inverse_deadzone_v(
    p: AxisParams,
    ramp: np.ndarray | float,
    *,
    terms: np.ndarray | None = None,
    x_m: float = 0.0,
) -> np.ndarray:
    """The deadzone's inverse: the smallest voltage that moves a carriage at rest.

    A carriage at rest moves in direction ``d`` (+1 up / -1 down) when the armature
    voltage passes the deadzone, ``|V| >= deadzone_v`` (the threshold is on ``V``
    itself, :func:`_piece`), and the plant's rest rule :func:`_at_rest` breaks it away
    in ``d``: the drive beats the breakaway friction ``f_d`` of the friction effects
    (``friction_v(terms, 0, d, x)``; 0 without them) and the weight's term of the mode
    that motion would be in (``K3 g`` raising, ``K3 g_b < 0`` lowering a self-locking
    screw, where even the weight's way down takes torque). The voltage is found from
    that rule itself (one physics), to the last bit. On the nominal axes it is
    ``±deadzone_v`` in both directions: the weight changes how fast the carriage then
    moves, not whether; with a breakaway beyond the deadzone it is ``f + K3 g`` up and
    ``f - K3 g_b`` down on z.

    ``ramp`` in [-1, 1] scales it, in its own direction (the controllers smooth the
    jump over a band of error); the result exceeds the threshold by a relative
    ``2**-22``, so that an env's float32 action (``V / supply_v``) still moves the
    carriage.

    Parameters
    ----------
    p : AxisParams
        The axis.
    ramp : array_like of float
        Direction and fraction of the compensation, each in [-1, 1].
    terms : np.ndarray, optional
        The axis's effect row (:func:`effect_terms`), for its friction and current
        limit; default none (the nominal axis, what a controller's design model knows).
    x_m : float
        Carriage position (m), for a position-dependent friction (default 0).

    Returns
    -------
    np.ndarray
        The voltage (V), shaped like ``ramp``: ``ramp * threshold(sign(ramp))``.

    References
    ----------
    .. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012,
       System Modeling (the deadzone as static friction on the armature voltage).
    """
    r = np.asarray(ramp, dtype=np.float64)
    if not np.all(np.abs(r) <= 1.0):
        raise ValueError(f"ramp must be in [-1, 1], got {ramp!r}")
    f_pos = f_neg = 0.0
    span_v = math.inf
    if terms is not None:
        if terms[E_FRICTION] > 0.0:
            f_pos = float(friction_v(terms, 0.0, 1.0, x_m))
            f_neg = float(friction_v(terms, 0.0, -1.0, x_m))
        if terms[E_CURRENT_LIMIT_A] > 0.0:
            span_v = float(terms[E_CURRENT_LIMIT_A] * p.armature_resistance_ohm)
    up, down = _rest_thresholds(p, f_pos, f_neg, span_v)
    scale = 1.0 + _INVERSE_MARGIN
    return np.where(r > 0.0, up * scale, down * scale) * r


__all__ += ["inverse_deadzone_v"]
