"""A second, independent implementation of one axis in closed loop: judge data only.

The identification must hold on recordings that do not come from the code it is tested
with. This module writes the paper's axis again from its state equation ([1], System
Modeling: ``K2 xdd + K1 xd + K3 g = V_m`` behind the static-friction deadzone, with
the screw's back-driven coefficients where the load drives it), on purpose with none
of :mod:`telesurg_env.plant`'s choices:

* a fixed-step semi-implicit Euler integrator (0.1 ms steps, the damping implicit),
  not the exact zero-order-hold solution with exact stop points;
* Karnopp's stick law (a velocity band of 0.1 mm/s inside which the carriage sticks
  while the drive is below the breakaway) or a smooth ``tanh(v / 1 mm/s)`` Coulomb law,
  not the simulator's stop-and-breakaway rule;
* a dead time rounded to whole integration steps, a current limit applied to the
  terminal voltage per step, its own encoder quantisation and single-channel counting;
* its own PI: forward-Euler integrator clamped at the supply, no power-save rule;
* optionally (``screw="paper"``) the paper's equation in both directions, as a reader
  who implements [1]'s model literally would: the raising coefficients whether the
  motor or the load drives the screw, the weight ``K3 g`` pulling down always, and no
  thread lock while moving (coasting down inside the deadzone, the carriage creeps at
  ``K3 g / K1``); at rest the deadzone's static friction holds it.

Nothing in the project simulates with it: :mod:`telesurg_ident.generator` uses it to
make recordings for the benchmark and the tests, beside those of the project's own
simulator, and the results are reported per implementation. (Effects are read by their
parameters only; their physics here is written out independently.)

References
----------
.. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012.
"""

from __future__ import annotations

import math

import numpy as np

from telesurg_env.effects import (
    AsymmetricFriction,
    CoulombFriction,
    CurrentLimit,
    Effect,
    EncoderDirectionError,
    PositionDependentFriction,
    StribeckFriction,
    TransportDelay,
)
from telesurg_env.params import AxisParams
from telesurg_env.sensors import encoder_count

__all__ = ["FRICTION_LAWS", "SCREWS", "closed_loop_independent"]

#: The friction laws the independent plant offers for the data.
FRICTION_LAWS = ("hard", "smooth")
#: How the screw's thread relates motor and load: the power-screw relation both ways
#: (the motor raises with ``gamma``, the load back-drives with ``gamma_b``, the thread
#: locks when neither holds), or [1]'s raising equation in both directions.
SCREWS = ("back_driven", "paper")
#: Karnopp's stick band (m/s) and the tanh law's velocity scale (m/s).
STICK_BAND_M_S = 1e-4
SMOOTH_SCALE_M_S = 1e-3


def _friction(effects: list[Effect], speed: float, direction: float, x: float) -> float:
    f = 0.0
    for e in effects:
        if isinstance(e, CoulombFriction):
            f += e.level_v
        elif isinstance(e, StribeckFriction):
            f += e.running_v + e.breakaway_excess_v * math.exp(
                -((speed / e.stribeck_velocity_m_s) ** 2)
            )
        elif isinstance(e, AsymmetricFriction):
            f += e.positive_v if direction > 0 else e.negative_v
        elif isinstance(e, PositionDependentFriction):
            if abs(x - e.center_m) <= 0.5 * e.width_m:
                f += e.extra_v
    return f


class _Screw:
    """The lead screw's thread in both directions of power flow, written from the
    force on the carriage: the motor raises the load with ``gamma`` (paper's
    coefficients), the load back-drives the screw with ``gamma_b`` (the power-screw
    lowering relation); which holds is checked after the step from the thread force
    ``F_w = m a + m g + D v`` it implies, and when neither does, the thread locks.
    With ``relation="paper"`` the raising equation holds both ways (no check, no lock)."""

    def __init__(self, p: AxisParams, h: float, relation: str = "back_driven") -> None:
        self.h = h
        self.paper = relation == "paper"
        self.m, self.d, self.g = p.carriage_mass_kg, p.viscous_friction_n_s_m, p.gravity_m_s2
        self.raise_ = (p.k1_v_s_m, p.k2_v_s2_m, p.gravity_v)
        self.lower = (p.k1_back_v_s_m, p.k2_back_v_s2_m, p.gravity_back_v)
        self.g_raise = p.gravity_v
        self.g_lower = p.gravity_v if self.paper else p.gravity_back_v

    def _try(self, v: float, vm: float, f: float, k: tuple[float, float, float]) -> float:
        k1, k2, g = k
        return (v + self.h * (vm - g - f) / k2) / (1.0 + self.h * k1 / k2)

    def _thread_power(self, v: float, v_new: float) -> float:
        a = (v_new - v) / self.h
        return (self.m * a + self.m * self.g + self.d * v_new) * v_new

    def step(self, v: float, vm: float, f: float) -> float:
        """The velocity after one step at terminal voltage ``vm``, friction ``f`` (V)."""
        v_new = self._try(v, vm, f, self.raise_)
        if self.paper or self._thread_power(v, v_new) >= 0.0:
            return v_new
        v_new = self._try(v, vm, f, self.lower)
        if self._thread_power(v, v_new) <= 0.0:
            return v_new
        return 0.0


def closed_loop_independent(
    params: AxisParams,
    effects: list[Effect],
    ref: np.ndarray,
    dt: float,
    *,
    kp_v_m: float,
    ki_v_m_s: float,
    resolution_m: float,
    friction_law: str = "hard",
    screw: str = "back_driven",
    inner_s: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the axis under a PI on its encoder, tracking ``ref`` (one sample per control
    period ``dt``). Returns ``(u, x)``: the controller's output (V) and the encoder
    reading (m) at each sample time, the carriage starting at rest at 0.

    Parameters
    ----------
    params : AxisParams
        The plant (K1, K2, K3g, deadzone, supply, motor constants, travel).
    effects : list of Effect
        Hidden effects, read by their parameters (see the module's description).
    resolution_m : float
        Encoder count (m).
    friction_law : {"hard", "smooth"}
        Karnopp stick or tanh-regularised Coulomb.
    screw : {"back_driven", "paper"}
        The thread's relation (:data:`SCREWS`): the power-screw relation both ways, or
        [1]'s raising equation in both directions.
    """
    if friction_law not in FRICTION_LAWS:
        raise ValueError(f"friction_law must be one of {FRICTION_LAWS}, got {friction_law!r}")
    if screw not in SCREWS:
        raise ValueError(f"screw must be one of {SCREWS}, got {screw!r}")
    dz, supply = params.deadzone_v, params.supply_v
    r_a = params.armature_resistance_ohm
    kb = params.back_emf_v_s_rad / params.pitch_constant_m_rad
    lo, hi = params.travel_min_m, params.travel_max_m
    limits = [e.limit_a for e in effects if isinstance(e, CurrentLimit)]
    span = r_a * min(limits) if limits else math.inf
    delay = sum(e.delay_s for e in effects if isinstance(e, TransportDelay))
    single = any(isinstance(e, EncoderDirectionError) for e in effects)
    fr = [e for e in effects if not isinstance(e, (CurrentLimit, TransportDelay))]
    n_inner = max(1, int(round(dt / inner_s)))
    h = dt / n_inner
    thread = _Screw(params, h, screw)
    lag = int(round(delay / h))
    buf = [0.0] * (lag + 1)  # the command the armature sees, lag steps late
    head = 0
    n = ref.size - 1
    u = np.zeros(n + 1)
    xs = np.zeros(n + 1)
    x = v = 0.0
    count = 0
    cmd_dir = 1.0
    integral = 0.0
    i_lim = supply / ki_v_m_s if ki_v_m_s > 0 else 0.0
    smooth = friction_law == "smooth"
    for k in range(n):
        enc = count * resolution_m
        xs[k] = enc
        e = float(ref[k]) - enc
        integral = min(max(integral + e * dt, -i_lim), i_lim)
        uk = min(max(kp_v_m * e + ki_v_m_s * integral, -supply), supply)
        u[k] = uk
        for _ in range(n_inner):
            buf[head] = uk
            head = (head + 1) % len(buf)
            volts = buf[head]  # written lag steps ago
            driven = abs(volts) >= dz
            vm = volts if driven else 0.0
            over = vm - kb * v
            if abs(over) > span:
                vm = kb * v + math.copysign(span, over)
            if volts != 0.0:
                cmd_dir = 1.0 if volts > 0 else -1.0
            if (
                thread.paper
                and not driven
                and abs(v) < (SMOOTH_SCALE_M_S if smooth else STICK_BAND_M_S)
            ):
                # At rest, undriven, the deadzone's static friction holds the weight (the
                # smooth law's rest is its velocity scale: under tanh friction alone a
                # carriage coasting down would settle at a creep, not stop).
                v_new = 0.0
            elif smooth:
                d = 1.0 if v >= 0 else -1.0
                f = _friction(fr, abs(v), d, x) * math.tanh(v / SMOOTH_SCALE_M_S)
                v_new = thread.step(v, vm, f)
            elif abs(v) < STICK_BAND_M_S:
                # Breakaway: raising against K3 g, lowering against the thread's lock
                # (with the paper's screw, lowering with the weight: g_lower is K3 g).
                up, down = vm - thread.g_raise, vm - thread.g_lower
                d = 1.0 if up > 0 else (-1.0 if down < 0 else 0.0)
                f0 = _friction(fr, 0.0, d, x) if d != 0.0 else 0.0
                if d == 0.0 or (up if d > 0 else down) * d <= f0:
                    v_new = 0.0
                else:
                    v_new = thread.step(v, vm, d * f0)
            else:
                d = 1.0 if v > 0 else -1.0
                f = _friction(fr, abs(v), d, x)
                v_new = thread.step(v, vm, d * f)
                if fr and v_new * v < 0.0:
                    v_new = 0.0  # friction alone does not reverse the carriage
            x_new = x + h * v_new
            if x_new < lo or x_new > hi:
                x_new, v_new = min(max(x_new, lo), hi), 0.0
            if single:
                edges = encoder_count(x_new, resolution_m) - encoder_count(x, resolution_m)
                count += int(cmd_dir * abs(edges))
            else:
                count = int(encoder_count(x_new, resolution_m))
            x, v = x_new, v_new
    xs[n] = count * resolution_m
    u[n] = u[n - 1]
    return u, xs
