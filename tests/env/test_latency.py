"""Latency, jitter and packet loss on the three links (command, actuation, sensor).

Fixed latencies are whole multiples of ``dt`` in most cases here, so arrivals are
checked to the exact control step; the position checks use ``EXACT_M`` (round-off).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import EXACT_M, RES_YZ_M, fresh_rngs, make_env, quantise, step_response

from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived, piecewise_schedule
from telesurg_env.command import command_trace
from telesurg_env.params import paper_axis
from telesurg_env.references import Ramp

STEP_START_S = 0.1
STEP_MM = 50.0


# ------------------------------------------------------------------ command link
@pytest.mark.parametrize(
    ("dt", "latency"),
    [
        (0.01, 0.0),
        (0.01, 0.05),
        (0.01, 0.1),
        (0.01, 0.25),
        (0.01, 0.5),
        (0.001, 0.025),
        (0.001, 0.0),
        (0.001, 0.1),
    ],
)
def test_step_reference_arrives_exactly_latency_later(dt: float, latency: float) -> None:
    env = make_env(
        reference={"kind": "step", "amplitude_m": STEP_MM * 1e-3, "start_s": STEP_START_S},
        command_latency_s=latency,
        dt=dt,
    )
    obs, _ = env.reset(seed=0)
    received = [float(obs[1])]
    n = round((STEP_START_S + latency + 0.1) / dt)
    for _ in range(n):
        obs, _, _, _, info = env.step(np.array([0.0]))
        received.append(float(obs[1]))
    k_arrive = round((STEP_START_S + latency) / dt)
    assert all(r == 0.0 for r in received[:k_arrive])
    assert all(r == STEP_MM for r in received[k_arrive:])
    # The surgeon's own step is at 0.1 s, regardless of the link.
    assert info["surgeon_position_m"] == pytest.approx(STEP_MM * 1e-3)


@pytest.mark.parametrize("latency", [0.0, 0.025, 0.1])
def test_camera_frames_at_100_hz_with_1_ms_control(latency: float) -> None:
    """At dt = 1 ms the 100 Hz camera sends one frame every 10 control periods: the
    received reference is the pixel-rounded position at the newest frame time that is
    at least ``latency`` old."""
    env = make_env(
        dt=0.001, ir_camera="paper", ir_noise=False, reference="sine", command_latency_s=latency
    )
    env.reset(seed=0)
    res = 0.586e-3
    changes = 0
    prev = 0.0
    for k in range(1, 600):
        _, _, _, _, info = env.step(np.array([0.0]))
        t = k * 0.001
        if t < latency - 1e-12:
            expected = 0.0  # nothing arrived yet: the initial position is held
        else:
            frame_t = math.floor((t - latency) * 100.0 + 1e-9) / 100.0
            expected = quantise(0.1 * math.sin(2 * math.pi * 0.25 * frame_t), res)
        assert info["received_reference_m"] == pytest.approx(expected, abs=1e-12), k
        changes += info["received_reference_m"] != prev
        prev = info["received_reference_m"]
    assert 30 < changes <= 60  # at most one new value per 10 periods


def test_reference_history_is_the_received_reference_delayed() -> None:
    env = make_env(reference="sine", command_latency_s=0.05, ref_history=4)
    obs, _ = env.reset(seed=0)
    rec = [float(obs[1])]
    for _ in range(50):
        obs, _, _, _, _ = env.step(np.array([0.0]))
        rec.append(float(obs[1]))
        k = len(rec) - 1
        for h in range(1, 5):
            assert obs[2 + h] == np.float32(rec[max(k - h, 0)])
        assert obs[2] == pytest.approx(obs[1] - obs[0], abs=1e-3)


# ---------------------------------------------------------------- actuation link
def test_actuation_latency_delays_the_motion_exactly() -> None:
    p = paper_axis("z")
    env = make_env(actuation_latency_s=0.025)
    env.reset(seed=0)
    dt = env.unwrapped.dt
    for k in range(1, 10):
        _, _, _, _, info = env.step(np.array([1.0]))
        t = k * dt
        x_a, _ = step_response(p, p.supply_v, t - 0.025)
        assert info["true_position_m"] == pytest.approx(x_a, abs=EXACT_M)
        if t < 0.025:
            assert info["true_position_m"] == 0.0
    # Explicitly: at 30 ms it has moved for 5 ms.
    env.reset(seed=0)
    for _ in range(3):
        _, _, _, _, info = env.step(np.array([1.0]))
    assert info["true_position_m"] == pytest.approx(
        step_response(p, p.supply_v, 0.005)[0], abs=EXACT_M
    )
    assert info["true_position_m"] > 0


def test_actuation_latency_at_one_millisecond() -> None:
    p = paper_axis("z")
    env = make_env(actuation_latency_s=0.025, dt=0.001)
    env.reset(seed=0)
    for k in range(1, 40):
        _, _, _, _, info = env.step(np.array([1.0]))
        x_a, _ = step_response(p, p.supply_v, k * 0.001 - 0.025)
        assert info["true_position_m"] == pytest.approx(x_a, abs=EXACT_M)
        assert (info["true_position_m"] > 0) == (k > 25)


def test_transport_delay_effect_equals_actuation_latency() -> None:
    a = make_env(actuation_latency_s=0.025)
    b = make_env(effects=[{"name": "transport_delay", "delay_s": 0.025}])
    c = make_env(actuation_latency_s=0.01, effects=[{"name": "transport_delay", "delay_s": 0.015}])
    for env in (a, b, c):
        env.reset(seed=0)
    acts = [1.0] * 5 + [-0.7] * 5 + [0.4] * 5
    for act in acts:
        xs = [env.step(np.array([act]))[4]["true_position_m"] for env in (a, b, c)]
        assert xs[1] == pytest.approx(xs[0], abs=EXACT_M)
        assert xs[2] == pytest.approx(xs[0], abs=EXACT_M)


def test_voltage_step_in_the_middle_of_a_period_with_fractional_latency() -> None:
    """Latency 15 ms at dt 10 ms: each command takes effect half-way through the next
    period, so period k sees the old command for 5 ms and the new one for 5 ms."""
    p = paper_axis("x")
    env = make_env(axis="x", actuation_latency_s=0.015)
    env.reset(seed=0)
    acts = [1.0, 1.0, -1.0, -1.0, 0.5, 0.5, -0.3, 1.0]
    x, v = 0.0, 0.0
    held = 0.0  # before anything arrives the armature sees 0 V
    for k, act in enumerate(acts):
        _, _, _, _, info = env.step(np.array([act]))
        # Period [k dt, (k+1) dt): command k-2 for 5 ms (or 0), then command k-1.
        pieces = [(held, 0.005), (acts[k - 1] if k >= 1 else 0.0, 0.005)]
        for a_p, h in pieces:
            dx, v = step_response(p, a_p * p.supply_v, h, v0=v)
            x += dx
        held = acts[k - 1] if k >= 1 else 0.0
        assert info["true_position_m"] == pytest.approx(x, abs=EXACT_M)


# ------------------------------------------------------------------- sensor link
@pytest.mark.parametrize(
    ("dt", "latency"), [(0.01, 0.01), (0.01, 0.03), (0.01, 0.05), (0.001, 0.005)]
)
def test_sensor_latency_delays_the_encoder_by_whole_periods(dt: float, latency: float) -> None:
    env = make_env(sensor_latency_s=latency, dt=dt)
    obs, _ = env.reset(seed=0)
    lag = round(latency / dt)
    seen = [float(obs[0])]
    truth = [0.0]
    for _ in range(round((latency + 0.05) / dt)):
        obs, _, _, _, info = env.step(np.array([1.0]))
        seen.append(float(obs[0]))
        truth.append(quantise(info["true_position_m"], RES_YZ_M) * 1e3)
    for k in range(len(seen)):
        expected = truth[k - lag] if k >= lag else 0.0
        assert seen[k] == pytest.approx(expected, abs=1e-4)  # float32 mm
    assert max(seen) > 10 * RES_YZ_M * 1e3


# ------------------------------------------------------------- jitter and loss
def test_command_link_with_jitter_and_loss_holds_earlier_values() -> None:
    """A ramp makes every sent value unique, so the received value names its send
    time: it is never from the future (sent <= t - latency) and never goes back."""
    dt, lat = 0.01, 0.05
    ref = Ramp(slope_m_s=0.05, start_s=0.0, max_m=1.0)
    link = LinkParams(lat, 0.04, 0.3)
    trace = command_trace(ref, n_steps=500, dt=dt, camera=None, link=link, rngs=fresh_rngs(4))
    t = np.arange(501) * dt
    sent_idx = np.rint(trace.received_m / 0.05 / dt).astype(int)
    # Always exactly an earlier sample of the surgeon's motion.
    np.testing.assert_array_equal(trace.received_m, trace.surgeon_m[sent_idx])
    # Before the first packet can arrive the initial position (sample 0) is held.
    assert np.all(sent_idx[t < lat - 1e-12] == 0)
    assert np.all(sent_idx * dt <= np.maximum(t - lat, 0.0) + 1e-9 * dt)
    arrived = t >= lat + 0.04 + 1e-12
    assert np.all(np.diff(sent_idx) >= 0)
    # With 30 % loss and 40 ms jitter the value is sometimes held for several periods.
    held = np.diff(sent_idx) == 0
    assert held[arrived[1:]].mean() > 0.2


def test_env_received_reference_with_jitter_and_loss_is_an_earlier_value() -> None:
    env = make_env(
        reference={"kind": "ramp", "slope_m_s": 0.05, "start_s": 0.0, "max_m": 1.0},
        command_latency_s=0.03,
        command_jitter_s=0.03,
        command_loss_prob=0.25,
    )
    env.reset(seed=11)
    dt = env.unwrapped.dt
    surgeon = [0.0]
    last = -1
    for k in range(1, 300):
        _, _, _, _, info = env.step(np.array([0.0]))
        surgeon.append(info["surgeon_position_m"])
        j = round(info["received_reference_m"] / 0.05 / dt)
        assert 0 <= j <= max(k - 3, 0)  # sent at least the 30 ms latency earlier
        assert info["received_reference_m"] == pytest.approx(surgeon[j], abs=1e-15)
        assert j >= last
        last = j


def test_sensor_link_with_jitter_and_loss_shows_only_past_readings() -> None:
    """Loop jitter and loss act on both loop links. Driving one way, the quantised
    position never decreases, so a reading from further back is smaller: the reading
    must equal an earlier sample (not the current one: 10 ms latency) and never drop."""
    env = make_env(sensor_latency_s=0.01, loop_jitter_s=0.02, loop_loss_prob=0.3)
    env.reset(seed=5)
    past = [0.0]
    last = 0.0
    held = 0
    for k in range(1, 61):
        _, _, term, _, info = env.step(np.array([1.0]))
        assert not term
        past.append(quantise(info["true_position_m"], RES_YZ_M))
        r = float(env.unwrapped.sim.encoder_reading())
        assert any(abs(p - r) < 1e-12 for p in past[:k]), "not an earlier sample"
        assert r >= last - 1e-12  # never goes back in time
        held += r == last
        last = r
    assert past[-1] > past[len(past) // 2] > 0  # it moved
    assert held > 5  # loss and jitter made it hold values


def test_actuation_loss_holds_the_last_command() -> None:
    """Lossy actuation link without delay: each period the armature holds the newest
    command that arrived. The trajectory equals the chained analytic solution with
    those held commands, read from the schedule the link drew."""
    p = paper_axis("x")
    env = make_env(axis="x", loop_loss_prob=0.4)
    env.reset(seed=9)
    sim = env.unwrapped.sim
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, 80)
    x, v = 0.0, 0.0
    held_any = False
    for k, act in enumerate(acts):
        _, _, _, _, info = env.step(np.array([act]))
        durs, srcs = sim._dur[k], sim._src[k]
        for h, s in zip(durs, srcs, strict=True):
            if h <= 0:
                continue
            assert s <= k
            dx, v = step_response(p, (acts[s] if s >= 0 else 0.0) * p.supply_v, h, v0=v)
            x += dx
            held_any |= s < k
        assert math.fsum(durs) == pytest.approx(env.unwrapped.dt, abs=1e-12)
        assert info["true_position_m"] == pytest.approx(x, abs=EXACT_M)
    assert held_any


# ------------------------------------------------------------- channel primitives
def test_newest_arrived_hand_made() -> None:
    arrivals = np.array([0.5, 0.2, np.inf, 0.3])
    q = np.array([0.1, 0.2, 0.25, 0.3, 0.45, 0.6, 10.0])
    got = newest_arrived(arrivals, q, 1e-12)
    np.testing.assert_array_equal(got, [-1, 1, 1, 3, 3, 3, 3])


def test_newest_arrived_tolerance_counts_near_arrivals() -> None:
    arrivals = np.array([0.1 + 1e-13])
    assert newest_arrived(arrivals, np.array([0.1]), 1e-12)[0] == 0
    assert newest_arrived(arrivals, np.array([0.1]), 0.0)[0] == -1


def test_piecewise_schedule_hand_made() -> None:
    dt = 0.01
    # Packets sent at 0, 10, 20, 30 ms: 0 arrives at 4 ms, 1 at 26 ms (overtaken by 2,
    # which arrives at 22 ms), 3 is lost.
    arrivals = np.array([0.004, 0.026, 0.022, np.inf])
    durations, sources = piecewise_schedule(arrivals, dt, 4)
    np.testing.assert_allclose(durations.sum(axis=1), dt, rtol=0, atol=1e-15)
    pieces = [
        [(d, s) for d, s in zip(durations[k], sources[k], strict=True) if d > 0] for k in range(4)
    ]
    assert [s for _, s in pieces[0]] == [-1, 0]
    assert pieces[0][0][0] == pytest.approx(0.004, abs=1e-15)
    assert pieces[1] == [(pytest.approx(dt), 0)]
    assert [s for _, s in pieces[2]] == [0, 2]  # packet 1 arrives later but is older
    assert pieces[2][0][0] == pytest.approx(0.002, abs=1e-15)
    assert pieces[3] == [(pytest.approx(dt), 2)]


def test_piecewise_schedule_arrival_on_a_boundary_starts_the_period() -> None:
    dt = 0.01
    arrivals = np.arange(5) * dt + dt  # latency exactly one period
    durations, sources = piecewise_schedule(arrivals, dt, 5)
    np.testing.assert_allclose(durations.sum(axis=1), dt, rtol=0, atol=1e-15)
    assert np.all(durations[:, 1:] == 0.0)
    np.testing.assert_array_equal(sources[:, 0], [-1, 0, 1, 2, 3])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_piecewise_schedule_random_links_agree_with_newest_arrived(seed: int) -> None:
    dt, n = 0.01, 200
    rng = np.random.default_rng(seed)
    link = LinkParams(0.013, 0.035, 0.2)
    arrivals = draw_arrivals(np.arange(n) * dt, link, rng, rng)
    durations, sources = piecewise_schedule(arrivals, dt, n)
    np.testing.assert_allclose(durations.sum(axis=1), dt, rtol=0, atol=1e-14)
    assert np.all(durations >= 0)
    for k in range(n):
        start = k * dt
        for d, s in zip(durations[k], sources[k], strict=True):
            if d <= 0:
                continue
            mid = start + 0.5 * d
            assert s == newest_arrived(arrivals, np.array([mid]), 0.0)[0]
            assert s == -1 or arrivals[s] <= mid  # it has arrived: never from the future
            assert s == -1 or s * dt + link.latency_s <= mid
            start += d


def test_draw_arrivals_statistics() -> None:
    n = 200_000
    rng = np.random.default_rng(0)
    link = LinkParams(0.05, 0.02, 0.1)
    sends = np.arange(n) * 0.01
    arr = draw_arrivals(sends, link, rng, rng)
    lost = ~np.isfinite(arr)
    assert abs(lost.mean() - 0.1) < 5 * math.sqrt(0.09 / n)
    delay = (arr - sends)[~lost]
    assert delay.min() >= 0.05
    assert delay.max() <= 0.07
    assert delay.mean() == pytest.approx(0.06, abs=5 * 0.02 / math.sqrt(12 * delay.size))


def test_draw_arrivals_needs_generators() -> None:
    with pytest.raises(ValueError, match="generator"):
        draw_arrivals(np.arange(3.0), LinkParams(0.0, 0.01))
    with pytest.raises(ValueError, match="generator"):
        draw_arrivals(np.arange(3.0), LinkParams(0.0, 0.0, 0.5))


# --------------------------------------------- N command channels drawn together
@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"command_latency_s": 0.05},
        {
            "command_latency_s": 0.013,
            "command_jitter_s": 0.02,
            "command_loss_prob": 0.1,
            "ir_camera": {"outlier_prob": 0.02},
        },
        {"reference": "sine", "ir_camera": "ideal", "command_jitter_s": 0.005},
        {"reference": "surgeon_sines", "dt": 0.001},
    ],
    ids=["paper_camera", "latency", "jitter_loss_outliers", "ideal_sine", "camera_off_grid"],
)
def test_command_traces_drawn_together_equal_each_drawn_alone(kwargs: dict[str, object]) -> None:
    """The batched env's reset draws its copies' command channels together
    (``command_traces``); each row is exactly the single env's trace from that seed."""
    from gymnasium.utils import seeding

    from telesurg_env.command import command_traces, episode_command_trace
    from telesurg_env.config import AxisConfig
    from telesurg_env.streams import Streams

    cfg = AxisConfig(**kwargs)  # type: ignore[arg-type]
    seeds = [3, 4, 5, 11]
    n = 400
    surgeon, received = command_traces(
        cfg.reference,
        n_steps=n,
        dt=cfg.dt,
        camera=cfg.camera,
        link=cfg.command_link,
        rngs=[Streams(seeding.np_random(s)[0]).fresh() for s in seeds],
    )
    assert surgeon.shape == received.shape == (len(seeds), n + 1)
    for i, s in enumerate(seeds):
        alone = episode_command_trace(cfg, s, n)
        np.testing.assert_array_equal(surgeon[i], alone.surgeon_m)
        np.testing.assert_array_equal(received[i], alone.received_m)
    assert np.abs(received - surgeon).max() > 1e-4  # the channel did something
