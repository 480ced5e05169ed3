"""Helpers shared by the test modules: analytic solutions and env factories.

Everything here is independent of the library's integrator: the analytic formulas
are written from the paper's state equation ``K2 xdd + K1 xd + K3 g = V``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from telesurg_env.params import AxisParams, paper_axis
from telesurg_env.streams import Streams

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


def driven_net_voltage(p: AxisParams, volts: float) -> float:
    """Net voltage of the paper's model after the deadzone and gravity (V)."""
    if abs(volts) < p.deadzone_v:
        return 0.0  # inside the deadzone: no drive and the self-locking screw holds
    return volts - p.gravity_v


def steady_speed(p: AxisParams, volts: float) -> float:
    """``(V - K3 g) / K1``: the steady speed for a constant voltage above the deadzone."""
    return driven_net_voltage(p, volts) / p.k1_v_s_m


def step_response(p: AxisParams, volts: float, t: float, v0: float = 0.0) -> tuple[float, float]:
    """Analytic position change and velocity ``t`` seconds after a constant ``volts``
    is applied to a carriage moving at ``v0``:
    ``x = v_inf t + (v0 - v_inf) tau (1 - exp(-t/tau))``."""
    tau = p.time_constant_s
    v_inf = driven_net_voltage(p, volts) / p.k1_v_s_m
    if t <= 0:
        return 0.0, v0
    decay = math.exp(-t / tau)
    return v_inf * t + (v0 - v_inf) * tau * (1.0 - decay), v_inf + (v0 - v_inf) * decay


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
