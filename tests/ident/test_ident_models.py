"""Unit tests of :mod:`telesurg_ident.models` against analytic answers: the dead-time
shift, the filtered and differentiated signals, the windows, the lag's exact increments,
the regression at the true structure (an exact model of the plant recovers its
constants to round-off), the conversion to physical parameters and back to the
simulator's effect plug-ins, and the validity rules.

Tolerances: "round-off" is 1e-9 relative (the regression is exact for the nominal
plant); the filtered derivatives of a smooth record are O(dt^2)."""

from __future__ import annotations

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

from telesurg_env.effects import EFFECTS, CoulombFriction
from telesurg_env.params import AxisParams, paper_axis
from telesurg_env.simulator import AxisSimulator
from telesurg_ident.data import DataError, Recording
from telesurg_ident.models import (
    FRICTION_KEYS,
    Fit,
    ModelSpec,
    _lstsq,
    _sse_shared,
    delayed,
    design,
    design_thresholds,
    effect_params,
    effects_of,
    evaluate,
    fit_model,
    lag_increments,
    physical,
    physically_valid,
    pins_gravity,
    positions_range,
    search_ranges,
    signals,
    simulated_travel,
    sse_thresholds,
)


# -------------------------------------------------------------------- delayed
def test_delayed_by_whole_samples_is_a_shift_with_zeros() -> None:
    s = np.arange(1.0, 7.0)
    np.testing.assert_array_equal(delayed(s, 0.0), s)
    np.testing.assert_array_equal(delayed(s, -1.0), s)  # no negative dead time
    np.testing.assert_array_equal(delayed(s, 2.0), [0, 0, 1, 2, 3, 4])
    np.testing.assert_array_equal(delayed(s, 10.0), np.zeros(6))


def test_delayed_by_a_fraction_mixes_the_two_neighbours_by_time() -> None:
    """A dead time of 1.25 samples: each sample holds the old input for a quarter of
    its length and the new one for three quarters, (1 - 0.25) s[k-1] + 0.25 s[k-2]."""
    s = np.array([4.0, 8.0, 16.0, 32.0])
    np.testing.assert_allclose(delayed(s, 1.25), [0.0, 3.0, 7.0, 14.0], rtol=1e-15)


# -------------------------------------------------------------------- signals
def ramp_recording(n: int = 2001, dt: float = 1e-3, v0: float = 0.05) -> Recording:
    t = np.arange(n) * dt
    return Recording(t=t, u=np.full(n, 7.0), x=0.01 + v0 * t, name="ramp")


#: Samples at each end of a record where the zero-phase filter's start-up transient
#: lives (its padding is shorter than the 50 Hz filter's memory at 1 kHz): measured,
#: the ramp's velocity is off by 4e-4 m/s at 20 samples, 3e-13 m/s at 200.
EDGE = 200


def test_signals_of_a_constant_speed_ramp() -> None:
    """On ``x = x0 + v0 t`` the zero-phase filter passes the line unchanged away from
    the record's ends, so the velocity is ``v0``, the acceleration 0, and the signals
    sit at the middle of each interval (the input of the interval, the last sample
    dropped)."""
    rec = ramp_recording()
    sig = signals(rec)
    assert sig.u.size == rec.n - 1 and sig.v.size == rec.n - 1
    np.testing.assert_array_equal(sig.u, rec.u[:-1])
    np.testing.assert_allclose(sig.t, (np.arange(rec.n - 1) + 0.5) * rec.dt, rtol=1e-12)
    mid = slice(EDGE, -EDGE)
    np.testing.assert_allclose(sig.v[mid], 0.05, rtol=1e-9)
    np.testing.assert_allclose(sig.a[mid], 0.0, atol=1e-6)
    np.testing.assert_allclose(sig.x[mid], 0.01 + 0.05 * sig.t[mid], rtol=1e-9)
    np.testing.assert_array_equal(sig.x_raw, rec.x)
    assert sig.window == 0 and sig.keep is None


def test_signals_windows_leave_out_the_settling_time_and_the_end_stops() -> None:
    rec = ramp_recording()  # 2 s at 1 kHz, 0.01 .. 0.11 m
    sig = signals(rec, window_s=0.05)
    assert sig.window == 50
    # The first window starts at the first multiple of the window after SETTLE_S (0.1 s).
    np.testing.assert_array_equal(sig.bounds, np.arange(100, rec.n, 50))
    # Window means of a per-interval signal: of k (the interval index) it is the middle.
    k = np.arange(rec.n - 1, dtype=float)
    np.testing.assert_allclose(sig.per_window(k), sig.bounds[:-1] + 24.5, rtol=1e-12)
    # A travel end at 0.1 m: the windows reaching within 0.5 mm of it are left out.
    cut = signals(rec, window_s=0.05, travel_m=(-0.2, 0.1))
    assert cut.keep is not None
    # A window's highest point is its end, x = 0.01 + 0.05 t: kept while t_end < 1.79 s.
    np.testing.assert_array_equal(cut.keep, cut.bounds[1:] * rec.dt < 1.79 - 1e-9)
    assert 0 < cut.keep.sum() < cut.keep.size
    assert cut.per_window(k).size == cut.keep.sum()


def test_signals_of_too_short_a_record_is_a_data_error() -> None:
    with pytest.raises(DataError, match="fewer than 4 windows"):
        signals(ramp_recording(n=150), window_s=0.05)


def test_positions_range_is_the_1st_to_99th_percentile() -> None:
    sig = signals(ramp_recording())
    lo, hi = positions_range(sig)
    assert lo == pytest.approx(np.percentile(sig.x, 1)) and hi == pytest.approx(
        np.percentile(sig.x, 99)
    )
    assert 0.01 < lo < hi < 0.11


# ----------------------------------------------------------- the lag, exactly
@pytest.mark.parametrize("tau_s", [1e-3, 3.5e-3, 2e-2])
def test_lag_increments_of_a_constant_drive_are_the_analytic_travel(tau_s: float) -> None:
    """``tau v' + v = c`` from rest: ``x(t) = c (t - tau (1 - exp(-t / tau)))``, so a
    window ``[t0, t1]`` travels exactly ``x(t1) - x(t0)``."""
    rec = ramp_recording()
    sig = signals(rec, window_s=0.05)
    c = 2.5
    cols = np.full((sig.u.size, 1), c)
    b = sig.bounds * rec.dt

    def x(t: np.ndarray) -> np.ndarray:
        return c * (t - tau_s * (1.0 - np.exp(-t / tau_s)))

    got = lag_increments(sig, tau_s, cols)[:, 0]
    np.testing.assert_allclose(got, x(b[1:]) - x(b[:-1]), rtol=1e-10)


def lag_by_sample(sig, tau_s: float, c: np.ndarray) -> np.ndarray:
    """The windows' travel of ``tau v' + v = c`` sample by sample (the reference for
    the window sums): ``v[k+1] = a v[k] + (1 - a) c[k]``, each sample travelling
    ``c dt + (v - c) tau (1 - a)``, from rest at sample 0."""
    a = math.exp(-sig.dt / tau_s)
    v, x = 0.0, np.zeros(c.size + 1)
    for k in range(c.size):
        x[k + 1] = x[k] + c[k] * sig.dt + (v - c[k]) * tau_s * (1.0 - a)
        v = a * v + (1.0 - a) * c[k]
    b = sig.bounds
    return x[b[1:]] - x[b[:-1]]


def test_lag_increments_of_any_column_are_the_sample_by_sample_lag() -> None:
    rec = ramp_recording()
    sig = signals(rec, window_s=0.05)
    cols = np.random.default_rng(3).normal(size=(sig.u.size, 3))
    got = lag_increments(sig, 4e-3, cols)
    for i in range(3):
        np.testing.assert_allclose(got[:, i], lag_by_sample(sig, 4e-3, cols[:, i]), rtol=1e-9)


@pytest.mark.parametrize("delay_s", [0.0, 0.006, 0.0234])
def test_the_compiled_drive_is_the_masked_delayed_input_through_the_lag(delay_s: float) -> None:
    """The drive column of :func:`design_thresholds` (compiled, all thresholds in one
    pass) against its definition written out: ``delayed(u * (|u| >= dz))`` through the
    sample-by-sample lag, for thresholds below, inside and above the input's range and
    with a dead time of whole and fractional samples."""
    rec = ramp_recording()
    sig = signals(rec, window_s=0.05)
    rng = np.random.default_rng(5)
    sig = replace(sig, u=rng.uniform(-6.0, 6.0, sig.u.size))
    spec = ModelSpec("paper", ("transport_delay",))
    theta = {"tau_s": 3e-3, "delay_s": delay_s, "deadzone_v": 0.0}
    dzs = [0.0, 1.3, 4.99, 7.0]
    d = delay_s / sig.dt
    _, xs, names = design_thresholds(sig, spec, theta, {"weight_back": 0.5}, d, dzs)
    assert names[0] == "inv_k1"
    for dz, x in zip(dzs, xs, strict=True):
        want = lag_by_sample(sig, 3e-3, delayed(sig.u * (np.abs(sig.u) >= dz), d))
        np.testing.assert_allclose(x[:, 0], want, rtol=1e-9, atol=1e-15)
    assert np.all(xs[-1][:, 0] == 0.0)  # above every sample: no drive at all


def test_the_shared_column_errors_are_least_squares_per_drive() -> None:
    """:func:`_sse_shared` (one projection for all drives) against one least-squares
    solve per drive, with a drive that is all zeros, a shared column that is all
    zeros (rank below its width) and no shared columns."""
    rng = np.random.default_rng(7)
    y = rng.normal(size=200)
    drives = rng.normal(size=(200, 3))
    drives[:, 1] = 0.0
    shared = rng.normal(size=(200, 3))
    shared[:, 2] = 0.0
    for sh in (shared, shared[:, :2], shared[:, :0]):
        want = [_lstsq(y, np.column_stack([drives[:, i], sh]))[1] for i in range(3)]
        np.testing.assert_allclose(_sse_shared(y, drives, sh), want, rtol=1e-10)


# ------------------------------------------------- the regression, on the plant
def one_mode(axis: str) -> AxisParams:
    """Axis ``axis`` with a frictionless thread (``mu = 0``): the screw's two modes
    (driving and back-driven, ``gamma`` and ``gamma_b``) coincide, so the plant is
    exactly the paper's single-mode state equation."""
    return paper_axis(axis).with_(thread_friction_coefficient=0.0)


def base_of(p: AxisParams) -> dict[str, float]:
    """What the identification knows of the axis beyond the data (as the Diagnoser's)."""
    return {
        "armature_resistance_ohm": p.armature_resistance_ohm,
        "back_emf_v_s_m": p.back_emf_v_s_rad / p.pitch_constant_m_rad,
        "weight_back": p.gamma_back_m / p.gamma_m,
    }


def plant_recording(
    p: AxisParams, axis: str, seed: int = 0, n: int = 3000, dt: float = 2e-3
) -> Recording:
    """The env's true motion (no sensor) under an open-loop multisine that crosses the
    deadzone both ways: ``u[k]`` is held over ``[t_k, t_k+1)``."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) * dt
    freqs, phases = np.array([0.7, 1.9, 4.3]), rng.uniform(0, 2 * np.pi, 3)
    u = 9.0 * np.sin(2 * np.pi * freqs[:, None] * t + phases[:, None]).sum(axis=0) / 2.0
    u = np.clip(u, -13.8, 13.8)
    env = gym.make(
        "TeleSurg/LeadScrew-v0",
        axis=axis,
        params=p,
        dt=dt,
        encoder="quadrature",
        ir_noise=False,
        max_episode_steps=n + 1,
        episode_s=(n + 1) * dt,
    )
    _, info = env.reset(seed=seed)
    x = [info["true_position_m"]]
    for k in range(n):
        _, _, term, _, info = env.step(np.array([u[k] / 13.8]))
        assert not term
        x.append(info["true_position_m"])
    return Recording(t=t, u=u, x=np.asarray(x), name=f"{axis}-multisine")


def test_the_paper_model_at_the_true_structure_recovers_the_plant_to_round_off() -> None:
    """Where the screw has one mode (``mu = 0``: see :func:`one_mode`) the paper's
    structure in position-increment form is the plant's exact solution (zero-order
    hold, deadzone): at the true threshold and time constant the least squares give K1
    and K2 = tau K1 of the axis to round-off, K3 g = 0 on the horizontal axis, with a
    zero residual; on another record (held out) too."""
    p = one_mode("x")
    rec = plant_recording(p, "x")
    assert np.abs(rec.u).max() > p.deadzone_v and np.mean(np.abs(rec.u) < p.deadzone_v) > 0.05
    sig = signals(rec, window_s=0.02)
    truth = {"deadzone_v": p.deadzone_v, "tau_s": p.time_constant_s}
    fit = fit_model(sig, ModelSpec("paper"), base_of(p), fixed=truth)
    assert fit.theta == truth
    phys = physical(fit.beta, "paper", fit.theta)
    assert phys.k1_v_s_m == pytest.approx(p.k1_v_s_m, rel=1e-9)
    assert phys.k2_v_s2_m == pytest.approx(p.k2_v_s2_m, rel=1e-9)
    assert phys.k3g_v == pytest.approx(0.0, abs=1e-9 * p.deadzone_v)
    travel = np.abs(np.diff(rec.x)).sum()
    assert fit.rms() < 1e-9 * travel
    assert fit.n == sig.bounds.size - 1 and fit.n_params == 2 + 2  # 2 amplitudes, 2 theta
    held_out = signals(plant_recording(p, "x", seed=1), window_s=0.02)
    sse, y, y_hat = evaluate(held_out, fit, base_of(p))
    assert math.sqrt(sse / y.size) < 1e-9 * np.abs(y).sum()
    np.testing.assert_allclose(y_hat, y, atol=1e-9 * np.abs(y).max())


@pytest.mark.parametrize(("axis", "rel"), [("x", 1e-3), ("z", 1e-2)])
def test_the_paper_model_approximates_the_self_locking_screw(axis: str, rel: float) -> None:
    """The paper's axes are self-locking (``gamma_b < 0``): braking and lowering run in
    the back-driven mode, whose K1 and K2 the single-mode structure does not have, so
    its K1 is an approximation (measured: 1e-4 low on x, 5e-3 low on z), still the
    plant's to ``rel``."""
    p = paper_axis(axis)
    assert p.self_locking
    sig = signals(plant_recording(p, axis), window_s=0.02)
    truth = {"deadzone_v": p.deadzone_v, "tau_s": p.time_constant_s}
    fit = fit_model(sig, ModelSpec("paper"), base_of(p), fixed=truth)
    assert physical(fit.beta, "paper", fit.theta).k1_v_s_m == pytest.approx(p.k1_v_s_m, rel=rel)


def test_the_time_constant_and_threshold_are_refined_beyond_the_grid() -> None:
    """Free threshold and time constant (grid, then the refinements): x's time constant
    (3.627 ms with a frictionless thread) is not a grid value (1.5-8 ms by 0.5 ms) and
    comes out within the bounded search's 1e-5 s tolerance (measured: 1.7e-6 s); the
    threshold comes out equivalent to the true 3 V, i.e. no recorded ``|u|`` lies
    between the two (the data cannot tell such thresholds apart: the deadzone acts
    through ``|u| >= dz`` only)."""
    p = one_mode("x")
    grid = np.arange(1.5e-3, 8.01e-3, 5e-4)
    assert np.min(np.abs(grid - p.time_constant_s)) > 0.1 * 5e-4
    sig = signals(plant_recording(p, "x"), window_s=0.02)
    fit = fit_model(sig, ModelSpec("paper"), base_of(p))
    assert fit.theta["tau_s"] == pytest.approx(p.time_constant_s, abs=1e-5)
    lo, hi = sorted((fit.theta["deadzone_v"], p.deadzone_v))
    assert not np.any((np.abs(sig.u) >= lo) & (np.abs(sig.u) < hi))
    assert physical(fit.beta, "paper", fit.theta).k1_v_s_m == pytest.approx(p.k1_v_s_m, rel=1e-4)


@pytest.mark.parametrize("delay_s", [0.0, 0.0234])
@pytest.mark.parametrize("pinned", [False, True])
def test_the_threshold_batch_is_the_design_at_each_threshold(delay_s: float, pinned: bool) -> None:
    """:func:`design_thresholds` (one lag pass for a batch of deadzone thresholds) gives
    each threshold's own design, with and without the model's motion, a pinned weight
    and a dead time; the grid search that uses it finds the grid's best threshold."""
    p = one_mode("z")
    rec = plant_recording(p, "z")
    sig = signals(rec, window_s=0.02)
    spec = ModelSpec("paper", ("coulomb_friction", "transport_delay"))
    theta = {"tau_s": 3.1e-3, "delay_s": delay_s, "deadzone_v": 5.0}
    if pinned:
        theta["gravity_v"] = p.gravity_v
    base = base_of(p)
    sim = AxisSimulator(p, dt=rec.dt, effects=[CoulombFriction(level_v=1.0)])
    moving = replace(sig, motion=sim.replay(sig.u, x0_m=float(rec.x[0])))
    dzs = [0.0, 2.5, 4.9, 5.0, 5.3, 7.9]
    for s_ in (sig, moving):
        y, xs, names = design_thresholds(s_, spec, theta, base, delay_s / rec.dt, dzs)
        assert xs.shape[0] == len(dzs)
        for dz, x in zip(dzs, xs, strict=True):
            y1, x1, n1 = design(replace(s_), spec, {**theta, "deadzone_v": dz}, base)
            assert n1 == names
            assert np.array_equal(y1, y)
            assert np.allclose(x1, x, rtol=1e-12, atol=1e-15)
        errs = sse_thresholds(s_, spec, theta, base, dzs)
        one = [
            _lstsq(*design(replace(s_), spec, {**theta, "deadzone_v": dz}, base)[:2])[1]
            for dz in dzs
        ]
        assert np.allclose(errs, one, rtol=1e-10)


def test_designs_from_a_signals_cache_are_those_of_fresh_signals() -> None:
    """A signals' cached pieces (the drives kept per time constant, dead time,
    thresholds, current limit and friction) give, call after call, exactly the design
    that the same signals with an empty cache give: each key holds everything its
    entry depends on. With and without the model's motion, through friction shapes that
    share drives (a band's centres and widths), a current limit and a dead time."""
    p = one_mode("z")
    rec = plant_recording(p, "z")
    sig = signals(rec, window_s=0.02)
    base = base_of(p)
    sim = AxisSimulator(p, dt=rec.dt, effects=[CoulombFriction(level_v=1.0)])
    moving = replace(sig, motion=sim.replay(sig.u, x0_m=float(rec.x[0])))
    band = ModelSpec("paper", ("position_dependent_friction",))
    calls = [
        (ModelSpec("paper"), {"tau_s": 3e-3}, 0.0, [4.9, 5.0]),
        (band, {"tau_s": 3e-3, "center_m": 0.01, "width_m": 0.02}, 0.0, [4.9, 5.0]),
        (band, {"tau_s": 3e-3, "center_m": 0.02, "width_m": 0.02}, 0.0, [4.9, 5.0]),
        (band, {"tau_s": 3e-3, "center_m": 0.02, "width_m": 0.04}, 0.0, [5.0]),
        (band, {"tau_s": 3.5e-3, "center_m": 0.02, "width_m": 0.04}, 0.0, [5.0]),
        (band, {"tau_s": 3.5e-3, "center_m": 0.02, "width_m": 0.04}, 12.0, [5.0]),
        (band, {"tau_s": 3.5e-3, "center_m": 0.02, "width_m": 0.04}, 12.4, [5.0]),
        (ModelSpec("paper", ("current_limit",)), {"tau_s": 3e-3, "limit_a": 4.0}, 0.0, [5.0]),
        (ModelSpec("paper", ("current_limit",)), {"tau_s": 3e-3, "limit_a": 6.0}, 0.0, [5.0]),
        (ModelSpec("paper"), {"tau_s": 3e-3}, 0.0, [4.9, 5.0]),
    ]
    for s_ in (sig, moving):
        for spec, theta, d, dzs in calls:
            th = {**theta, "deadzone_v": dzs[0]}
            y, xs, names = design_thresholds(s_, spec, th, base, d, dzs)
            y0, xs0, names0 = design_thresholds(replace(s_), spec, th, base, d, dzs)
            assert names == names0
            assert np.array_equal(y, y0)
            assert np.array_equal(xs, xs0), (spec.name, theta, d)


def test_the_paper_model_needs_windows_and_the_motion_for_simulated_travel() -> None:
    sig = signals(ramp_recording())
    with pytest.raises(ValueError, match="needs windowed signals"):
        design(sig, ModelSpec("paper"), {"deadzone_v": 5.0, "tau_s": 3e-3}, {})
    with pytest.raises(ValueError, match="needs signals with the model's motion"):
        simulated_travel(sig)


def test_the_linear_model_recovers_mass_damping_and_offset() -> None:
    """EMPS's ``F = M a + Fv v + offset`` on a smooth record (the force computed from
    the analytic derivatives at the interval midpoints). Away from the ends the design
    columns are the analytic ``a``, ``v`` and ``F`` (to the O(dt^2) of the differences)
    and they give M, Fv and the offset to 1e-4; over the whole record the filter's
    start-up transients at both ends (``EDGE``, up to 4.5 m/s^2 in ``a`` here) cost
    the fit up to 1 %."""
    dt, n = 1e-3, 4001
    t = np.arange(n) * dt
    w = 2 * np.pi * 1.3
    x = 0.05 * np.sin(w * t)
    tm = t + 0.5 * dt  # the interval's middle, where the signals sit
    v, a = 0.05 * w * np.cos(w * tm), -0.05 * w * w * np.sin(w * tm)
    m_kg, fv, off, gain = 2.0, 30.0, 1.5, 4.0
    u = (m_kg * a + fv * v + off) / gain
    rec = Recording(t=t, u=u, x=x, force_gain=gain, name="linear")
    sig = signals(rec)
    y, cols, names = design(sig, ModelSpec("linear"), {}, {})
    assert names == ["inertia", "damping", "offset"]
    mid = slice(EDGE, -EDGE)
    np.testing.assert_allclose(y[mid], gain * u[:-1][mid], rtol=1e-9)
    np.testing.assert_allclose(cols[mid, 0], a[:-1][mid], atol=1e-4)
    np.testing.assert_allclose(cols[mid, 1], v[:-1][mid], atol=1e-5)
    beta = np.linalg.lstsq(cols[mid], y[mid], rcond=None)[0]
    np.testing.assert_allclose(beta, [m_kg, fv, off], rtol=1e-4)
    fit = fit_model(sig, ModelSpec("linear"), {})
    phys = physical(fit.beta, "linear")
    assert phys.mass_kg == pytest.approx(m_kg, rel=1e-2)
    assert phys.viscous_n_s_m == pytest.approx(fv, rel=1e-2)
    assert phys.offset_n == pytest.approx(off, rel=1e-2)


# --------------------------------------------------- physical parameters, back
def test_physical_converts_the_paper_amplitudes() -> None:
    """``inv_k1 = 1/K1``, ``gravity_over_k1 = -K3g/K1``, friction columns ``-level/K1``;
    a pinned weight is taken as given; ``inv_k1 = 0`` is an infinite K1."""
    k1, tau, g, level = 250.0, 3.5e-3, 0.11, 1.5
    beta = {"inv_k1": 1 / k1, "gravity_over_k1": -g / k1, "level": -level / k1}
    out = physical(beta, "paper", {"tau_s": tau})
    assert out.k1_v_s_m == pytest.approx(k1, rel=1e-14)
    assert out.k2_v_s2_m == pytest.approx(tau * k1, rel=1e-14)
    assert out.k3g_v == pytest.approx(g, rel=1e-14)
    assert out.friction["level"] == pytest.approx(level, rel=1e-14)
    pinned = physical({"inv_k1": 1 / k1}, "paper", {"tau_s": tau, "gravity_v": 0.2})
    assert pinned.k3g_v == 0.2
    assert math.isnan(physical({"inv_k1": 1 / k1, "gravity_over_k1": 0.0}, "paper").k2_v_s2_m)
    assert physical({"inv_k1": 0.0, "gravity_over_k1": 0.0}, "paper").k1_v_s_m == math.inf
    lin = physical({"inertia": 2.0, "damping": 30.0, "offset": 1.0, "level": 0.7}, "linear")
    assert lin.as_dict() == {"M_kg": 2.0, "Fv_n_s_m": 30.0, "offset_n": 1.0, "level": 0.7}
    assert (lin.mass_kg, lin.viscous_n_s_m, lin.offset_n) == (2.0, 30.0, 1.0)


def coulomb_fit(level_v: float, k1: float = 250.0, tau: float = 3.5e-3) -> Fit:
    spec = ModelSpec("paper", ("coulomb_friction",))
    beta = {"inv_k1": 1 / k1, "gravity_over_k1": 0.0, "level": -level_v / k1}
    return Fit(spec, {"deadzone_v": 5.0, "tau_s": tau}, beta, {}, 0.0, 10, 5, list(beta))


def test_a_fitted_effect_goes_back_into_the_simulators_plug_in() -> None:
    f = coulomb_fit(1.5)
    assert effect_params("coulomb_friction", f) == {"level_v": pytest.approx(1.5, rel=1e-14)}
    (eff,) = effects_of(f)
    assert isinstance(eff, CoulombFriction) and eff.level_v == pytest.approx(1.5, rel=1e-14)
    # Amplitudes outside the plug-in's range are clipped to [0, 13.8 V].
    assert effects_of(coulomb_fit(-0.4))[0].level_v == 0.0  # type: ignore[attr-defined]
    assert effects_of(coulomb_fit(20.0))[0].level_v == 13.8  # type: ignore[attr-defined]


def test_physically_valid_needs_positive_friction_and_finite_positive_k1_k2() -> None:
    assert physically_valid(coulomb_fit(1.5))
    assert physically_valid(coulomb_fit(0.0))
    assert not physically_valid(coulomb_fit(-0.1))
    assert not physically_valid(coulomb_fit(1.5, k1=-250.0))
    assert not physically_valid(coulomb_fit(1.5, tau=0.0))  # K2 = 0


# ------------------------------------------------------------ structures
def test_model_spec_name_and_fit_rms() -> None:
    assert ModelSpec("paper").name == "nominal"
    assert ModelSpec("paper", ("coulomb_friction", "transport_delay")).name == (
        "coulomb_friction+transport_delay"
    )
    f = coulomb_fit(1.0)
    f.sse, f.n = 18.0, 2
    assert f.rms() == 3.0


def test_only_direction_dependent_friction_pins_the_weight_of_the_paper_model() -> None:
    """Direction-dependent friction and a weight that acts only while driven are one
    model: only then is the weight pinned (and only in the paper's structure)."""
    for name, cls in EFFECTS.items():
        assert pins_gravity(ModelSpec("paper", (name,))) == cls.direction_dependent
        assert not pins_gravity(ModelSpec("linear", (name,)))
    assert pins_gravity(ModelSpec("paper", ("asymmetric_friction",)))
    assert not pins_gravity(ModelSpec("paper"))
    assert set(FRICTION_KEYS) >= {"level", "positive", "negative"}


def test_search_ranges_are_the_effects_own() -> None:
    sig = signals(ramp_recording())
    spec = ModelSpec("paper", ("stribeck_friction", "transport_delay"))
    expected: dict[str, tuple[float, float]] = {}
    for name in spec.effects:
        expected.update(EFFECTS[name].search_ranges(positions_range(sig), sig.dt))
    assert search_ranges(spec, sig) == expected
    assert set(expected) == {"stribeck_velocity_m_s", "delay_s"}
    assert search_ranges(ModelSpec("paper"), sig) == {}
