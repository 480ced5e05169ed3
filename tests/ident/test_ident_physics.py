"""The identification's pieces, each against an answer: its motion is the env's (one
physics), its regression step is the linearisation of that motion, the recorded input
is denoised through its loop law, and the verdict rules (segment intervals, search-range
edges, what the data cannot decide) do what they say."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from helpers import true_fit

from telesurg_env.effects import (
    AsymmetricFriction,
    CoulombFriction,
    CurrentLimit,
    Effect,
    PositionDependentFriction,
    StribeckFriction,
    TransportDelay,
    make_effect,
)
from telesurg_env.params import paper_axis
from telesurg_ident.data import Recording
from telesurg_ident.diagnose import Diagnoser
from telesurg_ident.estimate import Estimator
from telesurg_ident.generator import Nuisances, make_case
from telesurg_ident.independent import closed_loop_independent
from telesurg_ident.inputs import input_noise_v, reconstruct_input, smoothed_input
from telesurg_ident.models import (
    ModelSpec,
    Physical,
    design,
    effects_of,
    physical,
    signals,
    simulated_travel,
)
from telesurg_ident.resim import axis_params, closed_loop
from telesurg_ident.select import (
    Settings,
    absent_levels,
    at_edge,
    heldout_windows,
    scored_only,
    segment_gain,
    window_loss,
)

EFFECTS = [
    None,
    CoulombFriction(level_v=1.5),
    StribeckFriction(running_v=0.5, breakaway_excess_v=2.0, stribeck_velocity_m_s=0.01),
    make_effect({"name": "asymmetric_friction", "positive_v": 1.8, "negative_v": 0.6}),
    TransportDelay(delay_s=0.0234),
    PositionDependentFriction(extra_v=2.5, center_m=0.01, width_m=0.02),
    CurrentLimit(limit_a=6.0),
]


def voltages(dt: float) -> np.ndarray:
    """Starts, stops in the deadzone, reversals while moving, slow ramps through the
    threshold, saturation: 3 s of command."""
    t = np.arange(int(round(3.0 / dt))) * dt
    u = np.select(
        [t < 0.4, t < 0.6, t < 1.0, t < 1.1, t < 1.3, t < 1.5, t < 2.2],
        [8.0, 3.0, -9.0, 13.8, -13.8, 0.0, 4.0 + 3.0 * np.sin(2 * np.pi * 2 * t)],
        default=-6.0 + 2.0 * np.sin(2 * np.pi * 5 * t),
    )
    return u


@pytest.mark.parametrize("dt", [0.01, 0.001])
@pytest.mark.parametrize("effect", EFFECTS, ids=lambda e: "nominal" if e is None else e.name)
def test_the_identifications_motion_is_the_envs_count_for_count(
    effect: Effect | None, dt: float
) -> None:
    """One physics: the motion the identification judges a model by (its simulator,
    built from the fitted object) equals the motion of ``gym.make`` with that model's
    parameters and plug-ins, through starts, stops, reversals and saturation."""
    fit = true_fit(effect)
    params = axis_params(
        paper_axis("z"), physical(fit.beta, "paper", fit.theta), fit.theta["deadzone_v"]
    )
    u = voltages(dt)
    env = gym.make(
        "TeleSurg/LeadScrew-v0",
        dt=dt,
        params=params,
        effects=effects_of(fit),
        encoder="quadrature",
        max_episode_steps=u.size,
    )
    env.reset(seed=0)
    x_env, volts = [], []
    for uk in u:
        _, _, term, _, info = env.step(np.array([uk / 13.8], dtype=np.float32))
        x_env.append(info["true_position_m"])
        volts.append(info["voltage_v"])
        assert not term
    motion = Estimator(paper_axis("z"), Settings()).simulator(fit, dt).replay(np.array(volts))
    res = params.encoder_resolution_m
    assert np.array_equal(np.floor(motion.x[1:] / res + 0.5), np.floor(np.array(x_env) / res + 0.5))
    assert np.max(np.abs(motion.x[1:] - np.array(x_env))) < 1e-12
    moved = np.abs(np.diff(motion.x))
    assert np.sum(moved == 0.0) > 0 or effect is None or effect.name == "current_limit"


@pytest.mark.parametrize("encoder", ["quadrature", "single_channel"])
@pytest.mark.parametrize("dt", [0.01, 0.001])
def test_the_replays_encoder_reading_is_the_envs_count_for_count(encoder: str, dt: float) -> None:
    """The reading the identification compares a model with is the env's encoder, count
    for count; with the paper's single-channel encoder it counts the coasting after each
    reversal the wrong way, so it departs from the true position (by 2.5 counts here,
    against at most half a count of rounding for the quadrature one)."""
    from helpers import fresh_rngs

    from telesurg_env.simulator import AxisSimulator

    p = paper_axis("z")
    u = voltages(dt)
    env_sim = AxisSimulator(p, dt=dt, encoder=encoder)
    env_sim.reset(u.size, fresh_rngs(0))
    reading = [env_sim.encoder_reading()]
    for uk in u:
        env_sim.advance(float(uk))
        reading.append(env_sim.count * p.encoder_resolution_m)
    motion = AxisSimulator(p, dt=dt, encoder=encoder).replay(u)
    res = p.encoder_resolution_m
    assert np.array_equal(np.round(motion.reading / res), np.round(np.array(reading) / res))
    off = np.max(np.abs(motion.reading - motion.x)) / res
    assert motion.single_channel == (encoder == "single_channel")
    assert off > 2.0 if encoder == "single_channel" else off <= 0.5 + 1e-9


def test_a_single_channel_record_is_judged_with_its_encoder() -> None:
    """A record of the paper's single-channel encoder and no other effect: the encoder
    test on the nominal finds it before any effect is judged, every candidate is then
    simulated with that encoder, and the encoder error is the only effect reported
    (without the pre-test a friction was fitted to the backwards counts: seed 2086 of
    the benchmark named Coulomb friction first)."""
    nz = replace(Nuisances.draw(np.random.default_rng([2086, 1])), rate_hz=250.0, duration_s=40.0)
    case = make_case(2086, effect="encoder_direction_error", nuisances=nz)
    d = Diagnoser(base_params=paper_axis(nz.axis), resimulate_closed_loop=False)
    d.fit(case.recording)
    assert d.estimator_.single_channel_res is not None
    assert d.nominal_.heldout.motion.single_channel
    assert [e["name"] for e in d.report()["effects"]] == ["encoder_direction_error"]


@pytest.mark.parametrize("effect", EFFECTS[1:], ids=lambda e: e.name)
def test_the_regression_step_is_the_linearisation_of_that_motion(effect: Effect) -> None:
    """At the true parameters, with the friction switched where the simulator's carriage
    moves, the regression's window travel equals the simulator's to well under a count:
    the regression is only the estimation step of the same physics. That includes the
    screw's modes: the weight's share and, where the load back-drives the screw, its
    K1 and K2 (``gamma_b`` for ``gamma``: 1.4 % and 6 % lower on z), both from the
    model's own motion; without them the windows miss by 0.07-0.11 mm here."""
    fit = true_fit(effect)
    est = Estimator(paper_axis("z"), Settings())
    dt = 1e-3
    u = voltages(dt)
    rec_x = est.simulator(fit, dt).replay(u).x
    rec = Recording(np.arange(u.size + 1) * dt, np.r_[u, u[-1]], rec_x, name="synthetic")
    sig = signals(rec, window_s=0.05)
    sig = est.with_model(sig, fit)
    y, y_sim = simulated_travel(sig)
    assert np.max(np.abs(y - y_sim)) < 1e-9  # anchored replay of the record's own model
    _, x_cols, names = design(sig, fit.spec, fit.theta, est.constants)
    y_hat = x_cols @ np.array([fit.beta[n] for n in names])
    assert np.max(np.abs(y_hat - y_sim)) < 0.5 * paper_axis("z").encoder_resolution_m
    # Static friction: while the carriage sticks, driven below the breakaway (the 4 + 3
    # sin stretch), the friction cancels the drive; the regression's drive acts only
    # while the model moves (a drive left on there misses by 30-60 um).
    assert np.max(np.abs(y_hat - y_sim)) < 2e-6


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def pi_record() -> Recording:
    return make_case(
        3, effect=None, reference="point_to_point", nuisances=Nuisances(duration_s=20)
    ).recording


@pytest.mark.parametrize("noise_v", [0.02, 0.1])
@pytest.mark.parametrize("gains_known", [True, False])
def test_noise_on_the_recorded_input_is_removed_through_the_loop_law(
    pi_record: Recording, noise_v: float, gains_known: bool
) -> None:
    """The plant got the clean command; the recording has it plus white noise. The
    loop law (gains fitted when not stated) gives the clean command back to well under
    the noise, and the samples it puts on the wrong side of the 5 V threshold are far
    fewer than the noisy record's."""
    clean = pi_record.u
    noisy = clean + np.random.default_rng(1).normal(0.0, noise_v, clean.size)
    rec = replace(pi_record, u=noisy, controller=pi_record.controller if gains_known else None)
    est = reconstruct_input(rec, supply_v=13.8)
    assert est.method == "loop_law"
    assert est.noise_rms_v == pytest.approx(noise_v, rel=0.05)
    assert est.kp_v_m == pytest.approx(55.0, rel=0.01) and est.ki_v_m_s == pytest.approx(
        150, rel=0.01
    )
    driven = np.abs(clean) >= 5.0
    wrong_noisy = np.sum((np.abs(noisy) >= 5.0) != driven)
    wrong_law = np.sum((np.abs(est.u) >= 5.0) != driven)
    assert wrong_law < 0.1 * wrong_noisy
    assert np.sqrt(np.mean((est.u - clean)[np.abs(clean) > 1.0] ** 2)) < 0.1 * noise_v


def test_the_loop_laws_first_integral_is_a_reset_unless_the_record_says_otherwise() -> None:
    """A new user's sines (z, Kp 100, Ki 50, 10 um, 20 mV on u, gains given) have no
    PWM-off run to reset the integrator: its value at the first sample, fitted from the
    noisy samples, was 0.12 mV off, for the whole record. A record that starts with the
    controller gets it at exactly 0; one cut from the middle of a run keeps its fitted
    integral (a volt or more, which 0 would miss by far)."""
    from telesurg_ident.resim import closed_loop

    rng = np.random.default_rng(12)
    t = np.arange(30001) * 1e-3
    f, a = np.array([0.05, 0.13, 0.31, 0.7]), np.array([0.05, 0.025, 0.012, 0.006])
    ref = (a * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 2 * np.pi, 4))).sum(1)
    p = paper_axis("z").with_(encoder_sectors_per_rev=125)
    clean, x = closed_loop(p, [], ref, 1e-3, kp_v_m=100.0, ki_v_m_s=50.0)
    noisy = clean + rng.normal(0.0, 0.02, clean.size)
    ctrl = {"kind": "pi", "kp_v_m": 100.0, "ki_v_m_s": 50.0}
    est = reconstruct_input(Recording(t, noisy, x, ref, controller=ctrl), supply_v=13.8)
    assert est.method == "loop_law"
    assert np.sqrt(np.mean((est.u - clean) ** 2)) < 1e-5
    cut = slice(12000, None)  # the integral is then -1.14 V
    mid = Recording(t[cut] - t[12000], noisy[cut], x[cut], ref[cut], controller=ctrl)
    est = reconstruct_input(mid, supply_v=13.8)
    assert est.method == "loop_law"
    assert np.sqrt(np.mean((est.u - clean[cut]) ** 2)) < 5e-4


@pytest.mark.parametrize("seed", [2, 0])
def test_a_stiff_loops_unknown_gains_are_found_from_a_poor_start(seed: int) -> None:
    """Kp 500 / Ki 1500 (beyond the benchmark's gains), 50 mV on u, gains not given,
    dwell moves then a sine then a triangle (a new user's reference): the integrator
    sits clamped for long, so the linear law (a constant per stretch) starts the
    exact law poorly, with a residual spread of volts. Seed 2: from Ki 1185 the
    soft-L1 fit at that scale stopped at 572 / 1185 (R^2 79 %: the noisy record used);
    refitted at the exact law's own spread it is the loop. Seed 0: from Ki 150 it
    stopped at 504 / 150 (R^2 44 %); from four times that Ki it is the loop. Its
    output is then within a millivolt of the clean input."""
    from telesurg_ident.resim import closed_loop

    rng = np.random.default_rng(seed)
    n = 30000
    t = np.arange(n) * 1e-3
    third = n // 3
    levels = np.repeat(rng.uniform(-0.08, 0.08, 20), rng.integers(1000, 3000, 20))[:third]
    phase = (t % 6.0) / 6.0
    triangle = 0.06 * np.where(phase < 0.5, 4 * phase - 1, 3 - 4 * phase)
    sine = 0.05 * np.sin(2 * np.pi * 0.4 * t)
    ref = np.r_[levels, sine[third : 2 * third], triangle[2 * third :]]
    p = paper_axis("z").with_(encoder_sectors_per_rev=125)
    clean, x = closed_loop(p, [], ref, 1e-3, kp_v_m=500.0, ki_v_m_s=1500.0)
    noisy = clean + rng.normal(0.0, 0.05, clean.size)
    est = reconstruct_input(Recording(t, noisy, x, ref), supply_v=13.8)
    assert est.method == "loop_law"
    assert est.kp_v_m == pytest.approx(500.0, rel=1e-3)
    assert est.ki_v_m_s == pytest.approx(1500.0, rel=1e-3)
    assert np.sqrt(np.mean((est.u - clean) ** 2)) < 1e-3


@pytest.mark.parametrize(
    ("first", "kind"), [(True, "conditional"), (False, "conditional, output first")]
)
def test_another_loops_anti_windup_is_read_through_its_own_law(first: bool, kind: str) -> None:
    """A new user's PI held its integrator while the output saturated (conditional
    integration) and took its output before the integrator's advance; the project's
    clamp law left R^2 98 % (or 99.99 % with a correlated residual), so its noisy
    input was used as recorded and frictions were missed. The loop law of that kind is
    tried where the clamp does not explain the record, and gives the clean command
    back to under the 30 mV of noise. (With the gains given: not given, on a
    record that saturates this much, the linear law starts the gains' fit at Ki 13 for
    the loop's 1000, and the law is not found.)"""
    from baselines.pi import pi_law

    rng = np.random.default_rng(5)
    n = 30000
    t = np.arange(n) * 1e-3
    ref = np.repeat(rng.uniform(-0.1, 0.1, 12), n // 12)
    # The tracking error of a carriage that moves at up to 0.2 m/s towards each target
    # (the law's input; the input stage needs no plant).
    x = np.zeros(n)
    for k in range(1, n):
        x[k] = x[k - 1] + np.clip(ref[k - 1] - x[k - 1], -2e-4, 2e-4) * (k % 7 != 0)
    x = np.round(x / 1e-5) * 1e-5
    off = np.zeros(n, dtype=bool)
    clean = pi_law(ref - x, off, 1e-3, 400.0, 1000.0, 13.8, 13.8, 0.0, False, False, True, first)[0]
    noisy = clean + rng.normal(0.0, 0.03, n)
    ctrl = {"kind": "pi", "kp_v_m": 400.0, "ki_v_m_s": 1000.0}
    est = reconstruct_input(Recording(t, noisy, x, ref, controller=ctrl), supply_v=13.8)
    assert est.method == "loop_law", est.reason
    assert est.anti_windup == kind
    # Half the noise or less, and most samples within a millivolt or two (with the
    # output first one stretch keeps an integral 12 mV off).
    assert np.sqrt(np.mean((est.u - clean) ** 2)) < 0.5 * 0.03
    assert np.median(np.abs(est.u - clean)) < 2e-3
    assert np.mean(np.abs(clean) >= 13.8) > 0.01, "the record saturates"


def test_the_loop_laws_fit_of_a_single_parameter_takes_a_bounded_step() -> None:
    """Once the gains are given and the first integral is held at 0, the law's robust
    least squares has one free parameter (the clamp's limit). scipy's sparse solver
    (lsmr) takes its bounded steps in a 2-D subspace and raised an ``IndexError`` when
    the step left the trust region: a new user's 60 s ramps (Kp 500, Ki 1500, gains
    given) crashed ``telesurg diagnose`` with a traceback. A one-parameter problem whose
    optimum is far from the start, and one at a bound, are solved; two parameters as
    before."""
    from telesurg_ident.inputs import _robust_fit

    w = np.array([1.0, 0.5, 0.25])
    for target, found in ((50.0, 50.0), (500.0, 100.0)):  # inside, and beyond the bound
        one = _robust_fit(
            lambda q, target=target: w * (q[0] - target),
            lambda q: w[:, None],
            np.array([0.5]),
            (np.array([0.0]), np.array([100.0])),
            0.1,
            np.array([1.0]),
        )
        assert one == pytest.approx([found], abs=1e-6)
    a = np.array([[1.0, 0.2], [0.3, 1.0], [0.5, 0.5]])
    two = _robust_fit(
        lambda q: a @ (q - np.array([3.0, -2.0])),
        lambda q: a,
        np.array([0.5, 0.5]),
        (np.array([-10.0, -10.0]), np.array([10.0, 10.0])),
        0.1,
        np.array([1.0, 1.0]),
    )
    assert two == pytest.approx([3.0, -2.0], abs=1e-4)


def test_smoothing_keeps_ramps_and_jumps_and_averages_the_noise() -> None:
    """:func:`smoothed_input`, the input without a reference: a ramp comes back as it
    was, a jump stays at its sample (the window never reaches across one), and white
    noise falls by the square root of the window (21 samples at 1 kHz)."""
    from telesurg_ident.select import Settings

    dt, s = 1e-3, Settings()
    t = np.arange(2000) * dt
    clean = np.where(t < 1.0, 4.0 + 0.5 * t, 0.0)  # a ramp, then the PWM off
    assert np.allclose(smoothed_input(clean, dt, 0.02, s), clean)
    noise = np.random.default_rng(3).normal(0.0, 0.02, t.size)
    out = smoothed_input(clean + noise, dt, 0.02, s)
    assert out[999] == pytest.approx(clean[999] + noise[999]) and out[1000] == pytest.approx(
        noise[1000]
    )  # the samples either side of the jump are their own
    inner = (np.abs(t - 0.5) < 0.4) | (np.abs(t - 1.5) < 0.4)
    left = np.std((out - clean)[inner])
    assert left == pytest.approx(0.02 / math.sqrt(21), rel=0.15)
    # Noise-free, or a window under three samples: unchanged.
    assert np.array_equal(smoothed_input(clean, dt, 0.0, s), clean)
    assert np.array_equal(smoothed_input(clean + noise, 0.1, 0.02, s), clean + noise)


def test_without_a_reference_the_input_is_smoothed(pi_record: Recording) -> None:
    """No reference, no loop law: the noisy input is averaged between its jumps, which
    takes most of the noise out within 0.5 V of the 5 V threshold (30 mV to 8 mV here;
    the window's 21 samples would give 6.5 mV on a constant command)."""
    clean = pi_record.u
    noisy = clean + np.random.default_rng(2).normal(0.0, 0.03, clean.size)
    est = reconstruct_input(replace(pi_record, u=noisy, ref=None), supply_v=13.8)
    assert est.method == "smoothed" and "no reference column" in est.reason
    assert est.noise_left_v == pytest.approx(est.noise_rms_v / math.sqrt(21))
    near = np.abs(np.abs(clean) - 5.0) < 0.5
    assert np.sqrt(np.mean((est.u - clean)[near] ** 2)) < 0.35 * 0.03


def test_the_loop_laws_thresholds_are_the_settings(pi_record: Recording) -> None:
    """The thresholds that choose between the loop law and the recorded input are
    :class:`~telesurg_ident.select.Settings` fields: a law must explain
    ``input_min_r2`` of the input's variance (all of it, against noise, never) and leave
    a residual within ``input_max_residual_correlation`` of white; below
    ``input_exact_v`` the record is used as it is."""
    from telesurg_ident.select import Settings

    noisy = replace(
        pi_record, u=pi_record.u + np.random.default_rng(1).normal(0, 0.02, pi_record.n)
    )
    assert reconstruct_input(noisy, supply_v=13.8).method == "loop_law"
    for strict in (
        Settings(input_min_r2=1.0),
        Settings(input_max_residual_correlation=0.0),
        Settings(input_exact_v=1.0),
    ):
        est = reconstruct_input(noisy, supply_v=13.8, settings=strict)
        assert est.method == "recorded" and np.array_equal(est.u, noisy.u)


def test_a_p_only_loop_and_a_record_without_reference() -> None:
    case = make_case(
        4,
        effect=None,
        reference="point_to_point",
        nuisances=Nuisances(duration_s=20, kp_v_m=250.0, ki_v_m_s=0.0, gains_known=False),
    )
    noisy = replace(
        case.recording,
        u=case.recording.u + 0.05 * np.random.default_rng(2).normal(size=case.recording.n),
    )
    est = reconstruct_input(noisy, supply_v=13.8)
    assert est.method == "loop_law" and est.ki_v_m_s == pytest.approx(0.0, abs=1.0)
    assert est.kp_v_m == pytest.approx(250.0, rel=0.01)
    bare = replace(noisy, ref=None)
    est = reconstruct_input(bare, supply_v=13.8)
    assert est.method == "smoothed" and "no reference" in est.reason
    assert input_noise_v(np.random.default_rng(3).normal(0, 0.07, 20000)) == pytest.approx(
        0.07, rel=0.05
    )


@pytest.mark.parametrize("seed", [2000, 2111, 2063])
def test_the_noise_estimate_does_not_take_the_commands_slope_for_noise(seed: int) -> None:
    """A noise-free PI record whose command moves fast per sample (100-250 Hz, benchmark
    seeds 2000, 2111, 2063: first differences read 40, 123 and 6 mV of noise): the
    estimate is under 5 mV, and with noise added it reads the noise to within 5 %."""
    from telesurg_ident.generator import Nuisances, make_case

    nz = Nuisances.draw(np.random.default_rng([seed, 1]))
    clean = make_case(seed, effect=None, nuisances=replace(nz, input_noise_v=0.0)).recording
    assert input_noise_v(clean.u) < 5e-3
    noise = np.random.default_rng(seed).normal(0.0, 0.03, clean.n)
    assert input_noise_v(clean.u + noise) == pytest.approx(0.03, rel=0.05)
    # Without a reference, the clean record is not warned of (first differences left
    # 23 and 71 mV after smoothing on the first two, over the warning's 5 mV).
    from telesurg_ident.diagnose import NOISY_INPUT_V

    est = reconstruct_input(replace(clean, ref=None), supply_v=13.8)
    assert (est.noise_left_v or 0.0) < NOISY_INPUT_V


def test_noise_on_the_recorded_position_costs_the_input_only_kp_times_it(
    pi_record: Recording,
) -> None:
    """Position noise the controller never saw (a logger's own sensor) enters the law
    through Kp: the input then used is off the exact one by about Kp times that noise,
    0.3 mV here, a few ms of a slow ramp through the threshold."""
    sigma_x = 5e-6
    rec = replace(
        pi_record, x=pi_record.x + np.random.default_rng(4).normal(0, sigma_x, pi_record.n)
    )
    est = reconstruct_input(rec, supply_v=13.8)
    assert np.sqrt(np.mean((est.u - pi_record.u) ** 2)) < 2 * 55.0 * sigma_x


def test_a_loop_that_is_not_the_pi_law_falls_back_to_the_record(pi_record: Recording) -> None:
    """A PID's derivative kicks (here added to a PI record's command, 0.5 V.s/m on the
    error's change) are a few samples the PI law misses by volts: the record-wide R^2
    (99.9 %) and residual correlation pass, the law's output would strip the kicks and
    call them noise. Samples beyond eight times the residual's spread say the law is
    not the loop, and the recorded input is used, with the reason and, in a fit, a
    warning."""
    e = pi_record.ref - pi_record.x
    kicks = 0.5 * np.r_[0.0, np.diff(e)] / pi_record.dt
    pid = replace(pi_record, u=np.clip(pi_record.u + kicks, -13.8, 13.8), controller=None)
    est = reconstruct_input(pid, supply_v=13.8)
    assert est.method == "recorded" and np.array_equal(est.u, pid.u)
    assert "times its residual's spread" in est.reason and "not that law" in est.reason
    # The same record without the kicks is the law's (and exact: used as recorded).
    exact = reconstruct_input(replace(pi_record, controller=None), supply_v=13.8)
    assert "exactly" in exact.reason
    noisy = replace(pid, u=pid.u + np.random.default_rng(5).normal(0.0, 0.03, pid.n))
    with pytest.warns(UserWarning, match=r"u is used as recorded with about \d+ mV RMS") as got:
        Diagnoser().fit(noisy)
    # With a reference, the advice to give one is not there; without one, it is (a new
    # user's noisy records without ref had false effects, the same with ref none).
    assert not any("a ref column" in str(w.message) for w in got)
    with pytest.warns(UserWarning, match=r"no reference column.*Give the loop's reference"):
        Diagnoser().fit(replace(noisy, ref=None))


@pytest.mark.parametrize("plant", ["telesurg", "independent"])
def test_a_clamped_integrator_is_read_through_the_loops_own_law(plant: str) -> None:
    """A stiff PI (Kp 140, Ki 350) clamps its integrator on every long move, so the
    integral is not the error's running sum, and a law with a constant per stretch
    between PWM-off runs leaves a correlated residual: the recorded input, with its
    80 mV of noise, was used as it is. The loop's own law (``baselines.pi.pi_law``:
    the clamp, the saturation, the reset while off), fitted with the gains unknown,
    gives the clean command back to under a fortieth of the noise where it crosses
    the deadzone threshold, on the project's plant and on the independent one, whose
    PI has no power saving (its record's near-zero stretches are the PI passing
    through zero, and the law runs through them)."""
    nz = Nuisances(
        plant=plant,
        duration_s=30,
        kp_v_m=140.0,
        ki_v_m_s=350.0,
        gains_known=False,
        resolution_m=1e-5,
        position_noise_m=2e-6,
    )
    case = make_case(5, effect=None, reference="point_to_point", nuisances=nz)
    clean = case.recording.u
    noisy = replace(case.recording, u=clean + np.random.default_rng(1).normal(0, 0.08, clean.size))
    est = reconstruct_input(noisy, supply_v=13.8)
    assert est.method == "loop_law", est.reason
    assert est.kp_v_m == pytest.approx(140.0, rel=2e-3)
    assert est.ki_v_m_s == pytest.approx(350.0, rel=2e-3)
    near = np.abs(np.abs(clean) - case.params.deadzone_v) < 0.5
    assert np.sqrt(np.mean((est.u - clean)[near] ** 2)) < 0.08 / 40


# ----------------------------------------------------------------- verdicts
def test_segment_gain_intervals() -> None:
    s = Settings()
    rng = np.random.default_rng(0)
    a = rng.exponential(1.0, 400)
    gain, (lo, hi) = segment_gain(a, a, s)
    assert gain == 0.0 and lo == 0.0 and hi == 0.0
    gain, (lo, hi) = segment_gain(a, 0.5 * a, s)
    assert gain == pytest.approx(0.5) and lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    # A gain carried by one stretch of the record alone: the interval reaches below zero.
    b = a.copy()
    b[:40] *= 0.0
    b[40:] *= 1.05
    gain, (lo, hi) = segment_gain(a, b, s)
    assert gain > 0.0 and lo < 0.0 < hi


def test_one_wrong_window_does_not_outweigh_the_record_held_out() -> None:
    """The held-out loss is the absolute travel error by default: a model better on
    every window but one, where it misses a whole window's travel (a stick placed
    wrong), still gains; squared, that one window hides the gain."""
    err_small = np.full(100, 2e-4)  # the simpler model: 0.2 mm off on every window
    err_big = np.full(100, 1e-4)  # the bigger one: half of that ...
    err_big[50] = 4e-3  # ... but one window misses 4 mm
    absolute, squared = Settings(), Settings(heldout_loss_power=2.0)
    assert window_loss(np.array([-2.0, 1.0]), absolute).tolist() == [2.0, 1.0]
    gain_abs, _ = segment_gain(
        window_loss(err_small, absolute), window_loss(err_big, absolute), absolute
    )
    gain_sq, _ = segment_gain(
        window_loss(err_small, squared), window_loss(err_big, squared), squared
    )
    assert gain_abs == pytest.approx(1 - (99e-4 + 4e-3) / 2e-2)  # 0.305
    assert gain_sq < 0.0  # 1 - (99e-8 + 16e-6) / 4e-6 = -3.2
    with pytest.raises(ValueError, match="heldout_loss_power"):
        Diagnoser(settings=Settings(heldout_loss_power=3.0))


def test_a_fit_at_the_edge_of_its_search_range_is_flagged() -> None:
    case = make_case(5, effect=None, nuisances=Nuisances(duration_s=20))
    sig = signals(case.recording, window_s=0.05)
    fit = replace(true_fit(CurrentLimit(limit_a=16.0)))
    assert at_edge(fit, sig, Settings()) == ["limit_a"]
    assert at_edge(true_fit(CurrentLimit(limit_a=8.0)), sig, Settings()) == []
    # A friction of tens of millivolts sits at the bottom of its range; a Stribeck
    # velocity of 2.5 mm/s is inside a range that spans two decades (edges in log).
    assert at_edge(true_fit(CoulombFriction(level_v=0.03)), sig, Settings()) == ["level"]
    assert at_edge(true_fit(CoulombFriction(level_v=0.5)), sig, Settings()) == []
    stribeck = StribeckFriction(running_v=0.1, breakaway_excess_v=2.0, stribeck_velocity_m_s=2.5e-3)
    assert at_edge(true_fit(stribeck), sig, Settings()) == []
    # Friction that differs by direction needs both sides: one way only is an offset.
    one_way = AsymmetricFriction(positive_v=0.2, negative_v=0.0)
    assert at_edge(true_fit(one_way), sig, Settings()) == ["level"]
    # ... and the verdict says so in those words, with the levels (a new user read "a
    # friction level under 0.1 V" beside 76 % of the error explained).
    from telesurg_ident.verdict import Judged, rejection

    row = Judged(
        spec=true_fit(one_way).spec, fit=true_fit(one_way), loss_heldout=np.zeros(1), bic=0.0
    )
    row.heldout_gain, row.gain_ci, row.at_edge = 0.76, (0.64, 0.82), ["level"]
    said = rejection(row, 0.02, Settings())
    assert "one way only (positive 0.2 V, negative 0 V" in said and "offset of the drive" in said
    flat_asym = AsymmetricFriction(positive_v=0.05, negative_v=0.0)
    row.fit = true_fit(flat_asym)
    assert "a friction level under 0.1 V (asymmetric_friction: positive 0.05 V" in rejection(
        row, 0.02, Settings()
    )
    both = AsymmetricFriction(positive_v=1.2, negative_v=0.15)
    assert at_edge(true_fit(both), sig, Settings()) == []
    # Each member of a pair on its own: a position band at 0 V beside a 1.2 V breakaway
    # is the breakaway alone under another name (benchmark seed 2134's false effect).
    bump = true_fit(StribeckFriction(running_v=0.0, breakaway_excess_v=1.2))
    band = true_fit(PositionDependentFriction(extra_v=0.0))
    pair = replace(
        bump,
        spec=ModelSpec("paper", ("position_dependent_friction", "stribeck_friction")),
        theta={**band.theta, **bump.theta},
        beta={**band.beta, **bump.beta},
    )
    assert absent_levels(pair, Settings()) == ["position_dependent_friction"]
    assert at_edge(pair, sig, Settings())[:1] == ["level"]
    present = replace(pair, beta={**pair.beta, "extra": -0.5 / paper_axis("z").k1_v_s_m})
    assert absent_levels(present, Settings()) == []
    # A Stribeck curve without its breakaway is Coulomb friction under another name,
    # with the curve's velocity free to bend the fit (benchmark seed 2095's false
    # 0.13 V "Stribeck" on a record without friction).
    flat = true_fit(StribeckFriction(running_v=0.13, breakaway_excess_v=0.0))
    assert absent_levels(flat, Settings()) == ["stribeck_friction"]
    assert at_edge(flat, sig, Settings())[:1] == ["level"]


def test_a_current_limit_over_the_records_peak_current_is_not_supported() -> None:
    """A limit clips only currents above it: fitted at or over the largest current the
    record shows, it acts nowhere in the record and stands in for another misfit
    (benchmark seed 2116: 15.2 A on a record peaking at 15.1 A, without any limit)."""
    from types import SimpleNamespace

    from telesurg_ident.verdict import Judged, rejection

    record = SimpleNamespace(peak_current_a=15.06)
    assert CurrentLimit.unsupported({"limit_a": 15.23}, record).startswith(
        "its limit 15.2 A is over the record's peak current (15.1 A)"
    )
    assert CurrentLimit.unsupported({"limit_a": 10.6}, record) == ""
    # Every other effect leaves it to its fit.
    assert CoulombFriction.unsupported({}, record) == ""
    r = Judged(
        spec=ModelSpec("paper", ("current_limit",)),
        fit=None,
        loss_heldout=np.zeros(1),
        bic=0.0,
        heldout_gain=0.18,
        gain_ci=(0.04, 0.27),
        unsupported=CurrentLimit.unsupported({"limit_a": 15.23}, record),
    )
    assert "over the record's peak current" in rejection(r, 0.05, Settings())


def test_too_little_motion_cannot_decide_anything() -> None:
    """A P-only loop with a low gain and small moves: the deadzone holds the carriage
    almost all the time. Every friction effect is reported as undecidable, with the
    reason, and none is found."""
    case = make_case(
        8,
        effect="coulomb_friction",
        reference="multisine",
        nuisances=Nuisances(duration_s=20, kp_v_m=40.0, ki_v_m_s=0.0, rate_hz=250.0),
    )
    rep = Diagnoser(resimulate_closed_loop=False).fit(case.recording).report()
    assert rep["effects"] == []
    reasons = {r["effect"]: r["reason"] for r in rep["cannot_decide"]}
    assert "coulomb_friction" in reasons and "too little motion" in reasons["coulomb_friction"]


# ------------------------------------------------------------- the judge
def test_the_independent_plant_agrees_with_the_simulator_on_the_nominal_axis() -> None:
    """The judge's second implementation is the same plant: on the nominal axis, with a
    fine encoder, its record stays within a few counts of the simulator's."""
    p = paper_axis("z").with_(encoder_sectors_per_rev=1250)  # 1 um
    ref = np.clip(np.sin(np.arange(5001) * 1e-3 * 2 * np.pi * 0.5) * 0.05, -1, 1)
    u1, x1 = closed_loop(p, [], ref, 1e-3, kp_v_m=55.0, ki_v_m_s=150.0)
    u2, x2 = closed_loop_independent(
        p, [], ref, 1e-3, kp_v_m=55.0, ki_v_m_s=150.0, resolution_m=1e-6
    )
    assert np.max(np.abs(x1 - x2)) < 20e-6
    assert np.sqrt(np.mean((u1 - u2) ** 2)) < 0.05


@pytest.mark.parametrize("relation", ["back_driven", "paper"])
def test_the_independent_screw_coasts_down_to_its_analytic_speed(relation: str) -> None:
    """Coasting down inside the deadzone on z: the power-screw relation locks the
    self-locking thread (the carriage stops), the paper's equation both ways lets the
    weight drive it to ``K3 g / K1``, the fixed point of ``K2 v' + K1 v + K3 g = 0``."""
    from telesurg_ident.independent import _Screw

    p = paper_axis("z")
    screw = _Screw(p, 1e-4, relation)
    v = -0.01
    for _ in range(20000):  # 2 s, over 500 time constants
        v = screw.step(v, 0.0, 0.0)
    if relation == "paper":
        assert v == pytest.approx(-p.gravity_v / p.k1_v_s_m, rel=1e-9)
    else:
        assert v == 0.0


def test_the_paper_screw_departs_from_the_back_driven_one_only_where_the_weight_acts() -> None:
    """Under the same PI and reference, the paper's screw changes the z record by
    millimetres (the carriage creeps down while coasting: 18 mm here) and on x, which
    carries no weight, by a tenth of a millimetre (0.11 mm here, 11 counts: where the
    thread's lock stops a decelerating carriage, and the back-driven K1 and K2)."""
    ref = np.clip(np.sin(np.arange(8001) * 1e-3 * 2 * np.pi * 0.3) * 0.04, -1, 1)
    runs = {}
    for axis in ("x", "z"):
        p = paper_axis(axis).with_(encoder_sectors_per_rev=125)  # 10 um
        for relation in ("back_driven", "paper"):
            runs[axis, relation] = closed_loop_independent(
                p, [], ref, 1e-3, kp_v_m=55.0, ki_v_m_s=150.0, resolution_m=1e-5, screw=relation
            )[1]
    assert np.max(np.abs(runs["z", "paper"] - runs["z", "back_driven"])) > 5e-3
    assert 0.0 < np.max(np.abs(runs["x", "paper"] - runs["x", "back_driven"])) < 5e-4


def test_the_independent_screw_breaks_away_down_against_its_own_weight_term() -> None:
    """A P-only loop ramping its command at 1 V/s through a Coulomb friction of 8.6 V on
    z: the carriage starts down where ``|V - g| > f``, with ``g`` the weight's term
    lowering, ``K3 g`` on the paper's screw and ``K3 g_b`` (< 0) on the back-driven one,
    so the paper's starts ``(K3 g - K3 g_b) / (1 V/s)`` = 0.122 s sooner; up, both at
    ``f + K3 g`` (and each a fixed 11 ms after its threshold: the first 1 um count)."""
    from telesurg_env.effects import CoulombFriction

    p = paper_axis("z").with_(encoder_sectors_per_rev=1250)  # 1 um
    dt = 1e-3
    t = np.arange(12001) * dt
    start = {}
    for relation in ("back_driven", "paper"):
        for sign in (-1.0, 1.0):
            ref = sign * 0.01 * t  # Kp 100: the command ramps at 1 V/s while x sits at 0
            _, x = closed_loop_independent(
                p,
                [CoulombFriction(level_v=8.6)],
                ref,
                dt,
                kp_v_m=100.0,
                ki_v_m_s=0.0,
                resolution_m=1e-6,
                screw=relation,
            )
            start[relation, sign] = t[np.flatnonzero(x != 0.0)[0]]
    lead = start["back_driven", -1.0] - start["paper", -1.0]
    assert lead == pytest.approx(p.gravity_v - p.gravity_back_v, abs=2e-3)
    assert start["back_driven", 1.0] == start["paper", 1.0]
    assert start["paper", 1.0] - (8.6 + p.gravity_v) == pytest.approx(
        start["paper", -1.0] - (8.6 - p.gravity_v), abs=2e-3
    )


@pytest.mark.parametrize("law", ["hard", "smooth"])
@pytest.mark.parametrize("relation", ["back_driven", "paper"])
def test_the_independent_screw_holds_an_undriven_carriage_at_rest(relation: str, law: str) -> None:
    """After a move down on z that ends inside the deadzone (a P-only loop, Coulomb
    friction 0.5 V, over the weight's 0.11 V), the carriage stays where it stopped:
    the thread's lock holds it, or on the paper's screw the deadzone's static friction
    (under the tanh law alone it would creep on at about 0.2 mm/s)."""
    from telesurg_env.effects import CoulombFriction

    p = paper_axis("z").with_(encoder_sectors_per_rev=1250)  # 1 um
    t = np.arange(10001) * 1e-3
    ref = np.where(t > 0.1, -0.01, 0.0)  # Kp 600: -6 V, then inside the 5 V deadzone
    _, x = closed_loop_independent(
        p,
        [CoulombFriction(level_v=0.5)],
        ref,
        1e-3,
        kp_v_m=600.0,
        ki_v_m_s=0.0,
        resolution_m=1e-6,
        friction_law=law,
        screw=relation,
    )
    assert x[2000] < -1e-3  # it moved
    assert x[-1] == x[2000]


def test_the_screw_is_drawn_after_every_other_nuisance() -> None:
    """Drawing the screw last kept every other draw of each benchmark seed as it was
    before it existed (so its cases and tables stay comparable): two seeds pinned."""
    from telesurg_ident.generator import Nuisances

    a = Nuisances.draw(np.random.default_rng([2116, 1]))
    b = Nuisances.draw(np.random.default_rng([2124, 1]))
    assert (a.plant, a.screw, a.axis, a.rate_hz) == ("telesurg", "back_driven", "y", 1000.0)
    assert a.kp_v_m == 87.24728672461455 and a.deadzone_mismatch == -0.12533694438223977
    assert (b.plant, b.screw, b.axis, b.rate_hz) == ("independent", "paper", "y", 500.0)
    assert b.kp_v_m == 198.5669540668261 and b.deadzone_mismatch == 0.0002685978957583379


def test_the_independent_plant_names_a_screw_it_does_not_know() -> None:
    with pytest.raises(ValueError, match="screw must be one of"):
        closed_loop_independent(
            paper_axis("z"),
            [],
            np.zeros(10),
            1e-3,
            kp_v_m=55.0,
            ki_v_m_s=0.0,
            resolution_m=1e-5,
            screw="shigley",
        )


def test_a_time_constant_below_the_screws_own_goes_back_into_the_simulator() -> None:
    """A fitted K2 under the screw's own inertia term (tau < 3.3 ms on z) cannot be a
    lighter carriage, nor a K1 under the back-EMF term a smaller D: the screw is made
    lighter and the motor weaker instead, and K1, K2, K3g come back exactly."""
    base = paper_axis("z")
    phys = Physical("paper", k1_v_s_m=40.0, k2_v_s2_m=0.12, k3g_v=0.1)
    got = axis_params(base, phys, 5.0)
    assert got.k1_v_s_m == pytest.approx(40.0, rel=1e-9)
    assert got.k2_v_s2_m == pytest.approx(0.12, rel=1e-9)
    assert got.gravity_v == pytest.approx(0.1, rel=1e-9)
    assert got.screw_inertia_kg_m2 < base.screw_inertia_kg_m2


@pytest.mark.parametrize(
    ("dt", "window", "first"), [(1e-3, 50, 200), (1e-2, 5, 20), (4e-3, 12, 36)]
)
@pytest.mark.parametrize("tau_s", [1e-3, 3.5e-3, 1e-2])
def test_window_increments_equal_the_lag_integrated_sample_by_sample(
    dt: float, window: int, first: int, tau_s: float
) -> None:
    """The regression's window sums are the per-sample recursion of the lag (exact
    zero-order-hold solution, summed), not an approximation of it."""
    from scipy.signal import lfilter

    from telesurg_ident.models import lag_increments

    rng = np.random.default_rng(3)
    n = first + 40 * window + window // 2
    cols = rng.normal(size=(n, 3))
    sig = SimpleNamespace(dt=dt, window=window, bounds=np.arange(first, n + 1, window))
    a = math.exp(-dt / tau_s)
    v = lfilter([0.0, 1.0 - a], [1.0, -a], cols, axis=0)  # v[k] at the sample's start
    dx = cols * dt + (v - cols) * tau_s * (1.0 - a)
    c = np.vstack([np.zeros((1, 3)), np.cumsum(dx, axis=0)])
    b = sig.bounds
    expected = c[b[1:]] - c[b[:-1]]
    got = lag_increments(sig, tau_s, cols)  # type: ignore[arg-type]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_a_record_that_never_leaves_the_deadzone_is_undecidable() -> None:
    """A P-only loop too weak to leave the deadzone: the carriage never moves, nothing
    can be fitted, and the answer is "the data cannot decide any effect", not a number."""
    from telesurg_ident.data import Undecidable

    case = make_case(
        9,
        effect=None,
        reference="multisine",
        nuisances=Nuisances(duration_s=20, kp_v_m=20.0, ki_v_m_s=0.0, rate_hz=250.0),
    )
    assert np.abs(case.recording.u).max() < paper_axis("z").deadzone_v
    with pytest.raises(Undecidable, match="cannot decide any effect"):
        Diagnoser(resimulate_closed_loop=False).fit(case.recording)


@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
@pytest.mark.parametrize("effect", EFFECTS, ids=lambda e: "nominal" if e is None else e.name)
def test_a_replay_that_skips_the_held_out_blocks_scores_the_fit_windows_the_same(
    effect: Effect | None, rate_hz: float
) -> None:
    """The polish replays only the fit windows (``skip``, with a window's lead-in before
    each fit block): their travel equals the whole replay's to under half a micrometre,
    for every effect, a dead time's commands carried over the gap included, while about
    30 % of the record is not simulated. Skipping nothing is the whole replay, bit for
    bit."""
    case = make_case(
        11,
        effect=effect,
        reference="point_to_point",
        nuisances=Nuisances(duration_s=20.0, rate_hz=rate_hz, resolution_m=1e-6),
    )
    raw = signals(case.recording, window_s=0.05)
    keep = ~heldout_windows(raw.bounds.size - 1, Settings())
    raw = replace(raw, keep=keep)
    skip = scored_only(raw)
    assert skip is not None and 0.2 < skip.mean() < 0.35
    sim = Estimator(paper_axis("z"), Settings()).simulator(true_fit(effect), raw.dt)
    kw = {"x0_m": float(raw.x_raw[0]), "x_meas_m": raw.x_raw, "anchors": raw.bounds[:-1]}
    whole = sim.replay(raw.u, **kw)
    assert np.array_equal(sim.replay(raw.u, **kw, skip=np.zeros(raw.u.size, bool)).x, whole.x)
    part = sim.replay(raw.u, **kw, skip=skip)
    y, y_whole = simulated_travel(replace(raw, motion=whole))
    _, y_part = simulated_travel(replace(raw, motion=part))
    # (Under a current limit a held velocity dies out more slowly, the constant current
    # does not pull it in as the lag does: 0.13 um at 1 kHz, half a count of the finest
    # encoder the generator draws is 0.5 um.)
    assert np.max(np.abs(y_part - y_whole)) < 5e-7
    assert np.max(np.abs(y)) > 1e-3  # the carriage moves millimetres a window
    # Where it skipped, it did not move (but for the anchors, set to the record).
    held = np.setdiff1d(np.flatnonzero(skip), raw.bounds[:-1])
    assert held.size > 0.15 * raw.u.size
    assert np.array_equal(part.x[held + 1], part.x[held])


@pytest.mark.parametrize("encoder", ["quadrature", "single_channel"])
@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
@pytest.mark.parametrize("skipping", [False, True], ids=["whole", "fit-windows"])
@pytest.mark.parametrize("power", [1.0, 2.0], ids=["absolute", "squared"])
def test_a_scored_replay_stops_exactly_when_it_has_lost(
    encoder: str, rate_hz: float, skipping: bool, power: float
) -> None:
    """A trial that must beat a score is simulated only until its summed travel error
    (``|e| ** fit_loss_power``) passes that score (``budget``): given the score it
    reaches, it runs to the end with the whole replay's error and motion to the bit;
    given less, it stops at the first window whose error takes the sum past the budget,
    its motion until there is the whole replay's to the bit, and it reports ``inf``."""
    case = make_case(
        12,
        effect=CoulombFriction(level_v=1.2),
        reference="point_to_point",
        nuisances=Nuisances(duration_s=20.0, rate_hz=rate_hz, resolution_m=2e-5),
    )
    raw = signals(case.recording, window_s=0.05)
    raw = replace(raw, keep=~heldout_windows(raw.bounds.size - 1, Settings()))
    skip = scored_only(raw) if skipping else None
    est = Estimator(paper_axis("z"), replace(Settings(), fit_loss_power=power))
    if encoder == "single_channel":
        est.single_channel_res = 2e-5
    fit = true_fit(None)  # the nominal, which misses the friction
    sse, whole = est.scored(raw, fit, skip=skip)
    assert whole.motion is not None and whole.motion.stopped_at is None
    assert whole.motion.single_channel == (encoder == "single_channel")
    y, y_sim = simulated_travel(whole)
    loss = np.abs(y - y_sim) ** power
    assert sse == float(np.sum(loss)) > 1e-6**power
    # Enough budget: the whole replay, bit for bit.
    same, sig = est.scored(raw, fit, skip=skip, budget=sse)
    assert same == sse and np.array_equal(sig.motion.x, whole.motion.x)
    assert np.array_equal(sig.motion.probe, whole.motion.probe)
    # Half of it: stopped at the window that crossed it.
    lost, sig = est.scored(raw, fit, skip=skip, budget=0.5 * sse)
    m = sig.motion
    assert lost == math.inf and m.stopped_at is not None
    ends = raw.bounds[1:][raw.keep]
    crossed = ends[np.searchsorted(np.cumsum(loss), 0.5 * sse, side="right")]
    assert m.stopped_at == crossed < raw.u.size
    assert np.array_equal(m.x, whole.motion.x[: crossed + 1])
    assert np.array_equal(m.reading, whole.motion.reading[: crossed + 1])
    assert np.array_equal(m.probe, whole.motion.probe[:, : m.starts[-1]])
    assert m.sample.size == m.probe.shape[1] and m.sample.max() < crossed


def test_a_replay_budget_and_windows_are_checked() -> None:
    """Bad ``windows`` and ``budget`` are errors that say what is allowed, and a
    budget without windows stops nothing; ``per_sample`` wants one value per piece."""
    from telesurg_env.simulator import AxisSimulator

    sim = AxisSimulator(paper_axis("z"), dt=1e-3, effects=[CoulombFriction(level_v=1.0)])
    u = 8.0 * np.sin(np.arange(2000) * 2e-3)
    x = np.zeros(2000)
    w = np.array([[0, 50], [50, 100]])
    assert sim.replay(u, budget=0.0).stopped_at is None  # no windows: nothing to check
    for budget in (-1.0, math.nan):
        with pytest.raises(ValueError, match="budget must be >= 0"):
            sim.replay(u, x_meas_m=x, windows=w, budget=budget)
    for power in (0.0, 0.5, 3.0, -1.0, math.inf, math.nan, True, "2", None, np.ones(2)):
        with pytest.raises(ValueError, match=r"power must be a number in \[1, 2\]"):
            sim.replay(u, x_meas_m=x, windows=w, budget=1.0, power=power)
    bad = {
        "shape": np.array([0, 50, 50, 100]),
        "float": w.astype(float),
        "decreasing": w[::-1],
        "start after end": np.array([[60, 50]]),
        "beyond x_meas_m": np.array([[0, 2500]]),
    }
    for windows in bad.values():
        with pytest.raises(ValueError, match="windows must"):
            sim.replay(u, x_meas_m=x, windows=windows, budget=1.0)
    with pytest.raises(ValueError, match="windows need x_meas_m"):
        sim.replay(u, windows=w, budget=1.0)
    r = sim.replay(u)
    with pytest.raises(ValueError, match="one value per piece"):
        r.per_sample(np.ones(3))


@pytest.mark.parametrize("seed", [1, 2])
def test_a_bump_is_polished_from_its_family_s_simplest_member(seed: int) -> None:
    """A bigger friction family member starts its polish from the simplest member's fit
    when that simulates better (Coulomb friction written as a Stribeck curve without a
    bump), so it is never worse than Coulomb on the fit data and finds a breakaway the
    data hold: a 2 V bump at 8 mm/s on 20 s of point-to-point moves is fitted at over
    0.3 V, and simulates the fit windows at under half of Coulomb's error. (Polished
    from the regression's own Stribeck fit, and only then floored at Coulomb's, both
    seeds kept the bump at 0 V: exactly Coulomb's error.)"""
    case = make_case(
        seed,
        effect=StribeckFriction(running_v=0.5, breakaway_excess_v=2.0, stribeck_velocity_m_s=8e-3),
        reference="point_to_point",
        nuisances=Nuisances(duration_s=20.0, rate_hz=200.0, resolution_m=1e-5, input_noise_v=0.02),
    )
    d = Diagnoser(
        candidates=("coulomb_friction", "stribeck_friction"), resimulate_closed_loop=False
    ).fit(case.recording)
    fits = {r.spec.name: r.fit for r in d.singles_}
    stribeck, coulomb = fits["stribeck_friction"], fits["coulomb_friction"]
    bump = -stribeck.beta["breakaway_excess"] / stribeck.beta["inv_k1"]
    assert stribeck.sse < 0.5 * coulomb.sse
    assert bump > 0.3
