"""The optical encoder (quadrature and the paper's single-channel one) and the IR camera.

Encoder tolerances are in counts of the resolution (0.3125 mm on z): the readings are
exact multiples, so "integer" means within 1e-9 of a count (round-off of ``n * res``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from helpers import (
    RES_X_M,
    RES_YZ_M,
    fresh_rngs,
    make_env,
    quantise,
    screw_response,
    steady_speed,
)

from telesurg_env.params import IRCameraParams, paper_axis
from telesurg_env.sensors import encoder_count, ir_frames
from telesurg_env.simulator import AxisSimulator

COUNT_TOL = 1e-9  # of a count: round-off of count * resolution


def reading_m(env: Any) -> float:
    return float(env.unwrapped.sim.encoder_reading())


def _drift(env: Any) -> float:
    """Single-channel error in counts: reading minus the quantised true position."""
    return (reading_m(env) - quantise(env.unwrapped.sim.x, RES_YZ_M)) / RES_YZ_M


def _build_drift(env: Any) -> None:
    """Up at full voltage, then a small reverse command (inside the deadzone): the
    back-EMF coast (~3 counts) is counted backwards each time."""
    for _ in range(4):
        for act in [1.0] * 5 + [-0.1] * 5:
            env.step(np.array([act]))


# ------------------------------------------------------------------ quadrature
@pytest.mark.parametrize(("axis", "res"), [("x", RES_X_M), ("y", RES_YZ_M), ("z", RES_YZ_M)])
def test_quadrature_reading_is_quantised_and_within_half_a_count(
    axis: str, res: float, rng: np.random.Generator
) -> None:
    env = make_env(axis=axis, encoder="quadrature")
    env.reset(seed=0)
    seen = set()
    for _ in range(300):
        obs, _, term, _, info = env.step(np.array([rng.uniform(-1, 1)]))
        if term:
            break
        r = reading_m(env)
        n = r / res
        assert abs(n - round(n)) < COUNT_TOL
        assert abs(r - info["true_position_m"]) <= res / 2 * (1 + 1e-9)
        assert r == pytest.approx(quantise(info["true_position_m"], res), abs=COUNT_TOL * res)
        # The observation carries it in mm (float32).
        assert obs[0] == np.float32(r * 1e3)
        seen.add(round(n))
    assert len(seen) > 20  # the test really moved across many counts


def test_encoder_count_edges_sit_at_half_counts() -> None:
    res = RES_YZ_M
    assert encoder_count(0.49 * res, res) == 0
    assert encoder_count(0.51 * res, res) == 1
    assert encoder_count(-0.51 * res, res) == -1
    assert encoder_count(-0.49 * res, res) == 0
    np.testing.assert_array_equal(encoder_count(np.array([2.4, 2.6]) * res, res), [2, 3])


# -------------------------------------------------------------- single channel
def _turn_point(p: Any, x0: float, v0: float, volts: float) -> float:
    """Where a carriage at (x0, v0) turns round (or stops) under a constant ``volts`` of
    the opposite sign (the reference integration of :func:`helpers.screw_response`)."""
    return x0 + screw_response(p, volts, 1.0, v0, until_stop=True)[0]


@pytest.mark.parametrize("n_forward", range(5, 15))
def test_single_channel_counts_the_coast_after_reversal_backwards(n_forward: int) -> None:
    """Forward at full voltage, then full reverse for as long: the carriage coasts on
    to x* before turning, and those edges are counted in the commanded (reverse)
    direction. Counts = (forward edges) - (coast edges) - (return edges), so

    ``reading - quadrature = -2 (round(x*/res) - round(x_s/res)) res``."""
    p = paper_axis("z")
    res = p.encoder_resolution_m
    single = AxisSimulator(p, dt=0.01, encoder="single_channel")
    quad = AxisSimulator(p, dt=0.01, encoder="quadrature")
    single.reset(100, fresh_rngs())
    quad.reset(100, fresh_rngs())
    for _ in range(n_forward):
        single.advance(p.supply_v)
        quad.advance(p.supply_v)
    # Going forward the single channel is right.
    assert single.encoder_reading() == quad.encoder_reading()
    x_s, v_s = single.x, single.v
    x_star = _turn_point(p, x_s, v_s, -p.supply_v)
    coast = x_star - x_s
    # The coast is tau v0 - tau |v_inf| ln(1 + v0/|v_inf|), < one count here.
    assert 0.2 * p.time_constant_s * v_s < coast < p.time_constant_s * v_s
    n_coast = math.floor(x_star / res + 0.5) - math.floor(x_s / res + 0.5)
    for _ in range(n_forward):
        single.advance(-p.supply_v)
        quad.advance(-p.supply_v)
    assert single.x == quad.x
    assert quad.encoder_reading() == pytest.approx(quantise(quad.x, res), abs=COUNT_TOL * res)
    error = single.encoder_reading() - quad.encoder_reading()
    assert error == pytest.approx(-2 * n_coast * res, abs=COUNT_TOL * res)


def test_single_channel_coast_inside_the_deadzone_is_tau_v() -> None:
    """A small reverse command (inside the deadzone) brakes by back-EMF only (and the
    weight, the load back-driving the screw): the carriage coasts on to its stop point,
    all counted backwards."""
    p = paper_axis("z")
    res = p.encoder_resolution_m
    env = make_env(encoder="single_channel")
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([1.0]))
    sim = env.unwrapped.sim
    x_s, v_s = sim.x, sim.v
    before = reading_m(env)
    assert before == pytest.approx(quantise(x_s, res), abs=COUNT_TOL * res)
    for _ in range(20):  # 0.2 s = 57 tau: the coast is complete to 1e-24
        _, _, _, _, info = env.step(np.array([-0.1]))  # -1.38 V: inside the 5 V deadzone
    x_end = info["true_position_m"]
    assert x_end == pytest.approx(x_s + screw_response(p, 0.0, 0.2, v_s)[0], abs=1e-12)
    assert info["true_velocity_m_s"] == 0.0  # stopped, and the lock holds
    n = math.floor(x_end / res + 0.5) - math.floor(x_s / res + 0.5)
    assert n >= 2  # a 0.85 mm coast ~ 3 counts
    assert reading_m(env) == pytest.approx(before - n * res, abs=COUNT_TOL * res)


def test_single_channel_square_wave_drift_matches_edge_model() -> None:
    """Over a square wave the drift is the sum over reversals of 2 sign(new command)
    x (edges of the coast): the coast's edges are counted in the new direction while
    the carriage still moves the old way, so each is off by two counts."""
    p = paper_axis("z")
    res = p.encoder_resolution_m
    env = make_env(encoder="single_channel")
    env.reset(seed=0)
    sim = env.unwrapped.sim
    expected_error = 0
    n_reversals = 0
    pattern = ([1.0] * 7 + [-1.0] * 7 + [1.0] * 4 + [-1.0] * 9) * 3
    for a in pattern:
        if sim.v * a < 0:  # the command reverses against the motion
            x_star = _turn_point(p, sim.x, sim.v, a * p.supply_v)
            n_coast = abs(math.floor(x_star / res + 0.5) - math.floor(sim.x / res + 0.5))
            expected_error += 2 * n_coast * int(a)
            n_reversals += 1
        env.step(np.array([a]))
    assert n_reversals == 4 * 3 - 1
    truth = quantise(sim.x, res)
    assert expected_error != 0
    assert (reading_m(env) - truth) / res == pytest.approx(expected_error, abs=COUNT_TOL)


def test_quadrature_has_no_reversal_error() -> None:
    env = make_env(encoder="quadrature")
    env.reset(seed=0)
    for a in [1.0] * 7 + [-1.0] * 7 + [1.0] * 4 + [-1.0] * 9:
        _, _, _, _, info = env.step(np.array([a]))
        assert reading_m(env) == pytest.approx(
            quantise(info["true_position_m"], RES_YZ_M), abs=COUNT_TOL * RES_YZ_M
        )


def test_encoder_direction_error_effect_selects_single_channel() -> None:
    a = make_env(encoder="quadrature", effects=["encoder_direction_error"])
    b = make_env(encoder="single_channel")
    for env in (a, b):
        env.reset(seed=0)
        for act in [1.0] * 8 + [-1.0] * 8:
            env.step(np.array([act]))
    assert reading_m(a) == reading_m(b)
    assert _drift(a) == pytest.approx(-2.0, abs=COUNT_TOL)  # one edge in the coast


@pytest.mark.parametrize("volts", [8.0, 13.8, -6.0])
def test_home_removes_the_accumulated_error(volts: float) -> None:
    """The calibration run drives to the home switch and zeroes the encoder there."""
    p = paper_axis("z")
    env = make_env(encoder="single_channel")
    env.reset(seed=0)
    _build_drift(env)
    assert _drift(env) <= -8.0
    x_before = env.unwrapped.sim.x
    duration = env.unwrapped.home(volts)
    sim = env.unwrapped.sim
    # It drove down to the switch at about the steady speed of that voltage.
    speed = abs(steady_speed(p, -abs(volts)))
    # ... plus the documented 0.1 s of braking at the switch.
    assert duration == pytest.approx((x_before - p.home_switch_m) / speed + 0.1, rel=0.05)
    assert sim.v == 0.0
    # Stopped at the switch within one millisecond of travel.
    # It stops past the switch by one 1 ms piece plus the braking travel (~tau * v).
    assert p.home_switch_m - (1e-3 + 3 * p.time_constant_s) * speed <= sim.x <= p.home_switch_m
    # The count was set at the switch, then followed the braking travel.
    assert abs(reading_m(env) - sim.x) <= RES_YZ_M + 1e-12
    assert abs(_drift(env)) <= 1.0 + COUNT_TOL


def test_home_rejects_a_voltage_inside_the_deadzone() -> None:
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="deadzone"):
        env.unwrapped.home(4.0)


def test_home_obeys_the_effects_of_the_plant() -> None:
    env = make_env(effects=[{"name": "coulomb_friction", "level_v": 10.0}])
    env.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([-8.0 / 13.8]))
    assert info["true_position_m"] == 0.0  # 8 V cannot overcome 10 V of friction
    with pytest.raises(RuntimeError, match="home switch not reached"):
        env.unwrapped.home(8.0)


def test_auto_home_rezeroes_when_crossing_the_home_switch() -> None:
    p = paper_axis("z")
    env = make_env(encoder="single_channel", auto_home=True)
    env.reset(seed=0)
    _build_drift(env)
    drift = _drift(env)
    assert drift <= -8.0
    sim = env.unwrapped.sim
    while sim.x > p.home_switch_m:
        before = sim.x
        env.step(np.array([-1.0]))
        if sim.x > p.home_switch_m:
            assert _drift(env) == pytest.approx(drift, abs=COUNT_TOL)  # not crossed yet
    assert before > p.home_switch_m >= sim.x > p.travel_min_m
    assert _drift(env) == pytest.approx(0.0, abs=COUNT_TOL)


# ---------------------------------------------------------------------- IR camera
def cam_rngs(seed: int = 0) -> dict[str, np.random.Generator]:
    return fresh_rngs(seed)


@pytest.mark.parametrize(("axis", "res_mm"), [("x", 0.586), ("y", 0.576), ("z", 0.586)])
def test_ir_readings_are_pixel_multiples_within_half_a_pixel(axis: str, res_mm: float) -> None:
    cam = IRCameraParams.for_axis(axis, noise_px=0.0, dropout_prob=0.0)
    res = res_mm * 1e-3
    true = np.linspace(-0.25, 0.25, 20001)
    reading, detected = ir_frames(true, cam, cam_rngs())
    assert detected.all()
    px = reading / res
    np.testing.assert_allclose(px, np.round(px), rtol=0, atol=1e-9)
    assert np.max(np.abs(reading - true)) <= res / 2 * (1 + 1e-9)
    assert len(np.unique(np.round(px))) > 800  # all the pixels in +-0.25 m


def test_ir_field_of_view_clipping() -> None:
    cam = IRCameraParams.for_axis("x", noise_px=0.0, dropout_prob=0.0)
    half = 1024 * 0.586e-3 / 2
    true = np.array([-1.0, -half - 0.01, -half + 0.01, 0.0, half - 0.01, half + 0.01, 1.0])
    reading, _ = ir_frames(true, cam, cam_rngs())
    assert reading[0] == pytest.approx(-half, abs=1e-12)
    assert reading[1] == pytest.approx(-half, abs=1e-12)
    assert reading[-1] == pytest.approx(half, abs=1e-12)
    assert reading[-2] == pytest.approx(half, abs=1e-12)
    assert abs(reading[2] - true[2]) <= 0.586e-3 / 2 * (1 + 1e-9)
    assert abs(reading[4] - true[4]) <= 0.586e-3 / 2 * (1 + 1e-9)
    assert np.all(np.abs(reading) <= half + 1e-12)


def test_ir_noise_has_the_stated_spread() -> None:
    cam = IRCameraParams.for_axis("z", noise_px=2.0, dropout_prob=0.0)
    res = cam.resolution_m
    true = np.zeros(200_000)
    reading, _ = ir_frames(true, cam, cam_rngs(1))
    # Quantised N(0, 2 px): variance = 4 + 1/12 (Sheppard) px^2. Std error ~0.3 %.
    var_px = np.var(reading / res)
    assert var_px == pytest.approx(4.0 + 1.0 / 12.0, rel=0.02)
    assert abs(np.mean(reading / res)) < 0.02


@pytest.mark.parametrize("p_drop", [0.01, 0.1, 0.4])
def test_ir_dropout_probability(p_drop: float) -> None:
    cam = IRCameraParams.for_axis("z", noise_px=0.0, dropout_prob=p_drop)
    n = 100_000
    _, detected = ir_frames(np.zeros(n), cam, cam_rngs(2))
    sigma = math.sqrt(p_drop * (1 - p_drop) / n)
    assert abs((~detected).mean() - p_drop) < 5 * sigma


def test_ir_outliers_are_uniform_over_the_field_of_view() -> None:
    p_out = 0.2
    cam = IRCameraParams.for_axis("z", noise_px=0.0, dropout_prob=0.0, outlier_prob=p_out)
    res = cam.resolution_m
    half = 0.5 * cam.field_of_view_m
    n = 100_000
    true = np.full(n, 0.05)
    reading, detected = ir_frames(true, cam, cam_rngs(3))
    assert detected.all()
    exact = np.isclose(reading, quantise(0.05, res), rtol=0, atol=1e-12)
    outliers = reading[~exact]
    # An outlier lands on the true pixel with probability 1/1024 only.
    frac = outliers.size / n
    assert abs(frac - p_out * (1 - 1 / 1024)) < 5 * math.sqrt(p_out * (1 - p_out) / n)
    # Uniform on [-half, half]: mean 0, variance (2 half)^2 / 12.
    m = outliers.size
    assert abs(outliers.mean()) < 5 * (2 * half / math.sqrt(12)) / math.sqrt(m)
    assert np.var(outliers) == pytest.approx((2 * half) ** 2 / 12, rel=0.03)
    assert np.all(np.abs(outliers) <= half + 1e-12)


def test_ir_frames_are_seeded() -> None:
    cam = IRCameraParams.for_axis("z", outlier_prob=0.05, dropout_prob=0.05)
    true = np.linspace(-0.1, 0.1, 1000)
    a = ir_frames(true, cam, cam_rngs(7))
    b = ir_frames(true, cam, cam_rngs(7))
    c = ir_frames(true, cam, cam_rngs(8))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


@pytest.mark.parametrize(("axis", "res_mm"), [("z", 0.586), ("y", 0.576)])
def test_env_receives_pixel_quantised_reference(axis: str, res_mm: float) -> None:
    """Paper camera without noise at 100 Hz = the control rate: the received reference
    is the surgeon's position rounded to the pixel."""
    env = make_env(axis=axis, ir_camera="paper", ir_noise=False, reference="sine")
    env.reset(seed=0)
    res = res_mm * 1e-3
    for _ in range(150):
        _, _, _, _, info = env.step(np.array([0.0]))
        expected = quantise(info["surgeon_position_m"], res)
        assert info["received_reference_m"] == pytest.approx(expected, abs=1e-12)
        assert abs(info["received_reference_m"] - info["surgeon_position_m"]) <= res / 2 + 1e-12
