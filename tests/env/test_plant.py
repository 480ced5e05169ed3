"""Open-loop physics of one lead-screw axis against the paper's state equation.

``K2 xdd + K1 xd + K3 g = V_m`` with a zero-order hold has the closed-form solution
used in :mod:`helpers`; the library integrates it exactly, so the comparisons are to
round-off (``EXACT_M`` = 1e-9 m, ~3e-6 of an encoder count).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from helpers import (
    EXACT_M,
    RES_YZ_M,
    energy_residual,
    fresh_rngs,
    make_env,
    quantise,
    steady_speed,
    step_response,
)

from telesurg_env.channels import LinkParams
from telesurg_env.effects import CoulombFriction, CurrentLimit, StribeckFriction
from telesurg_env.params import paper_axis
from telesurg_env.simulator import AxisSimulator, BatchedAxisSimulator, StepResult


def run_constant(env: Any, action: float, n: int) -> list[dict[str, Any]]:
    infos = []
    for _ in range(n):
        _, _, term, _, info = env.step(np.array([action], dtype=np.float64))
        assert not term
        infos.append(info)
    return infos


# ------------------------------------------------------------------- steady state
@pytest.mark.parametrize(
    ("axis", "action"),
    [("z", 1.0), ("z", -1.0), ("x", 1.0), ("x", -1.0), ("y", 1.0), ("y", -0.8)],
)
def test_steady_speed_is_v_minus_k3g_over_k1(axis: str, action: float) -> None:
    p = paper_axis(axis)
    env = make_env(axis=axis)
    env.reset(seed=0)
    dt = env.unwrapped.dt
    n = math.ceil(20 * p.time_constant_s / dt)  # 20 time constants
    info = run_constant(env, action, n)[-1]
    volts = action * p.supply_v
    expected = (volts - p.k3_v_s2_m * p.gravity_m_s2) / p.k1_v_s_m
    assert info["true_velocity_m_s"] == pytest.approx(expected, abs=1e-6)
    # z: up is slower than down by 2 K3 g / K1; x, y: symmetric.
    if axis == "z":
        assert abs(expected) == pytest.approx(
            p.supply_v / p.k1_v_s_m - math.copysign(p.gravity_v, action) / p.k1_v_s_m, rel=1e-12
        )


def test_z_top_speed_reached_in_simulation_is_the_papers() -> None:
    env = make_env(axis="z")
    env.reset(seed=0)
    info = run_constant(env, 1.0, 10)[-1]
    assert info["true_velocity_m_s"] == pytest.approx(0.262, rel=2e-3)


# ------------------------------------------------------------------ step response
@pytest.mark.parametrize(
    ("axis", "action", "dt"),
    [("z", 1.0, 0.01), ("z", -0.6, 0.01), ("x", 0.5, 0.01), ("y", -1.0, 0.01), ("z", 1.0, 0.001)],
)
def test_step_response_matches_analytic_at_every_instant(
    axis: str, action: float, dt: float
) -> None:
    p = paper_axis(axis)
    env = make_env(axis=axis, dt=dt)
    env.reset(seed=0)
    assert env.unwrapped.dt == dt
    volts = action * p.supply_v
    n = round(0.3 / dt)
    for k, info in enumerate(run_constant(env, action, n), start=1):
        x_a, v_a = step_response(p, volts, k * dt)
        assert info["true_position_m"] == pytest.approx(x_a, abs=EXACT_M)
        assert info["true_velocity_m_s"] == pytest.approx(v_a, abs=EXACT_M / dt)


def test_dt_one_millisecond_is_supported() -> None:
    env = make_env(dt=0.001)
    env.reset(seed=0)
    assert env.unwrapped.dt == 0.001
    _, _, _, _, info = env.step(np.array([1.0]))
    assert info["time_s"] == pytest.approx(0.001, rel=1e-12)
    assert info["true_position_m"] == pytest.approx(
        step_response(paper_axis("z"), 13.8, 0.001)[0], abs=EXACT_M
    )


def test_piecewise_voltage_sequence_matches_chained_analytic_solution(
    rng: np.random.Generator,
) -> None:
    """Random actions above the deadzone: each period starts from the previous state."""
    p = paper_axis("x")
    env = make_env(axis="x")
    env.reset(seed=0)
    dt = env.unwrapped.dt
    x, v = 0.0, 0.0
    for _ in range(60):
        a = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 1.0))
        _, _, _, _, info = env.step(np.array([a]))
        dx, v = step_response(p, a * p.supply_v, dt, v0=v)
        x += dx
        assert info["true_position_m"] == pytest.approx(x, abs=EXACT_M)
        assert info["true_velocity_m_s"] == pytest.approx(v, abs=EXACT_M / dt)


# ------------------------------------------------------------------------ deadzone
@pytest.mark.parametrize(
    ("axis", "volts"),
    [("z", 4.99), ("z", -4.99), ("x", 2.99), ("x", -2.99), ("y", 3.39), ("y", -3.39)],
)
def test_voltage_just_inside_deadzone_leaves_carriage_exactly_at_rest(
    axis: str, volts: float
) -> None:
    p = paper_axis(axis)
    env = make_env(axis=axis)
    env.reset(seed=0)
    infos = run_constant(env, volts / p.supply_v, 50)
    assert all(i["true_position_m"] == 0.0 for i in infos)
    assert all(i["true_velocity_m_s"] == 0.0 for i in infos)


@pytest.mark.parametrize(("axis", "volts"), [("z", 5.01), ("z", -5.01), ("x", 3.01), ("y", -3.41)])
def test_voltage_just_above_deadzone_moves_like_the_undeadzoned_model(
    axis: str, volts: float
) -> None:
    """Above the deadzone the full voltage acts (not ``V - deadzone``)."""
    p = paper_axis(axis)
    env = make_env(axis=axis)
    env.reset(seed=0)
    info = run_constant(env, volts / p.supply_v, 10)[-1]
    x_a, _ = step_response(p, volts, 10 * env.unwrapped.dt)
    assert math.copysign(1.0, info["true_position_m"]) == math.copysign(1.0, volts)
    assert abs(info["true_position_m"]) > 10 * RES_YZ_M
    assert info["true_position_m"] == pytest.approx(x_a, abs=EXACT_M)


def test_gravity_cannot_back_drive_z_at_zero_volts() -> None:
    env = make_env(axis="z")
    env.reset(seed=0)
    infos = run_constant(env, 0.0, 200)
    assert max(abs(i["true_position_m"]) for i in infos) == 0.0


@pytest.mark.parametrize("action", [1.0, -1.0])
def test_zero_volts_brakes_a_moving_carriage_by_back_emf(action: float) -> None:
    """Inside the deadzone the terminals are at 0 V: back-EMF braking, with the weight
    (up: opposing; down: the load back-drives the screw, whose lock resists). The
    carriage follows the reference integration through the modes to its stop, and then
    stays: the lock holds it."""
    p = paper_axis("z")
    env = make_env(axis="z")
    env.reset(seed=0)
    last = run_constant(env, action, 10)[-1]
    x0, v0 = last["true_position_m"], last["true_velocity_m_s"]
    dt = env.unwrapped.dt
    for k, info in enumerate(run_constant(env, 0.0, 40), start=1):
        coast, v = step_response(p, 0.0, k * dt, v0=v0)
        assert info["true_position_m"] == pytest.approx(x0 + coast, abs=EXACT_M)
        assert info["true_velocity_m_s"] == pytest.approx(v, abs=EXACT_M / dt)
    assert info["true_velocity_m_s"] == 0.0
    # Shorter than the paper's linear model's tau v0 both ways: going up the weight
    # brakes too, going down the thread's friction on the weight does.
    assert abs(info["true_position_m"] - x0) < p.time_constant_s * abs(v0)


# ---------------------------------------------------------------------- end stops
@pytest.mark.parametrize("action", [1.0, -1.0])
def test_end_stop_terminates_and_clamps(action: float) -> None:
    p = paper_axis("z")
    env = make_env(axis="z")
    env.reset(seed=0)
    dt = env.unwrapped.dt
    volts = action * p.supply_v
    # Analytic hitting time of the stop (x reaches +-0.2 m).
    target = p.travel_max_m if action > 0 else p.travel_min_m
    lo, hi = 0.0, 5.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if abs(step_response(p, volts, mid)[0]) < abs(target):
            lo = mid
        else:
            hi = mid
    k_hit = math.ceil(hi / dt)
    for k in range(1, k_hit + 1):
        _, _, term, trunc, info = env.step(np.array([action]))
        assert not trunc
        if k < k_hit:
            assert not term
            assert p.travel_min_m < info["true_position_m"] < p.travel_max_m
    assert term
    assert info["true_position_m"] == target
    assert info["true_velocity_m_s"] == 0.0
    # Pushing on keeps it clamped at the stop.
    _, _, term, _, info = env.step(np.array([action]))
    assert term and info["true_position_m"] == target


def test_single_channel_encoder_stops_counting_at_the_end_stop() -> None:
    """The carriage stops dead at the stop inside the period of impact, so the single-
    channel encoder counts the travel up to the stop and no further (it counted the
    unclipped path: +7 counts, 2.19 mm, driving z at 13.8 V from 0.19 m)."""
    p = paper_axis("z")
    res = p.encoder_resolution_m
    sim = AxisSimulator(p, dt=0.01, encoder="single_channel")
    sim.reset(50, fresh_rngs(0), x0_m=0.19)
    for _ in range(20):
        out = sim.advance(p.supply_v)
        if out.hit_stop:
            break
    assert out.hit_stop and out.x == p.travel_max_m and out.v == 0.0
    assert abs(sim.count * res - quantise(p.travel_max_m, res)) <= res * (1 + 1e-9)


@pytest.mark.parametrize("action", [1.0, -1.0])
def test_energy_balance_through_an_impact(action: float) -> None:
    """The impact destroys the kinetic energy (booked as a loss) and the stalled motor
    then draws its stall current: the books close over the period of impact, and the
    current and the power agree (V I against the period's mean power)."""
    p = paper_axis("z")
    env = make_env(axis="z")
    env.reset(seed=0)
    x0 = 0.0
    infos = []
    for _ in range(300):
        _, _, term, _, info = env.step(np.array([action]))
        infos.append(info)
        if term:
            break
    assert term
    last = infos[-1]
    assert last["true_position_m"] == (p.travel_max_m if action > 0 else p.travel_min_m)
    resid, scale = energy_residual(p, infos, x0=x0)
    assert abs(resid) <= 1e-9 * scale
    # At the stop, stalled: I = V / R_a at the period's end.
    assert last["current_a"] == pytest.approx(
        action * p.supply_v / p.armature_resistance_ohm, rel=1e-12
    )


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_a_reversal_after_a_long_brake_starts_like_one_from_rest(axis: str) -> None:
    """Ten periods at 0 V leave the carriage at ~1e-14 m/s; its stop is then due within
    femtoseconds, and must still be taken: the reversed drive's first period equals the
    same drive from rest (a new user found it integrated in the back-driven mode of the
    old direction, with -0.14 J of friction loss on x)."""
    env = make_env(axis=axis)
    env.reset(seed=0)
    run_constant(env, 1.0, 10)
    braked = run_constant(env, 0.0, 10)
    x0 = braked[-1]["true_position_m"]
    after = run_constant(env, -1.0, 1)[-1]
    fresh = make_env(axis=axis)
    fresh.reset(seed=0)
    ref = run_constant(fresh, -1.0, 1)[-1]
    assert after["true_position_m"] - x0 == pytest.approx(ref["true_position_m"], abs=EXACT_M)
    assert after["friction_loss_j"] == pytest.approx(ref["friction_loss_j"], rel=1e-9)
    assert min(i["friction_loss_j"] for i in braked) >= 0.0


@pytest.mark.parametrize("axis", ["x", "z"])
@pytest.mark.parametrize(
    "effects", [[], ["coulomb_friction"], [{"name": "current_limit", "limit_a": 8.0}]]
)
def test_friction_loss_is_never_negative(axis: str, effects: list[Any]) -> None:
    """A self-locking screw dissipates in both directions of power flow: with the back-
    driven efficiency where the load drives the screw, the friction loss of every period
    is >= 0 (with the raising gamma both ways it went down to -118 mJ in 126 of 400
    random periods on x)."""
    env = make_env(axis=axis, effects=effects)
    env.reset(seed=0)
    rng = np.random.default_rng(7)
    losses = []
    for _ in range(400):
        a = rng.choice([-1.0, -0.5, -0.3, 0.0, 0.3, 0.5, 1.0])
        _, _, term, _, info = env.step(np.array([a]))
        losses.append(info["friction_loss_j"])
        if term:
            env.reset(seed=1)
    assert min(losses) >= -1e-12
    assert max(losses) > 0.0


# ---------------------------------------------------------------- substep accuracy
def p_controlled_step(
    substep_s: float, effects: list[Any], gain_v_per_m: float = 400.0
) -> np.ndarray:
    """True positions of a 2 s, 50 mm step under ``V = gain * (ref - encoder)``."""
    env = make_env(effects=effects, substep_s=substep_s)
    obs, _ = env.reset(seed=0)
    xs = []
    for _ in range(200):
        a = gain_v_per_m * float(obs[2]) * 1e-3 / 13.8
        obs, _, term, _, info = env.step(np.array([a]))
        assert not term
        xs.append(info["true_position_m"])
    return np.array(xs)


def pi_controlled_step(substep_s: float, effects: list[Any]) -> np.ndarray:
    """True positions of a 5 s, 50 mm step under the paper's PI (Kp 55 V/m, Ki 150
    V/(m s), integrator clamped at the supply), written out here on the encoder error."""
    env = make_env(effects=effects, substep_s=substep_s)
    obs, _ = env.reset(seed=0)
    dt, integral, xs = env.unwrapped.dt, 0.0, []
    for _ in range(500):
        e = float(obs[2]) * 1e-3
        integral = min(max(integral + e * dt, -13.8 / 150.0), 13.8 / 150.0)
        u = min(max(55.0 * e + 150.0 * integral, -13.8), 13.8)
        obs, _, term, _, info = env.step(np.array([u / 13.8]))
        assert not term
        xs.append(info["true_position_m"])
    return np.array(xs)


def test_closed_loop_stick_slip_converges_in_the_substep() -> None:
    """Under the paper's PI with Stribeck friction the carriage creeps in stick-slip.
    The friction is held at each substep's mid speed (a predictor step), so halving the
    substep moves the whole trajectory by far under a count (0.03, 0.007, 0.001 counts:
    second order); held at the start speed it moved by 1.7-2.3 counts per halving."""
    xs = [pi_controlled_step(h, ["stribeck_friction"]) for h in (2.5e-4, 1.25e-4, 6.25e-5)]
    d1 = np.max(np.abs(xs[0] - xs[1])) / RES_YZ_M
    d2 = np.max(np.abs(xs[1] - xs[2])) / RES_YZ_M
    assert d1 < 0.1 and d2 < 0.02
    assert d2 < d1 / 3  # faster than first order
    assert abs(xs[2][-1] - 0.05) < 1e-3  # it did reach the step


@pytest.mark.parametrize(
    "effects",
    [["coulomb_friction"], ["stribeck_friction"], [{"name": "coulomb_friction", "level_v": 2.5}]],
)
def test_halving_the_substep_changes_the_response_far_below_a_count(effects: list[Any]) -> None:
    a = p_controlled_step(2.5e-4, effects)
    b = p_controlled_step(1.25e-4, effects)
    assert np.max(np.abs(a)) > 100 * RES_YZ_M  # the controller really moved it
    assert np.max(np.abs(a - b)) < 0.05 * RES_YZ_M


def test_current_limit_substeps_converge_far_below_a_count() -> None:
    """The current limit is integrated exactly in its constant-current mode within each
    substep (the mode is decided at the substep's start): halving the substep moves the
    response far below a count, and the change shrinks at least at first order."""
    eff: list[Any] = ["coulomb_friction", "current_limit"]
    a = p_controlled_step(2.5e-4, eff)
    b = p_controlled_step(1.25e-4, eff)
    c = p_controlled_step(6.25e-5, eff)
    d1, d2 = np.max(np.abs(a - b)), np.max(np.abs(b - c))
    assert d1 < 0.05 * RES_YZ_M
    assert d1 / d2 > 1.6


def test_current_limit_halving_the_substep_changes_response_below_a_count() -> None:
    eff: list[Any] = ["coulomb_friction", "current_limit"]
    a = p_controlled_step(2.5e-4, eff)
    b = p_controlled_step(1.25e-4, eff)
    assert np.max(np.abs(a - b)) < 0.05 * RES_YZ_M


def test_current_limit_acceleration_matches_constant_current_solution() -> None:
    """From rest at full voltage with an 8 A limit, the driver holds I = 8 A:
    ``K2 xdd + (K1 - K_b/K) xd = R I - K3 g``, a first-order lag of its own (the screw
    raising throughout). While the limit holds, each substep is that equation's exact
    solution, so the substep does not matter and the error is round-off (with the
    ``v_inf t + ...`` form, whose ``v_inf = R I / (K1 - K_b/K)`` is 50 times the speed
    reached, it was a first-order 1e-6 of a count)."""
    p = paper_axis("z")
    lim = 8.0
    kbk = p.back_emf_v_s_rad / p.pitch_constant_m_rad
    k1p = p.k1_v_s_m - kbk
    tau_p = p.k2_v_s2_m / k1p
    v_inf = (p.armature_resistance_ohm * lim - p.gravity_v) / k1p
    errs = []
    for sub in (2.5e-4, 1.25e-4):
        sim = AxisSimulator(p, dt=0.001, effects=[CurrentLimit(limit_a=lim)], substep_s=sub)
        sim.reset(50, fresh_rngs())
        err = 0.0
        for k in range(1, 16):  # the limit stays active for > 15 ms
            x, _, _, _, _, _, current, _ = sim.advance(p.supply_v)
            t = k * 0.001
            x_a = v_inf * t - v_inf * tau_p * (1.0 - math.exp(-t / tau_p))
            err = max(err, abs(x - x_a))
            # End-of-period current: the held voltage lets it sag by
            # (K_b/K) a h_s / R_a (~0.5 A at h_s = 0.25 ms), never above the limit.
            assert lim * 0.9 < current <= lim * (1 + 1e-12)
        errs.append(err)
    assert max(errs) < 1e-12


# ------------------------------------------------------------------ energy balance
def random_rollout(
    env: Any, rng: np.random.Generator, n: int, low: float = -1.0, high: float = 1.0
) -> list[dict[str, Any]]:
    infos = []
    for _ in range(n):
        _, _, term, _, info = env.step(np.array([rng.uniform(low, high)]))
        if term:
            break
        infos.append(info)
    return infos


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_energy_balance_nominal(axis: str, rng: np.random.Generator) -> None:
    p = paper_axis(axis)
    env = make_env(axis=axis)
    env.reset(seed=0)
    infos = random_rollout(env, rng, 300)
    assert len(infos) == 300  # no end stop hit
    resid, scale = energy_residual(p, infos)
    assert abs(resid) <= 1e-9 * scale
    # The terms are not trivially zero.
    assert sum(i["copper_loss_j"] for i in infos) > 1.0
    assert sum(i["friction_loss_j"] for i in infos) > 0.1


EFFECT_SETS: list[list[Any]] = [
    ["coulomb_friction"],
    ["stribeck_friction"],
    [{"name": "current_limit", "limit_a": 12.0}],
    [
        {"name": "coulomb_friction", "level_v": 0.5},
        {"name": "stribeck_friction", "running_v": 0.3, "breakaway_excess_v": 1.0},
        {"name": "current_limit", "limit_a": 12.0},
    ],
    ["asymmetric_friction", "position_dependent_friction", "transport_delay"],
]


@pytest.mark.parametrize("effects", EFFECT_SETS)
def test_energy_balance_with_effects(effects: list[Any], rng: np.random.Generator) -> None:
    """Each substep is exact for its held friction and voltage, so the books close to
    round-off here too; the stated tolerance (1e-8 relative) leaves room for the
    longer sums of the substeps."""
    p = paper_axis("z")
    env = make_env(axis="z", effects=effects)
    env.reset(seed=0)
    infos = random_rollout(env, rng, 300)
    assert len(infos) == 300
    resid, scale = energy_residual(p, infos)
    assert abs(resid) <= 1e-8 * scale
    assert (
        abs(infos[-1]["true_position_m"]) + max(abs(i["true_position_m"]) for i in infos)
        > 10 * RES_YZ_M
    )  # it moved


def test_energy_balance_with_links_and_jitter(rng: np.random.Generator) -> None:
    p = paper_axis("z")
    env = make_env(
        effects=["coulomb_friction"],
        actuation_latency_s=0.013,
        loop_jitter_s=0.01,
        loop_loss_prob=0.2,
    )
    env.reset(seed=3)
    infos = random_rollout(env, rng, 300)
    resid, scale = energy_residual(p, infos)
    assert abs(resid) <= 1e-8 * scale


def test_electrical_energy_equals_v_times_current_for_constant_drive() -> None:
    """At constant speed ``E = V I dt`` and ``copper = R I^2 dt``."""
    p = paper_axis("x")
    env = make_env(axis="x")
    env.reset(seed=0)
    info = run_constant(env, 1.0, 20)[-1]
    i_a = info["current_a"]
    v = info["true_velocity_m_s"]
    assert i_a == pytest.approx(
        (p.supply_v - p.back_emf_v_s_rad / p.pitch_constant_m_rad * v) / p.armature_resistance_ohm,
        rel=1e-12,
    )
    dt = env.unwrapped.dt
    assert info["energy_j"] == pytest.approx(p.supply_v * i_a * dt, rel=1e-8)
    assert info["copper_loss_j"] == pytest.approx(p.armature_resistance_ohm * i_a**2 * dt, rel=1e-8)
    assert info["power_w"] == pytest.approx(info["energy_j"] / dt, rel=1e-12)


# ---------------------------------------------------------- scalar vs array backend
def _drive_pair(
    params_list: list[Any], sim_kwargs: dict[str, Any], n: int, rng: np.random.Generator
) -> tuple[list[AxisSimulator], BatchedAxisSimulator, list[tuple[np.ndarray, np.ndarray]]]:
    singles = [AxisSimulator(p, **sim_kwargs) for p in params_list]
    batch = BatchedAxisSimulator(list(params_list), **sim_kwargs)
    for i, s in enumerate(singles):
        s.reset(n, fresh_rngs(i))
    batch.reset(n, [fresh_rngs(i) for i in range(len(params_list))])
    pairs = []
    for _ in range(n):
        volts = rng.uniform(-13.8, 13.8, size=len(params_list))
        out_b = batch.advance(volts)
        out_s = [s.advance(float(volts[i])) for i, s in enumerate(singles)]
        pairs.append(
            (np.array([np.asarray(o, dtype=float) for o in out_b]).T, np.array(out_s, float))
        )
        enc_b = batch.encoder_reading()
        enc_s = np.array([s.encoder_reading() for s in singles])
        np.testing.assert_allclose(enc_b, enc_s, rtol=0, atol=1e-12)
    return singles, batch, pairs


BACKEND_CASES: list[tuple[str, dict[str, Any]]] = [
    ("nominal", {}),
    ("single_channel", {"encoder": "single_channel"}),
    ("fixed_latency", {"actuation": LinkParams(0.015), "sensor": LinkParams(0.02)}),
    ("effects", {"effects": [CoulombFriction(0.8), StribeckFriction(), CurrentLimit(10.0)]}),
    (
        "effects_single_channel_latency",
        {
            "effects": [CoulombFriction(0.8), CurrentLimit(10.0)],
            "encoder": "single_channel",
            "actuation": LinkParams(0.005),
        },
    ),
]


@pytest.mark.parametrize(("label", "extra"), BACKEND_CASES, ids=[c[0] for c in BACKEND_CASES])
@pytest.mark.parametrize("axes", ["zzz", "xyz"])
def test_scalar_and_array_backends_agree(
    label: str, extra: dict[str, Any], axes: str, rng: np.random.Generator
) -> None:
    params_list = [paper_axis(a) for a in axes]
    _, _, pairs = _drive_pair(params_list, {"dt": 0.01, **extra}, 150, rng)
    for b, s in pairs:
        # x, v, E_el, E_cu, E_fr, peak power, current, hit. (The same kernel; the
        # batched links' piece lengths differ from the single env's in the last bits,
        # which the mode switches' event times carry to ~1e-11.)
        np.testing.assert_allclose(b, s, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("axes", ["zzz", "xyz"])
def test_backends_agree_on_motion_with_jitter(axes: str, rng: np.random.Generator) -> None:
    """With jitter the pieces per period differ between copies: the motion and the
    energies still agree (columns x, v, E_el, E_cu, E_fr)."""
    params_list = [paper_axis(a) for a in axes]
    kw = {"dt": 0.01, "actuation": LinkParams(0.012, 0.009, 0.1), "sensor": LinkParams(0.0, 0.01)}
    _, _, pairs = _drive_pair(params_list, kw, 150, rng)
    for b, s in pairs:
        np.testing.assert_allclose(b[:, :5], s[:, :5], rtol=1e-12, atol=1e-12)


def test_backends_agree_on_current_and_peak_power_with_jitter(rng: np.random.Generator) -> None:
    params_list = [paper_axis("z")] * 3
    kw = {"dt": 0.01, "actuation": LinkParams(0.012, 0.009, 0.1)}
    _, _, pairs = _drive_pair(params_list, kw, 150, rng)
    for b, s in pairs:
        np.testing.assert_allclose(b[:, 5:7], s[:, 5:7], rtol=1e-9, atol=1e-9)


def test_backends_agree_with_effects_and_jitter(rng: np.random.Generator) -> None:
    params_list = [paper_axis("z")] * 3
    kw = {
        "dt": 0.01,
        "effects": [CoulombFriction(1.0)],
        "actuation": LinkParams(0.015, 0.01, 0.1),
    }
    _, _, pairs = _drive_pair(params_list, kw, 150, rng)
    for b, s in pairs:
        np.testing.assert_allclose(b[:, :2], s[:, :2], rtol=1e-9, atol=1e-9)


def test_coasting_driver_coasts_up_against_the_weight() -> None:
    """With the motor left open inside the deadzone there is no back-EMF braking. Going
    up the weight still opposes the motion (the screw drives the load, ``F_w > 0``):
    ``K2 v' + (K1 - K_b/K) v = -K3 g`` from the top speed stops at ``t* = tau_o ln(1 +
    v0 / v_s)`` after ``tau_o v0 - v_s t*`` with ``tau_o = K2 / (K1 - K_b/K)`` and
    ``v_s = K3 g / (K1 - K_b/K)``: 27.6 mm on z (67 mm if the weight is dropped), and
    the lock then holds it. No current flows and the energy balance closes."""
    p = paper_axis("z")
    kbk = p.back_emf_v_s_rad / p.pitch_constant_m_rad
    k1_open = p.k1_v_s_m - kbk
    tau_open = p.k2_v_s2_m / k1_open
    assert tau_open == pytest.approx(0.256, abs=0.002)
    v_s = p.gravity_v / k1_open
    env = gym.make(
        "TeleSurg/LeadScrew-v0",
        effects=["coasting_driver"],
        encoder="quadrature",
        ir_camera="ideal",
        max_episode_steps=400,
    ).unwrapped
    env.reset(seed=0)
    for _ in range(20):  # 0.2 s at full voltage: at top speed
        env.step(np.array([1.0], dtype=np.float32))
    x0, v0 = env.sim.x, env.sim.v
    assert v0 == pytest.approx(p.top_speed_m_s, rel=1e-6)
    t_star = tau_open * math.log(1.0 + v0 / v_s)
    e_in = cu = fr = 0.0
    for _ in range(100):  # 1 s off: stopped after t* = 0.25 s
        _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
        e_in += info["energy_j"]
        cu += info["copper_loss_j"]
        fr += info["friction_loss_j"]
        assert info["current_a"] == 0.0
    coast = env.sim.x - x0
    assert coast == pytest.approx(tau_open * v0 - v_s * t_star, rel=1e-9)
    assert coast == pytest.approx(27.6e-3, abs=0.1e-3)
    assert env.sim.v == 0.0
    ke = 0.5 * p.equivalent_mass_kg * (env.sim.v**2 - v0**2)
    pe = p.carriage_mass_kg * p.gravity_m_s2 * coast
    assert e_in == 0.0 and cu == 0.0
    assert fr >= 0.0
    assert fr + ke + pe == pytest.approx(0.0, abs=1e-9)


def _after_top_speed(effects: list[Any], action: float, n: int) -> list[dict[str, Any]]:
    env = make_env(axis="z", effects=effects)
    env.reset(seed=0)
    run_constant(env, 1.0, 20)  # at top speed, going up
    return [run_constant(env, action, 1)[-1] for _ in range(n)]


def test_fast_decay_bridge_floats_at_zero_and_against_the_back_emf() -> None:
    """A fast-decay bridge passes current only in the commanded direction. At an exact
    0 V (PWM off) and inside the deadzone in the direction of motion the motor floats:
    the 27.6 mm coast of the open motor. Commanded against the motion (inside the
    deadzone, or full reverse) the current flows as in the paper's model, which the
    carriage then follows exactly."""
    coast = _after_top_speed(["coasting_driver"], 0.0, 60)[-1]["true_position_m"]
    brake = _after_top_speed([], -0.3, 60)[-1]["true_position_m"]
    for action, expected in ((0.0, coast), (0.3, coast), (-0.3, brake)):
        got = _after_top_speed(["fast_decay_driver"], action, 60)
        assert got[-1]["true_position_m"] == pytest.approx(expected, abs=EXACT_M)
    full = _after_top_speed([], -1.0, 10)
    fast = _after_top_speed(["fast_decay_driver"], -1.0, 10)
    assert [i["true_position_m"] for i in fast] == [i["true_position_m"] for i in full]


def test_fast_decay_bridge_never_reverses_the_current_and_keeps_its_books() -> None:
    """At partial duty above the deadzone (7 V) from the top speed the back-EMF (13.7 V)
    exceeds the command: the motor floats, the speed falls to ``V_m / (K_b / K)``, then
    the bridge conducts again. The current never flows against the command, the
    carriage ends at the paper's steady speed for 7 V, and the energy books close."""
    p = paper_axis("z")
    env = make_env(axis="z", effects=["fast_decay_driver"])
    env.reset(seed=0)
    infos = run_constant(env, 1.0, 20)
    action = 7.0 / p.supply_v
    more = run_constant(env, action, 100)
    assert min(i["current_a"] for i in more) >= -1e-12
    assert more[0]["current_a"] == 0.0  # floating at first
    assert more[-1]["true_velocity_m_s"] == pytest.approx(steady_speed(p, 7.0), rel=1e-6)
    resid, scale = energy_residual(p, infos + more)
    assert abs(resid) <= 1e-9 * scale
    with pytest.raises(ValueError, match="one driver per axis"):
        make_env(effects=["fast_decay_driver", "coasting_driver"])


# ------------------------------------------------------- the deadzone's inverse
@pytest.mark.parametrize("axis", ["x", "y", "z"])
@pytest.mark.parametrize(
    ("effects", "breakaway_v"),
    [
        ([], 0.0),
        ([CoulombFriction(level_v=6.0)], 6.0),  # beyond the deadzone: friction and weight
        ([StribeckFriction(running_v=2.0, breakaway_excess_v=4.5)], 6.5),  # at rest
    ],
    ids=["nominal", "coulomb", "stribeck"],
)
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_inverse_deadzone_is_the_exact_threshold_from_rest(
    axis: str, effects: list[Any], breakaway_v: float, direction: float
) -> None:
    """``plant.inverse_deadzone_v`` is the smallest voltage that moves a carriage at
    rest, in each direction, on every axis: at it the carriage moves that way within
    one period; 1 ppm below it the carriage stays exactly where it is. Analytic
    thresholds: nominal ``deadzone_v``; with a breakaway friction ``f`` beyond the
    deadzone, ``f + K3 g`` up and ``f - K3 g_b`` down (lowering back-drives the
    self-locking screw, whose weight term ``K3 g_b`` is negative: it takes torque)."""
    from telesurg_env import plant

    p = paper_axis(axis)
    env = gym.make(
        "TeleSurg/LeadScrew-v0", axis=axis, ir_noise=False, encoder="quadrature", effects=effects
    )
    terms = env.unwrapped.sim._e  # type: ignore[attr-defined]
    volts = float(plant.inverse_deadzone_v(p, direction, terms=terms))
    weight_v = p.gravity_v if direction > 0 else p.gravity_back_v
    analytic = max(p.deadzone_v, breakaway_v + direction * weight_v)
    assert abs(volts) == pytest.approx(analytic, rel=1e-6)
    assert np.sign(volts) == direction
    for scale, moves in ((1.0, True), (1.0 - 1e-6, False)):
        _, info0 = env.reset(seed=0)
        _, _, _, _, info = env.step(np.array([volts * scale / p.supply_v], dtype=np.float32))
        moved_m = info["true_position_m"] - info0["true_position_m"]
        if moves:
            assert np.sign(moved_m) == direction
        else:
            assert moved_m == 0.0


def test_inverse_deadzone_scales_with_the_ramp_and_rejects_a_bad_one() -> None:
    from telesurg_env import plant

    p = paper_axis("z")
    ramp = np.array([-1.0, -0.5, 0.0, 0.25, 1.0])
    got = plant.inverse_deadzone_v(p, ramp)
    np.testing.assert_allclose(got, ramp * p.deadzone_v, rtol=1e-6)
    assert got.shape == ramp.shape
    with pytest.raises(ValueError, match=r"ramp must be in \[-1, 1\]"):
        plant.inverse_deadzone_v(p, 1.5)
    with pytest.raises(ValueError, match="ramp"):
        plant.inverse_deadzone_v(p, np.nan)


def test_inverse_deadzone_with_a_current_limit() -> None:
    """At rest the motor draws ``V / R_a``: a current limit caps the drive at ``R_a
    I_max``. Above the breakaway it changes nothing; below it no voltage can move the
    carriage, and the inverse says so instead of returning a number."""
    from telesurg_env import plant

    p = paper_axis("z")
    friction = [CoulombFriction(level_v=6.0).kernel_terms()]

    def terms(limit_a: float) -> np.ndarray:
        return plant.effect_terms(
            friction,
            substep_s=2.5e-4,
            substeps=True,
            single_channel=False,
            coast=False,
            auto_home=False,
            current_limit_a=limit_a,
        )

    free = plant.inverse_deadzone_v(p, np.array([1.0, -1.0]), terms=terms(0.0))
    capped = plant.inverse_deadzone_v(p, np.array([1.0, -1.0]), terms=terms(100.0))  # 20.5 V
    np.testing.assert_array_equal(capped, free)
    with pytest.raises(ValueError, match="no voltage moves the carriage from rest up"):
        plant.inverse_deadzone_v(p, 1.0, terms=terms(20.0))  # R_a I_max = 4.1 V < 6.1 V


# ------------------------------------------------- one axis vs N axes: two classes
def test_scalar_and_batched_simulators_have_only_their_own_methods() -> None:
    """The scalar axis has no batched bookkeeping and the batched axis no scalar-only
    routines (replay, homing, extend): nothing that raises in the wrong mode."""
    p = paper_axis("z")
    one = AxisSimulator(p, dt=0.01)
    many = BatchedAxisSimulator([p, p], dt=0.01)
    for name in ("reset_one", "allocate", "hold"):
        assert not hasattr(one, name), name
    for name in ("replay", "home", "extend"):
        assert not hasattr(many, name), name
    assert not hasattr(one, "batched") and not hasattr(many, "batched")
    assert isinstance(one.supply_v, float) and many.supply_v.shape == (2,)


def test_simulators_reject_the_other_kind_of_params() -> None:
    p = paper_axis("z")
    with pytest.raises(TypeError, match="BatchedAxisSimulator"):
        AxisSimulator([p, p], dt=0.01)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="AxisSimulator"):
        BatchedAxisSimulator(p, dt=0.01)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="one dict per axis"):
        BatchedAxisSimulator([p, p], dt=0.01).reset(10, [fresh_rngs(0)])


@pytest.mark.parametrize("links", [{}, {"actuation": LinkParams(0.003, jitter_s=0.002)}])
def test_both_simulators_return_a_named_step_result(links: dict[str, Any]) -> None:
    """Fields by name, floats for one axis and arrays for N (ring or table links)."""
    p = paper_axis("z")
    one = AxisSimulator(p, dt=0.01, **links)
    many = BatchedAxisSimulator([p, p, p], dt=0.01, **links)
    one.reset(20, fresh_rngs(0))
    many.reset(20, [fresh_rngs(0), fresh_rngs(1), fresh_rngs(2)])
    r1 = one.advance(p.supply_v)
    rn = many.advance(np.full(3, p.supply_v))
    assert isinstance(r1, StepResult) and isinstance(rn, StepResult)
    assert r1.peak_power_w > 0 and isinstance(r1.hit_stop, bool)
    assert rn.current_a.shape == (3,) and rn.hit_stop.dtype == bool
    assert rn.x[0] == pytest.approx(r1.x, rel=1e-12)
    assert rn.peak_power_w[0] == pytest.approx(r1.peak_power_w, rel=1e-12)


def test_the_integrators_step_is_compiled_into_the_replay_and_nowhere_else() -> None:
    """numba's inlining decision for ``_advance`` (``plant._in_replay``): yes when the
    function being compiled is the replay's loop, named as that function is named now
    (a rename cannot silently turn it off), no for the env's steps and the layers in
    between, and a warning, not an error, when numba hands it a caller it cannot read."""
    from types import SimpleNamespace

    from telesurg_env import plant

    def caller(name: str) -> SimpleNamespace:
        return SimpleNamespace(func_id=SimpleNamespace(func_name=name))

    assert plant._in_replay(None, caller(plant._replay_periods.py_func.__name__), None)
    for other in ("step_one", "_table_axes", "fixed_axes", "_fused_rows", "_substeps", "piece"):
        assert not plant._in_replay(None, caller(other), None)
    with pytest.warns(RuntimeWarning, match="without _advance inlined"):
        assert not plant._in_replay(None, object(), None)


def test_stretch_without_damping_is_the_constant_acceleration_parabola() -> None:
    """``lam = 0`` (a mode whose damping is exactly zero): ``E1 = t``, the motion the
    parabola of constant acceleration, and an event's time its ``E1``."""
    from telesurg_env import plant

    t, x0, v0, a0 = 0.004, 0.1, 0.2, -3.0
    assert plant._e1(0.0, t) == t
    x1, v1, v2 = plant._path(x0, v0, a0, 0.0, t, t)
    assert x1 == pytest.approx(x0 + v0 * t + 0.5 * a0 * t * t, rel=1e-15)
    assert v1 == pytest.approx(v0 + a0 * t, rel=1e-15)
    want = v0 * v0 * t + v0 * a0 * t * t + a0 * a0 * t**3 / 3.0
    assert v2 == pytest.approx(want, rel=1e-14)
    assert plant._time_of(0.0, 0.0025) == 0.0025


# ------------------------------------------------- the stretch's closed forms
@pytest.mark.parametrize("lam", [-200.0, -3.0, 1e-3, 2.0, 150.0, 1.49e4])
@pytest.mark.parametrize(
    "z", [1e-5, 9.99e-3, 1.001e-2, 0.3, 0.4999, 0.5001, 1.0, 10.0, 25.0, 37.99, 38.01, 150.0]
)
def test_stretch_closed_forms_match_fifty_digit_arithmetic(lam: float, z: float) -> None:
    """Every branch of the integrator's stretch (``E1``'s Taylor series, ``expm1``,
    ``1 - e^-z``, the ``z >= 38`` limit; ``log1p`` and ``log`` for the event's time) on
    both sides of its threshold, against the same closed forms in 50-digit decimals:
    the position, velocity, ``integral v^2`` and the time an event at ``E1(t)`` is
    found at, to 2e-12 (a wrong series term or switch-over point is off by far more)."""
    from decimal import Decimal, localcontext

    from telesurg_env import plant

    if lam < 0 and z > 30:
        pytest.skip("a negative damping over 30 time constants overflows nothing useful")
    t = abs(z / lam)
    x0, v0, a0 = 0.1, 0.2, -3.0
    with localcontext() as ctx:
        ctx.prec = 50
        big_l, big_t = Decimal(lam), Decimal(t)
        e1 = (1 - (-big_l * big_t).exp()) / big_l
        e2 = (big_t - e1) / big_l
        e3 = (big_t - 2 * e1 + (1 - (-2 * big_l * big_t).exp()) / (2 * big_l)) / big_l**2
        dx, dv, dv0 = Decimal(x0), Decimal(v0), Decimal(a0)
        want = [
            float(e1),
            float(dx + dv * big_t + dv0 * e2),
            float(dv + dv0 * e1),
            float(dv * dv * big_t + 2 * dv * dv0 * e2 + dv0 * dv0 * e3),
        ]
        from_rest_want = float(dv0 * dv0 * e3)
    got_e1 = plant._e1(lam, t)
    got = [got_e1, *plant._path(x0, v0, a0, lam, t, got_e1)]
    np.testing.assert_allclose(got, want, rtol=2e-12, atol=0)
    # From rest, integral v^2 is a0^2 E3 alone: E3's own error, which just above
    # |z| = 0.01 is the closed form's cancellation (t z^2 / 3 from terms of size t).
    from_rest = plant._path(0.0, 0.0, a0, lam, t, got_e1)[2]
    assert from_rest == pytest.approx(from_rest_want, rel=1e-11)
    if z <= 10:
        # An event's time from its E1: its relative condition is e^z / z (the velocity
        # saturates), so beyond a few time constants no formula times it to 2e-12.
        assert plant._time_of(lam, got_e1) == pytest.approx(t, rel=2e-12)
