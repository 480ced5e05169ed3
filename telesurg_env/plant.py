"""The lead-screw plant: pure functions over floats or arrays (one axis or N at once).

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

References
----------
.. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from telesurg_env.ops import Ops
from telesurg_env.params import AxisParams

__all__ = [
    "PlantConstants",
    "drive",
    "free_segment",
    "friction_substep",
    "segment_energy",
    "turning_position",
]


@dataclass(frozen=True)
class PlantConstants:
    """The coefficients the integrator needs, as floats (one axis) or arrays (N axes).

    Built from :class:`~telesurg_env.params.AxisParams` by :meth:`of` (floats) or
    :meth:`stack` (arrays, one entry per axis or env). Units are SI throughout.
    """

    k1_v_s_m: Any
    tau_s: Any
    gravity_v: Any
    deadzone_v: Any
    supply_v: Any
    inv_resistance_s: Any  # 1 / R_a
    back_emf_v_s_m: Any  # K_b / K: volts per (m/s) of carriage speed
    torque_force_n_v: Any  # K_a / (R_a K): carriage force per volt of friction voltage
    equivalent_mass_kg: Any
    mass_kg: Any
    weight_n: Any
    damping_n_s_m: Any
    thread_loss: Any  # gamma / K - 1: thread friction per unit of load power
    travel_min_m: Any
    travel_max_m: Any
    encoder_resolution_m: Any

    @classmethod
    def of(cls, p: AxisParams) -> PlantConstants:
        """Python-float constants of one axis."""
        k = p.pitch_constant_m_rad
        return cls(
            k1_v_s_m=p.k1_v_s_m,
            tau_s=p.time_constant_s,
            gravity_v=p.gravity_v,
            deadzone_v=p.deadzone_v,
            supply_v=p.supply_v,
            inv_resistance_s=1.0 / p.armature_resistance_ohm,
            back_emf_v_s_m=p.back_emf_v_s_rad / k,
            torque_force_n_v=p.torque_constant_n_m_a / (p.armature_resistance_ohm * k),
            equivalent_mass_kg=p.equivalent_mass_kg,
            mass_kg=p.carriage_mass_kg,
            weight_n=p.carriage_mass_kg * p.gravity_m_s2,
            damping_n_s_m=p.viscous_friction_n_s_m,
            thread_loss=p.gamma_m / k - 1.0,
            travel_min_m=p.travel_min_m,
            travel_max_m=p.travel_max_m,
            encoder_resolution_m=p.encoder_resolution_m,
        )

    @classmethod
    def stack(cls, params: Sequence[AxisParams]) -> PlantConstants:
        """Array constants, one entry per element of ``params`` (shape ``(N,)``)."""
        each = [cls.of(p) for p in params]
        return cls(
            **{
                f.name: np.array([getattr(c, f.name) for c in each], dtype=np.float64)
                for f in fields(cls)
            }
        )


def drive(ops: Ops, c: PlantConstants, v_cmd: Any) -> tuple[Any, Any]:
    """Armature voltage after the deadzone, and the "driven" flag.

    ``V_m = V`` where ``|V| >= deadzone_v`` and 0 inside the deadzone ([1]).
    ``v_cmd`` must already be saturated to ``supply_v``. Returns ``(V_m, driven)``
    with ``driven`` 1.0 / 0.0 (float, so it multiplies on both back-ends).
    """
    driven = (abs(v_cmd) >= c.deadzone_v) * 1.0
    return v_cmd * driven, driven


def free_segment(
    c: PlantConstants,
    x0: Any,
    v0: Any,
    u_v: Any,
    h_s: Any,
    decay: Any,
    k1: Any = None,
    tau: Any = None,
) -> tuple[Any, Any, Any]:
    """Exact solution over ``h_s`` for a constant net voltage ``u_v``.

    ``u_v`` is the voltage left after gravity and friction (``K2 xdd + K1 xd = u``);
    ``decay = exp(-h_s / tau)``. ``k1`` and ``tau`` default to the plant's ``K1`` and
    ``K2 / K1`` (a current-limited motor has another velocity coefficient).
    Returns ``(x1, v1, integral of v^2 dt)``.
    """
    tau = c.tau_s if tau is None else tau
    v_inf = u_v / (c.k1_v_s_m if k1 is None else k1)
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


def turning_position(
    ops: Ops, c: PlantConstants, x0: Any, v0: Any, u_v: Any, h_s: Any, x1: Any
) -> Any:
    """Where the carriage turns round inside the interval, else ``x1``.

    The velocity is monotonic on a constant-input interval, so it changes sign at most
    once, at ``t* = tau ln(1 - v0 / v_inf)`` when ``v0`` and ``v_inf`` have opposite
    signs; there ``x* = x0 + tau v0 + v_inf t*``. The single-channel encoder needs it:
    it counts every sector edge crossed, in both legs.
    """
    v_inf = u_v / c.k1_v_s_m
    opposite = v0 * v_inf < 0.0
    safe_inf = ops.where(opposite, v_inf, -1.0)
    ratio = ops.where(opposite, 1.0 - v0 / safe_inf, 1.0)
    t_star = c.tau_s * ops.log(ratio)
    inside = opposite & (t_star < h_s)
    return ops.where(inside, x0 + c.tau_s * v0 + v_inf * t_star, x1)


def segment_energy(
    c: PlantConstants,
    v_m: Any,
    driven: Any,
    x0: Any,
    x1: Any,
    v0: Any,
    v1: Any,
    v2_int: Any,
    h_s: Any,
    friction_work_j: Any = 0.0,
) -> tuple[Any, Any, Any]:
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
    kbk = c.back_emf_v_s_m
    e_elec = v_m * (v_m * h_s - kbk * dx) * c.inv_resistance_s
    e_cu = (v_m * v_m * h_s - 2.0 * v_m * kbk * dx + kbk * kbk * v2_int) * c.inv_resistance_s
    load_work = (
        c.damping_n_s_m * v2_int + c.weight_n * dx * driven + 0.5 * c.mass_kg * (v1 * v1 - v0 * v0)
    )
    e_fric = (
        c.damping_n_s_m * v2_int
        + c.thread_loss * load_work
        - c.weight_n * dx * (1.0 - driven)
        + friction_work_j
    )
    return e_elec, e_cu, e_fric


def friction_substep(
    ops: Ops,
    c: PlantConstants,
    x0: Any,
    v0: Any,
    drive_v: Any,
    h_s: Any,
    decay: Any,
    friction_v: Any,
    k1: Any = None,
    tau: Any = None,
) -> tuple[Any, Any, Any, Any, Any]:
    """One substep with a state-dependent friction voltage held at its start value.

    ``drive_v`` is the armature voltage less gravity; ``friction_v(ops, speed,
    direction, x)`` returns the friction magnitude (V, >= 0) of the active effects.
    Moving, friction opposes the velocity; at rest it opposes the drive up to the
    breakaway level ``friction_v(0, sign(drive), x)`` (stiction: a drive below it
    leaves the carriage at rest). If the velocity reaches zero inside the substep the
    carriage sticks there (exact stop point; the next substep decides breakaway).
    The error is first order in ``h_s``; the convergence test halves ``h_s``.
    ``k1``, ``tau``: as in :func:`free_segment`.

    Returns ``(x1, v1, integral v^2 dt, friction work in J, moving)`` with ``moving``
    the direction of motion times the fraction of the substep spent moving (0 when the
    carriage stays stuck; the stop point is exact): the friction the substep really saw.
    """
    k1 = c.k1_v_s_m if k1 is None else k1
    tau = c.tau_s if tau is None else tau
    moving = v0 != 0.0
    direction = ops.where(moving, ops.sign(v0), ops.sign(drive_v))
    f_mag = friction_v(ops, abs(v0), direction, x0)
    f_v = ops.where(moving, direction * f_mag, ops.clip(drive_v, -f_mag, f_mag))
    u = drive_v - f_v
    x1, v1, v2_int = free_segment(c, x0, v0, u, h_s, decay, k1, tau)
    crossed = moving & (v1 * v0 <= 0.0)
    # Stop point: v(t*) = 0 with exp(-t*/tau) = v_inf / (v_inf - v0).
    v_inf = u / k1
    safe = ops.where(crossed, v_inf - v0, 1.0)
    # (Clipped: if v1 only underflowed to 0 with v_inf = 0 the stop is at the end.)
    decay_star = ops.where(crossed, ops.clip(v_inf / safe, 1e-300, 1.0), 0.5)
    t_star = -tau * ops.log(decay_star)
    xs, _, v2s = free_segment(c, x0, v0, u, t_star, decay_star, k1, tau)
    x1 = ops.where(crossed, xs, x1)
    v1 = ops.where(crossed, 0.0, v1)
    v2_int = ops.where(crossed, v2s, v2_int)
    work = f_v * c.torque_force_n_v * (x1 - x0)
    safe_h = ops.where(h_s > 0.0, h_s, 1.0)
    moving_frac = direction * ops.where(crossed, t_star / safe_h, (v1 != 0.0) * 1.0)
    return x1, v1, v2_int, work, moving_frac
