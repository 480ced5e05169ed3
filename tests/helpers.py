"""Helpers shared by the test modules: analytic solutions and env factories.

Everything here is independent of the library's integrator: the reference motion is
integrated numerically from the shaft's torque balance (the paper's model, with the
screw's back-driven coefficient where the load drives it).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from telesurg_env.effects import Effect
from telesurg_env.params import AxisParams, paper_axis
from telesurg_env.streams import Streams
from telesurg_ident.models import Fit, ModelSpec

ENV_ID = "TeleSurg/LeadScrew-v0"
ARM_ID = "TeleSurg/Arm4DOF-v0"

#: Encoder resolutions of [1], Table 1 (pitch / 4): x 0.375 mm, y and z 0.3125 mm.
RES_X_M = 0.375e-3
RES_YZ_M = 0.3125e-3

#: "Exact" agreement of the closed-form ZOH integration with the analytic solution:
#: round-off only. 1e-9 m is ~3e-6 of an encoder count (0.3125 mm).
EXACT_M = 1e-9


def make_env(**kwargs: Any) -> gym.Env:
    """The single-axis env with deterministic sensing unless overridden:
    ideal camera, quadrature encoder, step reference, a long time limit."""
    kw: dict[str, Any] = {
        "ir_camera": "ideal",
        "encoder": "quadrature",
        "reference": "step",
        "max_episode_steps": 100_000,
    }
    kw.update(kwargs)
    return gym.make(ENV_ID, **kw)


def fresh_rngs(seed: int = 0) -> dict[str, np.random.Generator]:
    """An episode's named random streams, as the envs draw them."""
    return Streams(np.random.default_rng(seed)).fresh()


def _acceleration(p: AxisParams, volts: float, v: float, gamma: float) -> float:
    """Carriage acceleration from the shaft's torque balance ``J_l a / K = tau_m -
    gamma (m a + m g + D v)``, with ``tau_m = K_a (V - K_b v / K) / R_a``."""
    k = p.pitch_constant_m_rad
    tau_m = p.torque_constant_n_m_a * (volts - p.back_emf_v_s_rad * v / k)
    tau_m /= p.armature_resistance_ohm
    m, g, d = p.carriage_mass_kg, p.gravity_m_s2, p.viscous_friction_n_s_m
    return (tau_m - gamma * (m * g + d * v)) / (p.screw_inertia_kg_m2 / k + gamma * m)


def _thread_force(p: AxisParams, volts: float, v: float, gamma: float) -> float:
    a = _acceleration(p, volts, v, gamma)
    return p.carriage_mass_kg * (a + p.gravity_m_s2) + p.viscous_friction_n_s_m * v


def _mode(p: AxisParams, volts: float, v: float, direction: float) -> float | None:
    """The screw's ``gamma`` for motion in ``direction``: raising (the motor does work on
    the load, ``F_w v > 0``) or back-driven; None if neither is consistent (locked)."""
    for gamma, sign in ((p.gamma_m, 1.0), (p.gamma_back_m, -1.0)):
        if sign * _thread_force(p, volts, v, gamma) * direction >= 0.0:
            if v != 0.0 or _acceleration(p, volts, 0.0, gamma) * direction > 0.0:
                return gamma
    return None


def screw_response(
    p: AxisParams, volts: float, t: float, v0: float = 0.0, *, until_stop: bool = False
) -> tuple[float, float]:
    """Position change and velocity ``t`` seconds after ``volts`` (after the deadzone:
    0 inside it) is applied to a carriage moving at ``v0``, integrated numerically
    (DOP853, rtol 1e-12) from the shaft's torque balance, with the screw's two modes
    switched where the thread force or the velocity crosses zero and the lock holding a
    carriage at rest that neither mode moves. Independent of the library's closed form.
    ``until_stop``: end where the velocity first reaches zero (a turn point)."""
    from scipy.integrate import solve_ivp

    volts = volts if abs(volts) >= p.deadzone_v else 0.0
    x, v, left = 0.0, v0, t
    forced: float | None = None
    for _ in range(50):
        if left <= 1e-15:
            break
        if forced is not None:
            direction, gamma = (1.0 if v > 0 else -1.0), forced
        elif v == 0.0:
            modes = [(g, s) for s in (1.0, -1.0) if (g := _mode(p, volts, 0.0, s)) is not None]
            if not modes:
                break  # locked for the rest
            gamma, direction = modes[0]
        else:
            direction = 1.0 if v > 0 else -1.0
            gamma = _mode(p, volts, v, direction)
            assert gamma is not None

        def rhs(_t: float, y: np.ndarray, gamma: float = gamma) -> list[float]:
            return [y[1], _acceleration(p, volts, y[1], gamma)]

        def stop(_t: float, y: np.ndarray) -> float:
            return y[1]

        def switch(_t: float, y: np.ndarray, gamma: float = gamma) -> float:
            return _thread_force(p, volts, y[1], gamma)

        stop.terminal = switch.terminal = True  # type: ignore[attr-defined]
        stop.direction = -direction  # type: ignore[attr-defined]  # back towards 0
        # Leaving the mode: F_w d falls through 0 raising, rises through 0 back-driven.
        raising = gamma == p.gamma_m
        switch.direction = -direction if raising else direction  # type: ignore[attr-defined]
        events = [stop, switch]
        sol = solve_ivp(
            rhs, (0.0, left), [x, v], method="DOP853", rtol=1e-12, atol=1e-15, events=events
        )
        x, v = float(sol.y[0, -1]), float(sol.y[1, -1])
        left -= float(sol.t[-1])
        forced = None
        if sol.status == 1 and sol.t_events[0].size:
            v = 0.0
            if until_stop:
                break
        elif sol.status == 1:
            # The thread force crossed zero: the other mode from here.
            forced = p.gamma_back_m if gamma == p.gamma_m else p.gamma_m
    return x, v


def steady_speed(p: AxisParams, volts: float) -> float:
    """``(V - K3 g) / K1``: the steady speed raising (or on a level axis) for a
    constant voltage above the deadzone."""
    return (volts - p.gravity_v) / p.k1_v_s_m


def step_response(p: AxisParams, volts: float, t: float, v0: float = 0.0) -> tuple[float, float]:
    """Position change and velocity ``t`` seconds after a constant ``volts``: see
    :func:`screw_response`."""
    return screw_response(p, volts, t, v0)


def quantise(x_m: float, res_m: float) -> float:
    """Position rounded to the nearest encoder count (edges at half counts)."""
    return math.floor(x_m / res_m + 0.5) * res_m


def z_axis() -> AxisParams:
    """The paper's z axis."""
    return paper_axis("z")


def energy_residual(
    p: AxisParams, infos: list[dict[str, Any]], x0: float = 0.0, v0: float = 0.0
) -> tuple[float, float]:
    """Energy balance over ``infos``: returns ``(residual, scale)`` where

    ``residual = sum(E_el) - [sum(E_cu) + sum(E_fr) + d(m_eq v^2 / 2) + m g dx]``

    and ``scale`` is the sum of the magnitudes of the terms (for a relative check).
    """
    if not infos:
        return 0.0, 1.0
    e_el = sum(float(i["energy_j"]) for i in infos)
    e_cu = sum(float(i["copper_loss_j"]) for i in infos)
    e_fr = sum(float(i["friction_loss_j"]) for i in infos)
    x1 = float(infos[-1]["true_position_m"])
    v1 = float(infos[-1]["true_velocity_m_s"])
    d_ke = 0.5 * p.equivalent_mass_kg * (v1 * v1 - v0 * v0)
    d_pe = p.carriage_mass_kg * p.gravity_m_s2 * (x1 - x0)
    scale = (
        sum(abs(float(i["energy_j"])) for i in infos)
        + abs(e_cu)
        + abs(e_fr)
        + abs(d_ke)
        + abs(d_pe)
    )
    return e_el - (e_cu + e_fr + d_ke + d_pe), max(scale, 1e-300)


#: Friction amplitudes of the regression, by effect: (regression key, plug-in field).
AMPLITUDES = {
    "coulomb_friction": [("level", "level_v")],
    "stribeck_friction": [("running", "running_v"), ("breakaway_excess", "breakaway_excess_v")],
    "asymmetric_friction": [("positive", "positive_v"), ("negative", "negative_v")],
    "position_dependent_friction": [("extra", "extra_v")],
}
NONLINEAR = {
    "stribeck_friction": ["stribeck_velocity_m_s"],
    "transport_delay": ["delay_s"],
    "position_dependent_friction": ["center_m", "width_m"],
    "current_limit": ["limit_a"],
}


def true_fit(effect: Effect | None) -> Fit:
    """The fitted-model object of the paper's z axis with ``effect``, at its true
    parameters (what a perfect fit would return)."""
    p = paper_axis("z")
    k1 = p.k1_v_s_m
    spec = ModelSpec("paper", () if effect is None else (effect.name,))
    theta = {"tau_s": p.time_constant_s, "deadzone_v": p.deadzone_v}
    beta = {"inv_k1": 1.0 / k1, "gravity_over_k1": -p.gravity_v / k1}
    if effect is not None:
        for key, fld in AMPLITUDES.get(effect.name, []):
            beta[key] = -getattr(effect, fld) / k1
        for fld in NONLINEAR.get(effect.name, []):
            theta[fld] = getattr(effect, fld)
    return Fit(spec, theta, beta, dict.fromkeys(beta, 0.0), 0.0, 1, len(beta), list(beta))
