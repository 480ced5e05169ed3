"""Scoring metrics (:mod:`telesurg.metrics`) on signals with known, analytic answers.

The step-response figures must be python-control's ``step_info`` definitions (10-90 %
rise time, 2 % settling time, overshoot in % of the final value), so they are checked
against ``control.step_info`` and against closed forms:

* first order ``1 - exp(-t/tau)``: rise time ``tau ln 9``, 2 % settling ``tau ln 50``,
  no overshoot;
* second order underdamped: overshoot ``exp(-zeta pi / sqrt(1 - zeta^2))``.

"Within one sample" is the resolution of a sampled signal: the tolerance is ``dt``.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from telesurg.metrics import (
    deadzone_time,
    drift_metrics,
    power_metrics,
    step_metrics,
    tracking_metrics,
)

DT = 1e-3  # sampling of the synthetic step responses (s)


def first_order(t: np.ndarray, tau: float) -> np.ndarray:
    """Unit first-order step response from t = 0."""
    return np.where(t >= 0, 1.0 - np.exp(-np.clip(t, 0, None) / tau), 0.0)


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``, 0 < zeta < 1."""
    tt = np.clip(t, 0, None)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1.0 - np.exp(-zeta * wn * tt) * (
        np.cos(wd * tt) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tt)
    )
    return np.where(t >= 0, y, 0.0)


def analytic_overshoot_pct(zeta: float) -> float:
    return 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


# ------------------------------------------------------------------ step_metrics
@pytest.mark.parametrize(("zeta", "wn"), [(0.2, 4.0), (0.3, 5.0), (0.5, 8.0), (0.7, 3.0)])
def test_second_order_overshoot_is_analytic_and_agrees_with_step_info(
    zeta: float, wn: float
) -> None:
    t = np.arange(0.0, 12.0 / (zeta * wn) + 1.0, DT)  # decayed to exp(-12) at the end
    y = second_order(t, zeta, wn)
    m = step_metrics(t, y, target_m=1.0)
    info = control.step_info(y, timepts=t, final_output=1.0)
    # Sampling the peak at 1 ms misses it by O((wd dt)^2): far below 1e-3 %.
    assert m.overshoot_pct == pytest.approx(analytic_overshoot_pct(zeta), abs=1e-3)
    assert m.overshoot_pct == pytest.approx(info["Overshoot"], rel=1e-12)
    assert m.rise_time_s == pytest.approx(info["RiseTime"], abs=1e-12)
    assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=1e-12)
    # The tail mean of a decayed response is the final value.
    assert m.final_value_m == pytest.approx(1.0, abs=1e-4)
    assert m.steady_state_error_m == pytest.approx(1.0 - m.final_value_m, abs=1e-15)


@pytest.mark.parametrize("tau", [0.05, 0.2, 0.41])
def test_first_order_rise_and_settling_are_analytic_within_one_sample(tau: float) -> None:
    t = np.arange(0.0, 12 * tau + 1.0, DT)
    y = first_order(t, tau)
    m = step_metrics(t, y, target_m=1.0)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), abs=DT)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), abs=DT)
    assert m.overshoot_pct == 0.0
    assert abs(m.steady_state_error_m) < 1e-4
    info = control.step_info(y, timepts=t, final_output=1.0)
    assert m.rise_time_s == pytest.approx(info["RiseTime"], abs=1e-12)
    assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=1e-12)


@pytest.mark.parametrize(
    ("initial", "target"), [(0.02, 0.07), (0.02, -0.03), (-0.1, -0.05), (0.0, 0.05)]
)
def test_step_metrics_rebased_on_step_time_and_initial_position(
    initial: float, target: float
) -> None:
    """A first-order step of ``target - initial`` starting at t = 0.5 s from
    ``initial``: the same figures as the unit response from t = 0 (up or down)."""
    tau, ts = 0.2, 0.5
    t = np.arange(0.0, 5.0, DT)
    size = target - initial
    y = initial + size * first_order(t - ts, tau)
    m = step_metrics(t, y, target_m=target, step_time_s=ts, initial_m=initial)
    assert m.rise_time_s == pytest.approx(tau * math.log(9), abs=DT)
    assert m.settling_time_s == pytest.approx(tau * math.log(50), abs=DT)
    assert m.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert m.final_value_m == pytest.approx(target, abs=1e-9)
    assert m.steady_state_error_m == pytest.approx(0.0, abs=1e-9)


def test_step_metrics_rebased_second_order_overshoot_is_relative_to_step_size() -> None:
    zeta, wn, ts, initial, target = 0.3, 6.0, 0.3, 0.01, 0.06
    t = np.arange(0.0, 8.0, DT)
    y = initial + (target - initial) * second_order(t - ts, zeta, wn)
    m = step_metrics(t, y, target_m=target, step_time_s=ts, initial_m=initial)
    # Not relative to the absolute position 0.06: relative to the 0.05 step.
    assert m.overshoot_pct == pytest.approx(analytic_overshoot_pct(zeta), abs=1e-3)


def test_steady_state_error_is_target_minus_tail_mean() -> None:
    """A response that settles 0.9 mm short of a 50 mm step."""
    t = np.arange(0.0, 5.0, DT)
    y = (0.05 - 0.9e-3) * first_order(t, 0.1)
    m = step_metrics(t, y, target_m=0.05, tail_s=0.5)
    assert m.steady_state_error_m == pytest.approx(0.9e-3, abs=1e-9)
    assert m.final_value_m == pytest.approx(0.05 - 0.9e-3, abs=1e-9)


def test_step_metrics_too_short_for_a_settled_tail() -> None:
    t = np.arange(0.0, 0.6, DT)
    y = first_order(t - 0.5, 0.1)
    with pytest.raises(ValueError, match="too short"):
        step_metrics(t, y, target_m=1.0, step_time_s=0.5, tail_s=0.5)
    # The step after the end of the signal.
    with pytest.raises(ValueError, match="too short"):
        step_metrics(t, y, target_m=1.0, step_time_s=2.0, tail_s=0.1)


def test_step_metrics_too_few_samples() -> None:
    with pytest.raises(ValueError, match="too short"):
        step_metrics(np.array([0.0, 1.0]), np.array([0.0, 1.0]), target_m=1.0)


def test_step_metrics_zero_step() -> None:
    t = np.arange(0.0, 2.0, DT)
    with pytest.raises(ValueError, match="zero step"):
        step_metrics(t, np.full_like(t, 0.03), target_m=0.03, initial_m=0.03)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_step_metrics_non_finite_input(bad: float) -> None:
    t = np.arange(0.0, 2.0, DT)
    y = first_order(t, 0.1)
    y[100] = bad
    with pytest.raises(ValueError, match="NaN"):
        step_metrics(t, y, target_m=1.0)
    t_bad = t.copy()
    t_bad[5] = bad
    with pytest.raises(ValueError, match="t_s"):
        step_metrics(t_bad, first_order(t, 0.1), target_m=1.0)


@pytest.mark.parametrize("kind", ["repeated", "decreasing"])
def test_step_metrics_non_increasing_time(kind: str) -> None:
    t = np.arange(0.0, 2.0, DT)
    if kind == "repeated":
        t[50] = t[49]
    else:
        t[50], t[51] = t[51], t[50]
    with pytest.raises(ValueError, match="strictly increasing"):
        step_metrics(t, first_order(t, 0.1), target_m=1.0)


def test_step_metrics_mismatched_lengths() -> None:
    t = np.arange(0.0, 2.0, DT)
    with pytest.raises(ValueError, match="samples"):
        step_metrics(t, first_order(t, 0.1)[:-1], target_m=1.0)


def test_step_metrics_rejects_2d_input() -> None:
    t = np.arange(0.0, 2.0, DT)
    with pytest.raises(ValueError, match="one-dimensional"):
        step_metrics(t, np.stack([t, t]), target_m=1.0)


# ----------------------------------------------------------------- deadzone_time
SINE_A_M = 0.1  # the paper's 0.1 m, 0.25 Hz sine: reversals every 2 s at t = 1, 3, 5...
SINE_F_HZ = 0.25
SAMPLE_S = 0.01


def held_sine(
    t: np.ndarray, holds_s: list[float], lag_s: float = 0.0, catch_up: float = 2.0
) -> np.ndarray:
    """The reference sine, delayed by ``lag_s``, held still for ``holds_s[k]`` at its
    k-th reversal and then catching up at ``catch_up`` times the reference's pace
    (a continuous time warp of the sine), so it is back on the sine before the next
    reversal. The held value is exactly constant."""
    u = t - lag_s
    half = 1.0 / (2 * SINE_F_HZ)
    s = u.copy()
    for k, hold in enumerate(holds_s):
        t_rev = half / 2 + k * half
        tau = u - t_rev
        in_hold = (tau >= 0) & (tau < hold)
        catch_len = hold / (catch_up - 1.0)
        in_catch = (tau >= hold) & (tau < hold + catch_len)
        s = np.where(in_hold, t_rev, s)
        s = np.where(in_catch, t_rev + catch_up * (tau - hold), s)
    return SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * s)


def sine_time(duration_s: float = 10.0) -> np.ndarray:
    return np.arange(int(round(duration_s / SAMPLE_S)) + 1) * SAMPLE_S


@pytest.mark.parametrize("hold", [0.1, 0.33, 0.5, 0.8])
def test_deadzone_time_of_a_sine_held_at_every_reversal(hold: float) -> None:
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    x = held_sine(t, [hold] * 5)
    assert deadzone_time(t, r, x) == pytest.approx(hold, abs=SAMPLE_S + 1e-9)


@pytest.mark.parametrize("lag", [0.05, 0.2])
def test_deadzone_time_of_a_lagging_response(lag: float) -> None:
    """The arm lags the reference, so its stop starts after the reference turns."""
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    x = held_sine(t, [0.33] * 5, lag_s=lag)
    assert deadzone_time(t, r, x) == pytest.approx(0.33, abs=SAMPLE_S + 1e-9)


def test_deadzone_time_skips_the_first_reversal_and_averages_the_rest() -> None:
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    holds = [0.9, 0.2, 0.3, 0.4, 0.5]  # reversals at 1, 3, 5, 7, 9 s
    x = held_sine(t, holds)
    assert deadzone_time(t, r, x) == pytest.approx(np.mean(holds[1:]), abs=SAMPLE_S + 1e-9)
    assert deadzone_time(t, r, x, skip_first=0) == pytest.approx(
        np.mean(holds), abs=SAMPLE_S + 1e-9
    )


def test_deadzone_time_counts_a_stop_that_starts_before_the_reversal() -> None:
    """The sine clipped at ``A cos(pi f D)``: still for D, centred on each reversal."""
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    hold = 0.4
    level = SINE_A_M * math.cos(math.pi * SINE_F_HZ * hold)
    x = np.clip(r, -level, level)
    assert deadzone_time(t, r, x) == pytest.approx(hold, abs=SAMPLE_S + 1e-9)


def test_deadzone_time_is_zero_for_a_response_that_never_stops() -> None:
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    # A perfect tracker: at a sampled reversal the slowest interval still moves
    # A (1 - cos(2 pi f dt)) / dt = 1.23 mm/s > the 1 mm/s stillness threshold.
    assert deadzone_time(t, r, r.copy()) == 0.0
    # A lagging perfect tracker, and one that drifts steadily.
    assert deadzone_time(t, r, held_sine(t, [], lag_s=0.2)) == 0.0
    assert deadzone_time(t, r, 0.05 * t) == 0.0


@pytest.mark.parametrize("ref", ["constant", "ramp"])
def test_deadzone_time_needs_a_reversing_reference(ref: str) -> None:
    t = sine_time()
    r = np.zeros_like(t) if ref == "constant" else 0.01 * t
    with pytest.raises(ValueError, match="reversal"):
        deadzone_time(t, r, np.zeros_like(t))


def test_deadzone_time_too_few_reversals_after_the_skipped_one() -> None:
    t = sine_time(2.0)  # one reversal (at 1 s), which is skipped
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    with pytest.raises(ValueError, match="reversal"):
        deadzone_time(t, r, r)


def test_deadzone_time_validates_inputs() -> None:
    t = sine_time()
    r = SINE_A_M * np.sin(2 * np.pi * SINE_F_HZ * t)
    with pytest.raises(ValueError, match="samples"):
        deadzone_time(t, r, r[:-1])
    x = r.copy()
    x[3] = math.nan
    with pytest.raises(ValueError, match="NaN"):
        deadzone_time(t, r, x)
    t2 = t.copy()
    t2[10] = t2[9]
    with pytest.raises(ValueError, match="strictly increasing"):
        deadzone_time(t2, r, r)


# ------------------------------------------------------------------ tracking
def test_tracking_metrics_rms_and_max() -> None:
    r = np.array([0.0, 1.0, 2.0, 3.0])
    x = np.array([0.0, 0.0, 4.0, 3.0])  # errors 0, 1, -2, 0
    m = tracking_metrics(r, x)
    assert m.rms_m == pytest.approx(math.sqrt(5.0 / 4.0), rel=1e-15)
    assert m.max_m == 2.0  # the largest |error|, whatever its sign


def test_tracking_metrics_of_a_sine_error() -> None:
    t = np.arange(0, 10000) / 10000
    e = 0.003 * np.sin(2 * np.pi * 5 * t)  # whole periods: RMS = A / sqrt 2
    m = tracking_metrics(e, np.zeros_like(e))
    assert m.rms_m == pytest.approx(0.003 / math.sqrt(2), rel=1e-9)
    assert m.max_m == pytest.approx(0.003, rel=1e-6)


def test_tracking_metrics_zero_for_perfect_tracking_and_validates() -> None:
    r = np.linspace(-0.1, 0.1, 50)
    assert tracking_metrics(r, r.copy()).rms_m == 0.0
    with pytest.raises(ValueError):
        tracking_metrics(r, r[:-1])
    with pytest.raises(ValueError):
        tracking_metrics(np.array([]), np.array([]))
    with pytest.raises(ValueError, match="NaN"):
        tracking_metrics(np.array([0.0, math.nan]), np.zeros(2))


# --------------------------------------------------------------------- drift
def test_drift_metrics_offset_distance_and_pct() -> None:
    true = np.array([0.0, 0.01, 0.03, 0.02, 0.025])
    enc = np.array([0.0, 0.01, 0.03, 0.02, 0.021])
    d = drift_metrics(true, enc)
    assert d.offset_m == pytest.approx(0.004, abs=1e-15)  # true - encoder, at the end
    assert d.distance_m == pytest.approx(0.01 + 0.02 + 0.01 + 0.005, abs=1e-15)
    assert d.offset_pct == pytest.approx(100 * 0.004 / 0.045, rel=1e-12)


def test_drift_metrics_negative_offset_and_only_the_end_counts() -> None:
    true = np.array([0.0, 0.1, 0.0, 0.1, 0.0])
    # The encoder was wrong in the middle but right at the end: no offset.
    assert drift_metrics(true, np.array([0.0, 0.2, -0.3, 0.5, 0.0])).offset_m == 0.0
    d = drift_metrics(true, np.array([0.0, 0.1, 0.0, 0.1, 0.002]))
    assert d.offset_m == pytest.approx(-0.002, abs=1e-15)
    assert d.distance_m == pytest.approx(0.4, abs=1e-15)
    assert d.offset_pct == pytest.approx(100 * 0.002 / 0.4, rel=1e-12)  # a magnitude


def test_drift_metrics_without_motion_and_validation() -> None:
    d = drift_metrics(np.zeros(5), np.full(5, 0.001))
    assert d.distance_m == 0.0
    assert d.offset_m == pytest.approx(-0.001)
    assert math.isnan(d.offset_pct)
    with pytest.raises(ValueError):
        drift_metrics(np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError):
        drift_metrics(np.zeros(1), np.zeros(1))


# --------------------------------------------------------------------- power
def test_power_metrics_sums_energy_and_finds_mean_and_peak() -> None:
    energy = np.array([1.0, 2.0, 3.0, 0.0])
    peak = np.array([10.0, 40.0, 30.0, 0.0])
    copper = np.array([0.1, 0.2, 0.3, 0.0])
    p = power_metrics(energy, peak, copper, dt_s=0.5)
    assert p.energy_j == pytest.approx(6.0)
    assert p.copper_loss_j == pytest.approx(0.6)
    assert p.mean_power_w == pytest.approx(6.0 / (4 * 0.5))  # energy / duration
    assert p.peak_power_w == 40.0


def test_power_metrics_of_a_constant_power() -> None:
    dt, watts, n = 0.01, 37.5, 300
    p = power_metrics(np.full(n, watts * dt), np.full(n, watts), np.zeros(n), dt_s=dt)
    assert p.mean_power_w == pytest.approx(watts, rel=1e-12)
    assert p.peak_power_w == watts
    assert p.energy_j == pytest.approx(watts * n * dt, rel=1e-12)


def test_power_metrics_validates() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        power_metrics(np.ones(3), np.ones(3), np.ones(3), dt_s=0.0)
    with pytest.raises(ValueError, match="NaN"):
        power_metrics(np.array([1.0, math.nan]), np.ones(2), np.ones(2), dt_s=0.01)
