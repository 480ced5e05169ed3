"""Classic controllers (:mod:`baselines`): the paper's PI, its variants, and the
latency-aware designs, unit-tested on hand-made observations and closed-loop on the env.

Observation layout of the single-axis env (mm): 0 encoder, 1 received reference,
2 error = reference - encoder, 3..3+H-1 past references, last = previous action.
The controllers act on the error (m = mm * 1e-3) and return volts / 13.8 V.

Closed-loop figures measured when these tests were written (z axis, ideal camera,
quadrature encoder unless stated; deterministic, so identical for every seed):

* 10 s paper sine: tracking RMS paper_pi 92.1 mm, pi_ff 11.3 mm; deadzone time
  paper_pi 0.395 s, pi_ff 0.018 s (pi_ff was 22.1 mm before its feedforward left the
  deadzone going down on z).
* 41 s paper triangle, tuned_pi: quadrature count error 0 (|offset| 0.14 mm < half a
  count, 0.156 mm); single-channel count error 10 counts, offset 3.19 mm.
* surgeon reference, 10 s, actuation_latency 0.05 s: RMS tuned_pi 5.25-5.27 mm,
  smith_pi 1.1-1.2 mm (seeds 0-2).
* surgeon reference, 10 s, command_latency 0.25 s: RMS lqi 4.5-4.7 mm,
  predictive 2.4-3.9 mm (seeds 0-2).
"""

from __future__ import annotations

import math
from typing import Any

import control
import gymnasium as gym
import numpy as np
import pytest

import telesurg_env  # noqa: F401  (registers the envs)
from baselines.feedforward import DeadzoneCompensatedPI
from baselines.pi import PaperPI, PIController
from baselines.predictive import PredictiveController
from baselines.registry import CONTROLLERS, make_controller
from baselines.smith import SmithPredictor
from baselines.tuned import design_tuned_pi
from telesurg.evaluate import Trajectory, rollout
from telesurg.metrics import deadzone_time, drift_metrics, tracking_metrics
from telesurg_env.params import AxisParams, paper_axis

ENV_ID = "TeleSurg/LeadScrew-v0"
DT = 0.01
SUPPLY_V = 13.8
KP, KI = 55.0, 150.0  # [1], "Controller design": V/m and V/(m.s)
OBS_DIM = 8  # 4 + ref_history (default 4)


def obs_with_error(error_mm: float, encoder_mm: float = 0.0) -> np.ndarray:
    """A single-axis observation whose error entry is ``error_mm``."""
    o = np.zeros(OBS_DIM, dtype=np.float32)
    o[0] = encoder_mm
    o[1] = encoder_mm + error_mm
    o[2] = error_mm
    o[3:7] = o[1]
    return o


def run_constant(ctrl: Any, error_mm: float, n: int) -> np.ndarray:
    """Actions (float64) for ``n`` periods of a constant error."""
    obs = obs_with_error(error_mm)
    out = []
    for _ in range(n):
        a, _ = ctrl.predict(obs)
        out.append(float(np.asarray(a).reshape(-1)[0]))
    return np.array(out)


def expected_pi(e_m: float, k: int, kp: float = KP, ki: float = KI) -> float:
    """PI output on the k-th period (1-based) of a constant error, as an action."""
    return (kp * e_m + ki * e_m * DT * k) / SUPPLY_V


def quantise(x_m: np.ndarray, res_m: float) -> np.ndarray:
    """The nearest encoder count (edges at half counts), as a position."""
    return np.floor(np.asarray(x_m) / res_m + 0.5) * res_m


# ------------------------------------------------------------- the paper's PI
def test_paper_pi_gains_are_the_published_ones() -> None:
    pi = PaperPI(dt=DT)
    assert (pi.kp_v_m, pi.ki_v_m_s) == (55.0, 150.0)
    assert pi.supply_v == 13.8


@pytest.mark.parametrize("error_mm", [2.0, -3.0, 10.0])
def test_paper_pi_first_actions_are_kp_e_plus_ki_e_dt_k(error_mm: float) -> None:
    acts = run_constant(PaperPI(dt=DT), error_mm, 50)
    e = error_mm * 1e-3
    expected = np.array([expected_pi(e, k) for k in range(1, 51)])
    # float32 actions: relative precision 6e-8.
    np.testing.assert_allclose(acts, expected, rtol=1e-6, atol=0)
    # Not a P controller, not a different Ki: the increment per period is Ki e dt / V.
    np.testing.assert_allclose(np.diff(acts), KI * e * DT / SUPPLY_V, rtol=1e-4)


def test_paper_pi_integrator_is_limited() -> None:
    """Anti-windup: ``|Ki * integral| <= integrator_limit_v`` however long the error."""
    limit_v = 3.0
    pi = PaperPI(dt=DT, integrator_limit_v=limit_v)
    e_mm = 50.0  # Kp e = 2.75 V, Ki e dt = 0.075 V per period: the limit after 40
    acts = run_constant(pi, e_mm, 400)
    e = e_mm * 1e-3
    assert acts[-1] == pytest.approx((KP * e + limit_v) / SUPPLY_V, rel=1e-6)
    assert np.all(acts <= (KP * e + limit_v) / SUPPLY_V * (1 + 1e-6))
    assert pi._integral is not None
    assert abs(KI * float(pi._integral[0, 0])) <= limit_v * (1 + 1e-12)
    # The error reverses: a wound-up integrator (Ki e t = 30 V) would keep pushing;
    # the limited one starts from +3 V and unwinds by Ki e dt per period at once.
    a, _ = pi.predict(obs_with_error(-e_mm))
    assert float(a[0]) == pytest.approx((-KP * e + limit_v - KI * e * DT) / SUPPLY_V, rel=1e-6)


@pytest.mark.parametrize("error_mm", [200.0, -200.0, 1000.0])
def test_paper_pi_output_saturates_at_the_supply(error_mm: float) -> None:
    acts = run_constant(PaperPI(dt=DT), error_mm, 2000)
    assert np.all(np.abs(acts) <= 1.0)
    assert acts[-1] == math.copysign(1.0, error_mm)
    # With the default limit (the supply) the integral alone is at most 13.8 V.
    pi = PaperPI(dt=DT)
    run_constant(pi, error_mm, 2000)
    assert pi._integral is not None
    assert abs(KI * float(pi._integral[0, 0])) <= SUPPLY_V * (1 + 1e-12)


def test_paper_pi_power_saving_after_5_s_in_the_1_mm_band() -> None:
    """[1]: "switching the PWM off when the position error is within a 1 mm error band
    for a duration of 5 s". 500 periods of 10 ms inside the band: the first 500
    actions drive the motor, from the 501st the PWM is off (exactly 0)."""
    pi = PaperPI(dt=DT)
    e_mm = 0.5
    acts = run_constant(pi, e_mm, 600)
    assert np.all(acts[:500] != 0.0)
    np.testing.assert_allclose(
        acts[:500], [expected_pi(e_mm * 1e-3, k) for k in range(1, 501)], rtol=1e-6
    )
    assert np.all(acts[500:] == 0.0)
    # Leaving the band wakes it, with the integrator reset while asleep.
    a, _ = pi.predict(obs_with_error(1.5))
    assert float(a[0]) == pytest.approx(expected_pi(1.5e-3, 1), rel=1e-6)
    # Back in the band: the 5 s timer starts again from zero.
    acts2 = run_constant(pi, -0.9, 501)
    assert np.all(acts2[:500] != 0.0) and acts2[500] == 0.0


def test_paper_pi_band_edge_and_interrupted_band() -> None:
    """The band is ±1 mm inclusive; one period outside restarts the 5 s count."""
    pi = PaperPI(dt=DT)
    acts = run_constant(pi, 1.0, 300)
    a, _ = pi.predict(obs_with_error(1.2))  # out of the band once
    assert float(a[0]) != 0.0
    acts = run_constant(pi, 1.0, 500)
    assert np.all(acts != 0.0)  # 300 + 500 periods inside, but not 500 in a row
    assert run_constant(pi, 1.0, 1)[0] == 0.0


def test_power_saving_disabled_with_infinite_delay() -> None:
    acts = run_constant(PaperPI(dt=DT, power_save_after_s=math.inf), 0.5, 1000)
    assert np.all(acts != 0.0)


@pytest.mark.parametrize(
    "dt",
    [
        0.001,
        0.002,
        0.005,
        0.01,
        0.02,
        0.025,
        0.05,
        0.1,
    ],
)
def test_power_saving_period_does_not_depend_on_round_off(dt: float) -> None:
    """The same rule at every control period: the PWM goes off on the first period
    after ``5 s / dt`` periods inside the band (as at the default dt = 0.01)."""
    pi = PaperPI(dt=dt)
    n = int(round(5.0 / dt))
    acts = run_constant(pi, 0.5, n + 1)
    first_off = int(np.flatnonzero(acts == 0.0)[0]) + 1 if np.any(acts == 0.0) else None
    assert first_off == n + 1


def test_episode_start_resets_the_integrator_and_the_timer() -> None:
    pi = PaperPI(dt=DT)
    first = run_constant(pi, 2.0, 1)[0]
    run_constant(pi, 2.0, 100)
    a, _ = pi.predict(obs_with_error(2.0), episode_start=np.array([True]))
    assert float(a[0]) == first == pytest.approx(expected_pi(2e-3, 1), rel=1e-6)
    # The power-saving timer too: 400 periods in band, reset, 400 more: still on.
    run_constant(pi, 0.5, 400)
    pi.predict(obs_with_error(0.5), episode_start=np.array([True]))
    assert np.all(run_constant(pi, 0.5, 400) != 0.0)


def test_batched_observations_match_separate_single_calls() -> None:
    errors_mm = [2.0, -0.5, 7.0]  # the second sleeps after 5 s
    batch_pi = PaperPI(dt=DT)
    singles = [PaperPI(dt=DT) for _ in errors_mm]
    batch_obs = np.stack([obs_with_error(e) for e in errors_mm])
    for step in range(520):
        starts = np.array([False, step == 300, False])
        a_batch, _ = batch_pi.predict(batch_obs, episode_start=starts)
        assert a_batch.shape == (3, 1)
        assert a_batch.dtype == np.float32
        for i, (pi, e) in enumerate(zip(singles, errors_mm, strict=True)):
            a_one, _ = pi.predict(obs_with_error(e), episode_start=np.array([bool(starts[i])]))
            assert a_one.shape == (1,)
            assert a_batch[i, 0] == a_one[0]


def test_predict_returns_the_state_it_was_given() -> None:
    sentinel = object()
    _, state = PaperPI(dt=DT).predict(obs_with_error(1.0), state=sentinel)
    assert state is sentinel


@pytest.mark.parametrize(
    ("kp", "ki", "name"),
    [(-1.0, 150.0, "kp_v_m"), (55.0, -0.1, "ki_v_m_s"), (math.nan, 1.0, "kp_v_m")],
)
def test_pi_controller_rejects_bad_gains_naming_the_gain(kp: float, ki: float, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        PIController(kp, ki, dt=DT)


def test_pi_controller_rejects_bad_dt() -> None:
    with pytest.raises(ValueError, match="dt"):
        PIController(1.0, 1.0, dt=0.0)


def test_pi_controller_without_integral_is_proportional() -> None:
    acts = run_constant(PIController(138.0, 0.0, dt=DT), 20.0, 20)
    np.testing.assert_allclose(acts, 138.0 * 0.02 / SUPPLY_V, rtol=1e-6)


# -------------------------------------------------------- deadzone compensation
@pytest.mark.parametrize("axis", ["x", "y", "z"])
@pytest.mark.parametrize("error_mm", [0.1, -0.2, 0.3125, 2.0, -5.0])
def test_deadzone_compensated_pi_adds_the_threshold_in_the_error_direction(
    axis: str, error_mm: float
) -> None:
    p = paper_axis(axis)
    ctrl = DeadzoneCompensatedPI(p, dt=DT)
    band = p.encoder_resolution_m  # default band: one encoder count
    assert ctrl.band_m == band
    e = error_mm * 1e-3
    acts = run_constant(ctrl, error_mm, 10)
    ramp = min(max(e / band, -1.0), 1.0)
    # The deadzone in the error's direction: the threshold is on the armature voltage,
    # the same both ways on every axis (the weight on z changes the speed, not it).
    offset = p.deadzone_v * ramp
    expected = [(KP * e + KI * e * DT * k + offset) / SUPPLY_V for k in range(1, 11)]
    np.testing.assert_allclose(acts, expected, rtol=1e-6)
    if axis == "z":
        # K3 g = R_a gamma m g / K_a, about 0.11 V for the 1.3 kg z carriage.
        assert p.gravity_v == pytest.approx(
            p.armature_resistance_ohm * p.gamma_m * 1.3 * 9.8 / p.torque_constant_n_m_a
        )
    else:
        assert p.gravity_v == 0.0


def test_deadzone_compensated_pi_custom_band_and_bad_band() -> None:
    p = paper_axis("z")
    ctrl = DeadzoneCompensatedPI(p, dt=DT, band_m=2e-3, ki_v_m_s=0.0)
    acts = run_constant(ctrl, 1.0, 3)  # half the band: half the compensation
    expected = (KP * 1e-3 + p.deadzone_v * 0.5) / SUPPLY_V  # ramp > 0
    np.testing.assert_allclose(acts, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="band_m"):
        DeadzoneCompensatedPI(p, dt=DT, band_m=0.0)


def test_deadzone_compensation_restarts_the_integral_when_the_error_changes_sign() -> None:
    """Documented: the integrator restarts when the error changes sign, so a wound-up
    integral of the old sign cannot cancel the compensation inside the deadzone; the
    compensation follows the error's direction."""
    p = paper_axis("z")
    ctrl = DeadzoneCompensatedPI(p, dt=DT, integrator_limit_v=4.0)
    run_constant(ctrl, 50.0, 300)  # integral at its +4 V limit
    e = -0.1e-3  # a small overshoot
    a, _ = ctrl.predict(obs_with_error(e * 1e3))
    pi_v = KP * e + KI * e * DT  # the integral restarted at e * dt
    ramp = e / p.encoder_resolution_m
    expected = pi_v + p.deadzone_v * ramp
    assert float(a[0]) == pytest.approx(expected / 13.8, rel=1e-6)
    assert float(a[0]) < 0  # it pushes back, against the old integral


def feedforward_alone(name: str, p: AxisParams, error_m: float) -> np.ndarray:
    """The action of controller ``name``'s deadzone feedforward alone (its feedback
    gains zeroed) for a first observation with error ``error_m``."""
    if name == "pi_ff":
        ctrl: Any = DeadzoneCompensatedPI(p, kp_v_m=0.0, ki_v_m_s=0.0, dt=DT)
    else:
        ctrl = make_controller(name, p, dt=DT)
        ctrl.gain = np.zeros_like(ctrl.gain)  # LQI: no state feedback, no integral
    action, _ = ctrl.predict(obs_with_error(error_m * 1e3), episode_start=np.array([True]))
    return np.asarray(action, dtype=np.float32)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
@pytest.mark.parametrize("name", ["pi_ff", "lqi"])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_feedforward_alone_leaves_the_deadzone_in_both_directions(
    axis: str, direction: float, name: str
) -> None:
    """From rest, one encoder count of error in either direction must move
    the carriage that way, on every axis, by the feedforward alone, through the env's
    float32 action. (The old ``+K3 g`` in both directions gave -4.89 V going down on
    z, inside the 5 V deadzone; an exact ``±deadzone_v`` rounded to float32 gave
    2.9999999 V on x.)"""
    p = paper_axis(axis)
    action = feedforward_alone(name, p, direction * p.encoder_resolution_m)
    assert np.sign(action[0]) == direction
    env = gym.make(ENV_ID, axis=axis, ir_noise=False, encoder="quadrature")
    _, info0 = env.reset(seed=0)
    _, _, _, _, info = env.step(action)
    assert abs(info["voltage_v"]) >= p.deadzone_v
    moved_m = info["true_position_m"] - info0["true_position_m"]
    assert np.sign(moved_m) == direction
    # It moves as fast as the plant's drive V - K3 g allows: at least a few counts.
    assert abs(moved_m) > p.encoder_resolution_m


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_the_feedforward_is_the_exact_threshold_of_the_plant(axis: str) -> None:
    """Every feedforward uses the plant's one inverse: ``±deadzone_v`` on the nominal
    axis, within the 2**-22 margin that survives the float32 action."""
    p = paper_axis(axis)
    for name in ("pi_ff", "lqi"):
        for d in (1.0, -1.0):
            volts = float(feedforward_alone(name, p, d * p.encoder_resolution_m)[0]) * SUPPLY_V
            assert volts == pytest.approx(d * p.deadzone_v, rel=1e-6)


def test_deadzone_compensated_pi_zero_error_gives_pure_pi() -> None:
    p = paper_axis("z")
    ctrl = DeadzoneCompensatedPI(p, dt=DT)
    run_constant(ctrl, 2.0, 10)
    a, _ = ctrl.predict(obs_with_error(0.0))
    assert float(a[0]) == pytest.approx(KI * 2e-3 * DT * 10 / SUPPLY_V, rel=1e-6)


# ------------------------------------------------------------------ tuned PI
def independent_loop(p: AxisParams, kp: float, ki: float, dt: float) -> control.TransferFunction:
    """PI * 1/(s (K2 s + K1)) * the sample-and-hold's dt/2 delay (1st-order Pade),
    built here from the paper's K1, K2 (not from baselines.models)."""
    num, den = control.pade(dt / 2, 1)
    plant = control.tf([1.0], [p.k2_v_s2_m, p.k1_v_s_m, 0.0])
    return control.tf([kp, ki], [1.0, 0.0]) * plant * control.tf(num, den)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_tuned_pi_has_the_paper_pi_phase_margin_and_a_higher_crossover(axis: str) -> None:
    p = paper_axis(axis)
    d = design_tuned_pi(p, DT)
    _, pm_paper, _, wc_paper = control.margin(independent_loop(p, KP, KI, DT))
    _, pm_tuned, _, wc_tuned = control.margin(independent_loop(p, d.kp_v_m, d.ki_v_m_s, DT))
    assert pm_tuned == pytest.approx(pm_paper, abs=1e-3)
    assert d.paper_phase_margin_deg == pytest.approx(pm_paper, abs=1e-6)
    assert d.phase_margin_deg == pytest.approx(pm_tuned, abs=1e-6)
    assert wc_tuned > 2.0 * wc_paper  # measured: about 4.6x on every axis
    assert d.crossover_rad_s == pytest.approx(wc_tuned, rel=1e-6)
    # Kp at the voltage limit for the default 50 mm step: 13.8 V / 0.05 m.
    assert d.kp_v_m == pytest.approx(p.supply_v / 0.05)
    assert d.ki_v_m_s > 0


def test_tuned_pi_custom_phase_margin_and_bad_step() -> None:
    p = paper_axis("z")
    d = design_tuned_pi(p, DT, phase_margin_deg=50.0)
    _, pm, _, _ = control.margin(independent_loop(p, d.kp_v_m, d.ki_v_m_s, DT))
    assert pm == pytest.approx(50.0, abs=1e-3)
    with pytest.raises(ValueError, match="step_m"):
        design_tuned_pi(p, DT, step_m=0.0)


# ------------------------------------------------------ predictors (unit level)
class Recorder:
    """An inner controller that records what it is shown and returns 0."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        self.seen.append(np.array(observation, dtype=np.float64, copy=True))
        return np.zeros(1, dtype=np.float32), state


@pytest.mark.parametrize("speed_m_s", [0.05, -0.1])
def test_predictive_controller_extrapolates_a_ramp_by_the_latency(speed_m_s: float) -> None:
    """A straight-line reference: the least-squares line is exact, so the inner
    controller sees the reference ``speed * latency`` ahead, once the 0.2 s window
    (20 periods) is full, and the unchanged reference before."""
    rec = Recorder()
    latency = 0.25
    ctrl = PredictiveController(rec, latency_s=latency, dt=DT)
    for k in range(40):
        ref_mm = speed_m_s * k * DT * 1e3
        ctrl.predict(obs_with_error(ref_mm - 1.0, encoder_mm=1.0))
    ahead_mm = speed_m_s * latency * 1e3
    for k, seen in enumerate(rec.seen):
        ref_mm = np.float32(speed_m_s * k * DT * 1e3)
        shift = ahead_mm if k >= 19 else 0.0
        assert seen[1] == pytest.approx(ref_mm + shift, abs=1e-4)
        assert seen[2] == pytest.approx(ref_mm - 1.0 + shift, abs=1e-4)
        assert seen[0] == pytest.approx(1.0)  # the encoder is not touched


def test_predictive_controller_clips_the_speed_and_is_transparent_at_zero_latency() -> None:
    """Documented: the fitted line's slope is clipped, and the line (through the
    window's mean) is extrapolated with the clipped slope. A 0.4 m/s ramp, clipped to
    0.25 m/s: the window mean lies 0.095 s behind the last sample (20 samples), so
    the prediction is last + (0.25 - 0.4) * 0.095 + 0.25 * latency."""
    rec = Recorder()
    latency = 0.25
    ctrl = PredictiveController(rec, latency_s=latency, dt=DT)
    v = 0.4
    for k in range(30):
        ctrl.predict(obs_with_error(v * k * DT * 1e3))
    last_mm = v * 29 * DT * 1e3
    expected_mm = last_mm + ((0.25 - v) * 0.095 + 0.25 * latency) * 1e3
    assert rec.seen[-1][1] == pytest.approx(expected_mm, abs=1e-3)
    # Zero latency: identical to the inner controller.
    a, b = PaperPI(dt=DT), PredictiveController(PaperPI(dt=DT), latency_s=0.0, dt=DT)
    for k in range(50):
        o = obs_with_error(5.0 * math.sin(0.1 * k))
        assert a.predict(o)[0][0] == b.predict(o)[0][0]
    with pytest.raises(ValueError, match="latency_s"):
        PredictiveController(rec, latency_s=-0.1, dt=DT)


def test_smith_predictor_without_delay_is_the_inner_controller() -> None:
    p = paper_axis("z")
    inner_a = DeadzoneCompensatedPI(p, dt=DT)
    smith = SmithPredictor(DeadzoneCompensatedPI(p, dt=DT), p, loop_latency_s=0.0, dt=DT)
    for k in range(100):
        o = obs_with_error(20.0 * math.sin(0.05 * k))
        assert inner_a.predict(o)[0][0] == smith.predict(o)[0][0]
    with pytest.raises(ValueError, match="loop_latency_s"):
        SmithPredictor(inner_a, p, loop_latency_s=-1.0, dt=DT)


def test_smith_predictor_corrects_by_the_model_in_flight() -> None:
    """With a 5-period delay and a constant full command, the inner controller is
    shown the encoder advanced by what the model moved in the last 5 periods."""
    p = paper_axis("z")

    class FullUp(Recorder):
        def predict(self, observation: np.ndarray, *args: Any, **kw: Any) -> tuple[Any, Any]:
            super().predict(observation)
            return np.ones(1, dtype=np.float32), None

    rec = FullUp()
    smith = SmithPredictor(rec, p, loop_latency_s=0.05, dt=DT)
    for _ in range(60):
        smith.predict(obs_with_error(10.0))
    # Steady speed of the model at 13.8 V less the weight: (V - K3 g) / K1.
    v = (p.supply_v - p.gravity_v) / p.k1_v_s_m
    correction_mm = float(rec.seen[-1][0])
    assert correction_mm == pytest.approx(v * 0.05 * 1e3, rel=2e-3)
    assert float(rec.seen[-1][2]) == pytest.approx(10.0 - correction_mm, abs=1e-4)
    assert float(rec.seen[0][0]) == 0.0  # nothing in flight before the first command


# ------------------------------------------------------------------ registry
def test_make_controller_rejects_unknown_names_listing_the_known_ones() -> None:
    with pytest.raises(ValueError, match="unknown controller") as exc:
        make_controller("pid_deluxe", paper_axis("z"), dt=DT)
    for name in CONTROLLERS:
        assert name in str(exc.value)


def test_registry_lists_the_documented_controllers() -> None:
    documented = {"paper_pi", "pi_ff", "tuned_pi", "lqi", "predictive", "smith_pi"}
    assert documented <= set(CONTROLLERS)
    for name, (factory, description) in CONTROLLERS.items():
        assert callable(factory) and description, name


@pytest.mark.parametrize("axis", ["x", "y", "z"])
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_runs_on_the_env(name: str, axis: str) -> None:
    env = gym.make(ENV_ID, axis=axis, command_latency_s=0.1, actuation_latency_s=0.02)
    ctrl = make_controller(
        name, paper_axis(axis), dt=DT, command_latency_s=0.1, loop_latency_s=0.02
    )
    obs, _ = env.reset(seed=3)
    start = np.array([True])
    for _ in range(200):
        action, _ = ctrl.predict(obs, episode_start=start)
        start = np.array([False])
        assert env.action_space.contains(action), (name, action)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    env.close()


# -------------------------------------------------------------- closed loop
def closed_loop(name: str, seed: int, duration_s: float, **env_kw: Any) -> Trajectory:
    kw: dict[str, Any] = {"axis": "z", "ir_camera": "ideal", "encoder": "quadrature"}
    kw.update(env_kw)
    ctrl = make_controller(
        name,
        paper_axis(kw["axis"]),
        dt=DT,
        command_latency_s=kw.get("command_latency_s", 0.0),
        loop_latency_s=kw.get("actuation_latency_s", 0.0) + kw.get("sensor_latency_s", 0.0),
    )
    tr = rollout(ctrl, seed=seed, duration_s=duration_s, **kw)
    assert not tr.terminated
    assert tr.t_s.size == int(round(duration_s / DT))
    return tr


def rms_mm(tr: Trajectory) -> float:
    return tracking_metrics(tr["surgeon_position_m"], tr["true_position_m"]).rms_m * 1e3


@pytest.mark.parametrize("seed", [0, 1])
def test_deadzone_compensation_beats_the_paper_pi_on_the_sine(seed: int) -> None:
    paper = closed_loop("paper_pi", seed, 10.0, reference="sine")
    ff = closed_loop("pi_ff", seed, 10.0, reference="sine")
    rms_paper, rms_ff = rms_mm(paper), rms_mm(ff)
    dz_paper = deadzone_time(paper.t_s, paper["surgeon_position_m"], paper["true_position_m"])
    dz_ff = deadzone_time(ff.t_s, ff["surgeon_position_m"], ff["true_position_m"])
    # Measured: RMS 92.1 vs 11.3 mm; deadzone 0.395 vs 0.018 s.
    assert rms_ff < 0.5 * rms_paper
    assert dz_ff < dz_paper - 0.1
    assert dz_paper > 0.2  # the paper PI really sticks at the reversals


def test_drift_quadrature_follows_the_true_position_single_channel_drifts() -> None:
    """[1] Table 2's protocol on the 41 s paper triangle (fast reversals): the
    quadrature count is always the nearest count of the true position (no accumulated
    error); the paper's single-channel encoder miscounts at the reversals."""
    res = paper_axis("z").encoder_resolution_m
    quad = closed_loop("tuned_pi", 0, 41.0, reference="triangle", encoder="quadrature")
    single = closed_loop("tuned_pi", 0, 41.0, reference="triangle", encoder="single_channel")

    true_q = quad["true_position_m"]
    count_err_q = drift_metrics(quantise(true_q, res), quad.encoder_m)
    assert count_err_q.offset_m == pytest.approx(0.0, abs=1e-9)  # float32 mm -> m
    np.testing.assert_allclose(quad.encoder_m, quantise(true_q, res), rtol=0, atol=1e-8)
    d_q = drift_metrics(true_q, quad.encoder_m)
    assert abs(d_q.offset_m) <= res / 2 + 1e-9
    assert d_q.distance_m > 4.0  # the paper's ~4.4 m of travel: the test really moved

    true_s = single["true_position_m"]
    count_err_s = drift_metrics(quantise(true_s, res), single.encoder_m).offset_m / res
    assert abs(count_err_s) >= 1.0 - 1e-6  # measured: 10 counts
    assert count_err_s == pytest.approx(round(count_err_s), abs=1e-4)  # whole counts
    d_s = drift_metrics(true_s, single.encoder_m)
    assert abs(d_s.offset_m) > res / 2
    assert abs(d_s.offset_m) > 5 * abs(d_q.offset_m)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_smith_predictor_beats_the_tuned_pi_with_actuation_latency(seed: int) -> None:
    # The smooth sum-of-sines surgeon: on minimum-jerk reaches at up to 0.25 m/s the
    # arm (0.26 m/s top speed) saturates and both controllers' errors grow alike.
    kw: dict[str, Any] = {"reference": "surgeon_sines", "actuation_latency_s": 0.05}
    tuned = rms_mm(closed_loop("tuned_pi", seed, 10.0, **kw))
    smith = rms_mm(closed_loop("smith_pi", seed, 10.0, **kw))
    # Measured: tuned 5.25-5.27 mm, smith 1.14-1.20 mm.
    assert smith < 0.5 * tuned


def test_prediction_beats_lqi_with_command_latency() -> None:
    kw: dict[str, Any] = {"reference": "surgeon_sines", "command_latency_s": 0.25}
    lqi = np.array([rms_mm(closed_loop("lqi", s, 10.0, **kw)) for s in (0, 1, 2)])
    pred = np.array([rms_mm(closed_loop("predictive", s, 10.0, **kw)) for s in (0, 1, 2)])
    # Measured: lqi 4.48 / 4.68 / 4.72 mm, predictive 2.43 / 3.85 / 3.57 mm.
    assert np.all(pred < lqi)
    assert pred.mean() < 0.9 * lqi.mean()


# ------------------------------------------------- the shared batch bookkeeping
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_a_batch_is_one_controller_per_env_with_its_own_episode_starts(name: str) -> None:
    """Every classic controller, batched over 3 envs, gives exactly what 3 copies give
    on single observations; an episode start resets only its own env (the base class
    ``BatchController`` and the brake hold this bookkeeping once)."""
    p = paper_axis("z")
    rng = np.random.default_rng(7)

    def make() -> Any:
        return make_controller(name, p, dt=DT, command_latency_s=0.1, loop_latency_s=0.03)

    batched, singles = make(), [make() for _ in range(3)]
    for k in range(120):
        obs = rng.normal(0.0, 4.0, size=(3, OBS_DIM)).astype(np.float32)
        starts = np.array([k == 0, k in (0, 50), k in (0, 90)])
        a_batch, _ = batched.predict(obs, episode_start=starts)
        assert a_batch.shape == (3, 1) and a_batch.dtype == np.float32
        for i, ctrl in enumerate(singles):
            a_one, _ = ctrl.predict(obs[i], episode_start=starts[i : i + 1])
            assert a_one.shape == (1,)
            assert a_one[0] == a_batch[i, 0]


def test_batch_controller_reset_rejects_an_empty_batch() -> None:
    with pytest.raises(ValueError, match="n_envs must be >= 1"):
        PaperPI(dt=DT).reset(0)


def test_the_paper_gains_live_in_the_parameters() -> None:
    """[1]'s Kp = 55 V/m and Ki = 150 V/(m.s), the 1 mm band and 5 s: one place,
    read by the paper's PI, the compensated PI's defaults and the tuned design."""
    from telesurg_env.params import PAPER_PI

    assert (PAPER_PI.kp_v_m, PAPER_PI.ki_v_m_s) == (KP, KI)
    assert (PAPER_PI.power_save_band_m, PAPER_PI.power_save_after_s) == (1e-3, 5.0)
    pi = PaperPI(dt=DT)
    assert (pi.kp_v_m, pi.ki_v_m_s, pi.power_save_band_m) == (KP, KI, 1e-3)
    ff = DeadzoneCompensatedPI(paper_axis("z"), dt=DT)
    assert (ff.kp_v_m, ff.ki_v_m_s) == (KP, KI)
