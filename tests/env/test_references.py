"""Reference motions: the paper's drift waveforms ([1], Table 2) and the surgeon models."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy import signal

from telesurg_env.references import (
    MinimumJerkMotion,
    Ramp,
    Sine,
    Step,
    Surgeon,
    SurgeonSines,
    Triangle,
    make_reference,
    min_jerk,
    min_jerk_speed,
    paper_drift_sine,
    paper_drift_triangle,
)

FS_HZ = 1000.0  # the 1 ms grid of the checks
T60 = np.arange(0.0, 60.0, 1.0 / FS_HZ)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


# ------------------------------------------------------------- paper waveforms
def test_paper_drift_sine_values() -> None:
    ref, duration = paper_drift_sine()
    assert duration == 68.0
    f = ref.realize(rng())
    t = np.array([0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 1.0 / 3.0])
    expected = 0.1 * np.sin(2 * np.pi * 0.25 * t)
    np.testing.assert_allclose(f(t), expected, rtol=0, atol=1e-15)
    # Known values: peak at a quarter period (1 s), zero at 2 s, trough at 3 s.
    np.testing.assert_allclose(f(np.array([1.0, 2.0, 3.0])), [0.1, 0.0, -0.1], atol=1e-15)
    assert f(np.array([0.5]))[0] == pytest.approx(0.1 / np.sqrt(2), abs=1e-15)


def test_paper_drift_triangle_values() -> None:
    ref, duration = paper_drift_triangle()
    assert duration == 41.0
    f = ref.realize(rng())
    period = 1.0 / 0.375  # 8/3 s
    t = np.array([0.0, period / 8, period / 4, period / 2, 3 * period / 4, period, 1.0])
    np.testing.assert_allclose(f(t), [0.0, 0.05, 0.1, 0.0, -0.1, 0.0, 0.05], rtol=0, atol=1e-14)


def test_triangle_is_the_arcsin_of_sine_and_peaks_at_a_quarter_period() -> None:
    ref, duration = paper_drift_triangle()
    f = ref.realize(rng())
    t = np.linspace(0.0, duration, 400_001)
    theta = 2 * np.pi * 0.375 * t
    expected = 0.1 * (2 / np.pi) * np.arcsin(np.sin(theta))
    np.testing.assert_allclose(f(t), expected, rtol=0, atol=1e-9)
    x = f(t)
    h = t[1] - t[0]
    slope = 4 * 0.1 * 0.375  # 0.15 m/s between the corners
    assert x.max() == pytest.approx(0.1, abs=slope * h)
    assert x.min() == pytest.approx(-0.1, abs=slope * h)
    quarter = 0.25 / 0.375
    period = 1.0 / 0.375
    first = t < period / 2
    assert t[first][np.argmax(x[first])] == pytest.approx(quarter, abs=2 * h)
    # Exactly 0.1 at every quarter period, -0.1 at three quarters, over the 41 s.
    n = np.arange(15)
    np.testing.assert_allclose(f(quarter + n * period), 0.1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f(3 * quarter + n * period), -0.1, rtol=0, atol=1e-12)
    # Constant speed 4 A f = 0.15 m/s between the corners.
    speed = np.abs(np.diff(x)) / np.diff(t)
    assert speed.max() == pytest.approx(4 * 0.1 * 0.375, rel=1e-6)


def test_step_and_ramp() -> None:
    s = Step(amplitude_m=0.05, start_s=0.1).realize(rng())
    np.testing.assert_array_equal(s(np.array([0.0, 0.099, 0.1, 1.0])), [0.0, 0.0, 0.05, 0.05])
    r = Ramp(slope_m_s=0.05, start_s=0.1, max_m=0.15).realize(rng())
    np.testing.assert_allclose(r(np.array([0.0, 0.1, 1.1, 3.1, 10.0])), [0, 0, 0.05, 0.15, 0.15])
    down = Ramp(slope_m_s=-0.05, start_s=0.0, max_m=0.1).realize(rng())
    np.testing.assert_allclose(down(np.array([1.0, 10.0])), [-0.05, -0.1])


def test_make_reference_specs() -> None:
    assert make_reference("sine") == Sine()
    assert make_reference({"kind": "triangle", "frequency_hz": 1.0}) == Triangle(0.1, 1.0)
    assert make_reference(Step(0.02)) == Step(0.02)
    with pytest.raises(ValueError, match="kind"):
        make_reference("square")
    with pytest.raises(TypeError, match="bogus"):
        make_reference({"kind": "sine", "bogus": 1})
    with pytest.raises(ValueError, match="frequency_hz"):
        Sine(0.1, 0.0)


# ------------------------------------------------- surgeon_sines (the old one)
@pytest.mark.parametrize("seed", range(6))
def test_surgeon_sines_starts_at_zero_and_respects_the_speed_limit(seed: int) -> None:
    f = SurgeonSines().realize(rng(seed))
    x = f(T60)
    assert f(np.array([0.0]))[0] == 0.0
    speed = np.abs(np.diff(x)) * FS_HZ
    assert speed.max() < 0.25  # the paper's assumption, on a 1 ms grid over 60 s
    assert speed.max() <= SurgeonSines().max_speed_m_s * (1 + 1e-9)
    assert np.abs(x).max() <= SurgeonSines().max_abs_m
    assert np.abs(x).max() > 5e-3  # it is a real motion, not a flat line


def test_surgeon_sines_is_seeded() -> None:
    a = SurgeonSines().realize(rng(3))(T60[:5000])
    b = SurgeonSines().realize(rng(3))(T60[:5000])
    c = SurgeonSines().realize(rng(4))(T60[:5000])
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3


def test_surgeon_sines_is_a_function_of_time_only() -> None:
    """Evaluating on different grids gives the same values at the same times."""
    f = SurgeonSines().realize(rng(5))
    t = np.array([0.3, 1.7, 12.25])
    np.testing.assert_allclose(f(t), [f(np.array([ti]))[0] for ti in t], rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_surgeon_sines_tremor_is_sub_millimetre_at_8_to_12_hz(seed: int) -> None:
    f = SurgeonSines().realize(rng(seed))
    x = f(T60)
    sos = signal.butter(4, 5.0, "highpass", fs=FS_HZ, output="sos")
    hp = signal.sosfiltfilt(sos, x)[2000:-2000]  # after the fade-in, off the edges
    assert np.abs(hp).max() < 1e-3
    assert np.abs(hp).max() > 0.5 * SurgeonSines().tremor_amplitude_m  # the tremor is there
    freqs, power = signal.periodogram(hp, fs=FS_HZ)
    assert 8.0 <= freqs[np.argmax(power)] <= 12.0
    # The voluntary motion is low-pass: almost no energy above 5 Hz apart from tremor.
    lo = signal.sosfiltfilt(signal.butter(4, 2.0, "lowpass", fs=FS_HZ, output="sos"), x)
    assert np.std(lo) > 10 * np.std(hp)


def test_surgeon_sines_without_tremor_has_no_high_frequency_content() -> None:
    f = SurgeonSines(tremor_amplitude_m=0.0).realize(rng(1))
    x = f(T60)
    sos = signal.butter(4, 5.0, "highpass", fs=FS_HZ, output="sos")
    hp = signal.sosfiltfilt(sos, x)[2000:-2000]  # away from the filter's edges
    assert np.abs(hp).max() < 1e-6


@pytest.mark.parametrize(
    ("changes", "word"),
    [
        ({"max_speed_m_s": 0.3}, "max_speed_m_s"),
        ({"tremor_amplitude_m": 2e-3}, "tremor_amplitude_m"),
        ({"n_components": 2.5}, "n_components"),
        ({"rms_m": -0.01}, "rms_m"),
    ],
)
def test_surgeon_sines_validation(changes: dict[str, float], word: str) -> None:
    with pytest.raises(ValueError, match=word):
        SurgeonSines(**changes)  # type: ignore[arg-type]


# -------------------------------------------- surgeon (minimum-jerk, the default)
def test_the_default_surgeon_is_minimum_jerk_and_the_old_one_keeps_a_name() -> None:
    assert make_reference("surgeon") == Surgeon()
    assert make_reference("surgeon_sines") == SurgeonSines()
    assert isinstance(Surgeon().realize(rng()), MinimumJerkMotion)


def test_min_jerk_profile_is_analytic() -> None:
    """Flash and Hogan: 0 -> 1 with zero speed at both ends, the midpoint at tau = 1/2,
    a speed peak of 1.875 times the mean speed there."""
    tau = np.linspace(0.0, 1.0, 200_001)
    s = min_jerk(tau)
    assert s[0] == 0.0 and s[-1] == 1.0 and min_jerk(np.array(0.5)) == 0.5
    np.testing.assert_allclose(min_jerk(np.array([-1.0, 2.0])), [0.0, 1.0])
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-12)  # point symmetric
    np.testing.assert_allclose(np.gradient(s, tau), min_jerk_speed(tau), atol=1e-6)
    assert min_jerk_speed(tau).max() == pytest.approx(1.875, abs=1e-9)
    assert tau[np.argmax(min_jerk_speed(tau))] == pytest.approx(0.5, abs=1e-5)
    # A reach of D in T: position D/2 at T/2 and peak speed 1.875 D / T.
    d, t_reach = 0.12, 0.8
    t = np.linspace(0.0, t_reach, 80_001)
    x = d * min_jerk(t / t_reach)
    assert d * min_jerk(np.array(0.5)) == pytest.approx(d / 2)
    assert np.max(np.diff(x) / np.diff(t)) == pytest.approx(1.875 * d / t_reach, rel=1e-6)


def test_a_reach_table_rebuilds_the_voluntary_motion() -> None:
    m = Surgeon().realize(rng(11))
    r = m.reaches(30.0)
    np.testing.assert_allclose(m.voluntary(r.onset_s), r.start_m, atol=1e-15)
    np.testing.assert_allclose(m.voluntary(r.end_s), r.target_m, atol=1e-12)
    assert r.start_m[0] == 0.0 and np.all(r.onset_s[0] >= Surgeon().dwell_min_s)
    np.testing.assert_allclose(r.start_m[1:], r.target_m[:-1], atol=1e-15)


SEEDS = range(150)
T20 = np.arange(0.0, 20.0, 1.0 / FS_HZ)


@pytest.fixture(scope="module")
def many() -> list[tuple[MinimumJerkMotion, np.ndarray, np.ndarray]]:
    """(motion, voluntary, total) on a 1 ms grid over 20 s, per seed."""
    out = []
    for seed in SEEDS:
        m = Surgeon().realize(rng(seed))
        out.append((m, m.voluntary(T20), m(T20)))
    return out


def test_surgeon_speed_respects_the_papers_bound_and_reaches_it(many: list) -> None:
    """The whole motion (tremor included) stays under 0.25 m/s; the voluntary part
    under 0.25 m/s minus the tremor's own bound; and the bound is used, not a
    worst-case scaling far below it (the old model peaked at 0.058 m/s median)."""
    peaks, peaks_vol = [], []
    for m, vol, x in many:
        v_vol = np.abs(np.diff(vol)) * FS_HZ
        v = np.abs(np.diff(x)) * FS_HZ
        assert v_vol.max() <= m.voluntary_speed_bound_m_s * (1 + 1e-9)
        assert v.max() <= 0.25 * (1 + 1e-9)
        r = m.reaches(T20[-1])
        assert np.all(r.peak_speed_bound_m_s <= m.voluntary_speed_bound_m_s * (1 + 1e-12))
        assert 0.2 < m.voluntary_speed_bound_m_s < 0.245  # 6-24 mm/s of tremor speed
        peaks.append(v.max())
        peaks_vol.append(v_vol.max())
    assert np.median(peaks) > 0.17 and max(peaks) > 0.235


def test_surgeon_stays_in_its_target_range(many: list) -> None:
    lo, hi = Surgeon().target_range_m
    assert (lo, hi) == pytest.approx((-0.15, 0.15))
    for m, vol, x in many:
        assert vol.min() >= lo - 1e-15 and vol.max() <= hi + 1e-15
        assert np.abs(x).max() <= 0.15 + Surgeon().tremor_max_m
        r = m.reaches(T20[-1])
        assert np.all(np.abs(r.primary_m + r.correction_m) >= Surgeon().min_reach_m - 1e-15)
        assert np.all(r.dwell_s >= Surgeon().dwell_min_s - 1e-12)
        assert np.all(r.dwell_s <= Surgeon().dwell_max_s + 1e-12)


def test_surgeon_distributions(many: list) -> None:
    """Reaches, dwells and corrections in their stated ranges, with spread."""
    reaches = [m.reaches(T20[-1]) for m, _, _ in many]
    dwell = np.concatenate([r.dwell_s for r in reaches])
    length = np.concatenate([np.abs(r.target_m - r.start_m) for r in reaches])
    duration = np.concatenate([r.primary_s for r in reaches])
    corrected = np.concatenate([r.correction_m != 0 for r in reaches])
    assert dwell.mean() == pytest.approx(Surgeon().dwell_mean_s, rel=0.15)
    assert 0.05 < length.mean() < 0.15 and length.max() > 0.2
    assert duration.min() >= Surgeon().min_reach_s - 1e-12
    assert duration.max() <= Surgeon().max_reach_s + 1e-12
    assert corrected.mean() == pytest.approx(Surgeon().correction_prob, abs=0.07)
    assert not np.any(Surgeon(correction_prob=0.0).realize(rng(0)).reaches(60).correction_m)


@pytest.mark.parametrize("seed", range(4))
def test_surgeon_tremor_is_8_to_12_hz_and_a_tenth_to_three_tenths_of_a_mm(seed: int) -> None:
    m = Surgeon().realize(rng(seed))
    x = m(T60)
    tremor = x - m.voluntary(T60)  # the reference minus its smooth part
    freqs = np.fft.rfftfreq(tremor.size, 1.0 / FS_HZ)
    power = np.abs(np.fft.rfft(tremor * np.hanning(tremor.size))) ** 2
    assert 8.0 <= freqs[np.argmax(power)] <= 12.0
    band = (freqs >= 8.0) & (freqs <= 12.0)
    assert power[band].sum() > 0.99 * power.sum()
    # The envelope (a peak per half cycle) stays in [0.1, 0.3] mm and moves slowly.
    peaks = signal.find_peaks(np.abs(tremor))[0]
    env = np.abs(tremor)[peaks]
    assert env.max() <= 3e-4 + 1e-12
    assert np.percentile(env, 1) >= 0.95e-4  # the sampled peak is within 1 % of a crest
    assert env.max() - env.min() > 1e-5  # modulated
    assert m.tremor_mean_m - m.tremor_depth_m >= 1e-4 - 1e-15


def test_surgeon_is_seeded_and_a_function_of_time_only() -> None:
    a = Surgeon().realize(rng(3))(T60)
    b = Surgeon().realize(rng(3))(T60)
    c = Surgeon().realize(rng(4))(T60)
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-2
    f = Surgeon().realize(rng(5))
    t = np.array([0.3, 1.7, 12.25, 59.0])
    np.testing.assert_array_equal(f(t), [f(np.array([ti]))[0] for ti in t])
    # Drawn lazily: asking for a later time first leaves the earlier motion as it was.
    late = Surgeon().realize(rng(3))
    late(np.array([500.0]))
    np.testing.assert_array_equal(late(T60), a)
    assert a[0] == 0.0


def test_the_env_narrows_the_surgeon_to_its_axis_travel() -> None:
    short = Surgeon().for_travel(-0.03, 0.03)
    assert short.target_range_m == pytest.approx((-0.0225, 0.0225))
    assert Surgeon().for_travel(-0.5, 0.5) == Surgeon()
    x = short.realize(rng(0))(T60)
    assert np.abs(x).max() <= 0.0225 + 3e-4
    assert np.abs(x).max() > 0.01


@pytest.mark.parametrize(
    ("changes", "word"),
    [
        ({"max_speed_m_s": 0.3}, "max_speed_m_s"),
        ({"min_peak_speed_m_s": 0.24}, "min_peak_speed_m_s"),
        ({"tremor_max_m": 2e-3}, "tremor_max_m"),
        ({"tremor_min_m": 4e-4}, "tremor_min_m"),
        ({"correction_prob": 1.5}, "correction_prob"),
        ({"travel_m": (0.1, 0.2)}, "travel_m"),
        ({"travel_m": "wide"}, "travel_m"),
        ({"travel_fraction": 1.2}, "travel_fraction"),
        ({"min_reach_m": 0.2}, "min_reach_m"),
        ({"dwell_mean_s": 0.05}, "dwell_mean_s"),
        ({"min_reach_s": 4.0}, "min_reach_s"),
    ],
)
def test_surgeon_validation(changes: dict[str, Any], word: str) -> None:
    with pytest.raises(ValueError, match=word):
        Surgeon(**changes)


def test_single_and_batched_envs_draw_the_same_minimum_jerk_surgeon() -> None:
    """Copy i of the batched env reproduces the single env seeded ``seed + i``."""
    import gymnasium as gym

    import telesurg_env  # noqa: F401

    n = 300
    single = gym.make("TeleSurg/LeadScrew-v0", command_latency_s=0.1)
    assert single.unwrapped.config.reference == Surgeon()  # type: ignore[attr-defined]
    venv = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=2, max_episode_steps=n)
    venv.reset(seed=40)
    batched = np.array([venv.step(np.zeros((2, 1)))[4]["surgeon_position_m"] for _ in range(n)])
    for i in range(2):
        single.reset(seed=40 + i)
        own = [single.step(np.zeros(1))[4]["surgeon_position_m"] for _ in range(n)]
        np.testing.assert_array_equal(batched[:, i], own)
        expected = Surgeon().realize(_reference_stream(40 + i))(np.arange(1, n + 1) * 0.01)
        np.testing.assert_array_equal(own, expected)
    assert np.ptp(batched) > 1e-3


def _reference_stream(seed: int) -> np.random.Generator:
    from gymnasium.utils import seeding

    from telesurg_env.streams import Streams

    return Streams(seeding.np_random(seed)[0]).fresh()["reference"]


def test_surgeon_before_its_first_reach_is_at_rest() -> None:
    m = Surgeon().realize(rng(2))
    first = m.reaches(60.0).onset_s[0]
    fresh = Surgeon().realize(rng(2))
    t = np.linspace(0.0, first * 0.99, 50)
    np.testing.assert_array_equal(fresh.voluntary(t), 0.0)  # asked before any reach
    np.testing.assert_array_equal(fresh(np.arange(0.0, 60.0, 0.01)), m(np.arange(0.0, 60.0, 0.01)))


# ------------------------------------------------- N episodes drawn together
@pytest.mark.parametrize(
    "ref",
    [Surgeon(), Surgeon(correction_prob=1.0, dwell_mean_s=0.2), SurgeonSines(), Sine()],
    ids=["surgeon", "surgeon_always_corrected", "surgeon_sines", "sine"],
)
def test_episodes_drawn_together_equal_each_drawn_alone(ref: Any) -> None:
    """``realize_many`` (the batched env's reset) gives each episode exactly the motion
    ``realize`` gives it alone, on a first grid and on a longer second one (which makes
    the surgeon draw more reaches)."""
    seeds = range(6)
    short = np.arange(1001) * 0.01
    long = np.linspace(0.0, 73.3, 4099)
    many = ref.realize_many([rng(s) for s in seeds])
    rows_short, rows_long = many(short), many(long)
    assert rows_short.shape == (6, short.size) and rows_long.shape == (6, long.size)
    for i, s in enumerate(seeds):
        alone = ref.realize(rng(s))
        np.testing.assert_array_equal(rows_short[i], alone(short))
        np.testing.assert_array_equal(rows_long[i], alone(long))
    if ref.random:
        assert np.ptp(rows_long[0] - rows_long[1]) > 1e-2  # the episodes differ
    assert np.ptp(rows_long) > 1e-2  # and move


def test_reaches_drawn_together_equal_each_drawn_alone() -> None:
    """The reach tables too (the rows of the batch padded beyond their own count)."""
    from telesurg_env.references import _Reaching

    together = _Reaching(Surgeon(), [rng(s) for s in range(4)])
    together.cover(50.0)
    for s in range(4):
        alone = Surgeon().realize(rng(s)).reaches(50.0)  # those that start before 50 s
        mine = together.reaches(s)
        n = alone.onset_s.size
        assert n >= 16 and mine.onset_s.size >= n and mine.onset_s[n - 1] < 50.0
        for name in ("onset_s", "start_m", "primary_m", "primary_s", "correction_m", "end_s"):
            np.testing.assert_array_equal(getattr(mine, name)[:n], getattr(alone, name))


def test_surgeon_at_times_in_any_order_is_the_same_motion() -> None:
    """The compiled reach lookup walks forward while the times increase and bisects
    otherwise: times in any order (with some before the first reach between them,
    and a batch of episodes at once) give each time exactly its sorted value; nan
    stays nan, and an infinite time is a clear error (not an endless draw)."""
    from telesurg_env.references import _Reaching

    sorted_t = np.linspace(0.0, 30.0, 1500)
    order = np.random.default_rng(5).permutation(sorted_t.size)
    m = Surgeon(correction_prob=0.7).realize(rng(8))
    first = m.reaches(30.0).onset_s[0]
    assert np.any(sorted_t < first)  # some times fall before the first reach
    np.testing.assert_array_equal(m.voluntary(sorted_t[order]), m.voluntary(sorted_t)[order])
    np.testing.assert_array_equal(
        m(sorted_t[order].reshape(3, -1)), m(sorted_t)[order].reshape(3, -1)
    )
    together = _Reaching(Surgeon(), [rng(s) for s in range(4)])
    together.cover(30.0)
    np.testing.assert_array_equal(
        together.voluntary(slice(None), sorted_t[order]),
        together.voluntary(slice(None), sorted_t)[:, order],
    )
    odd = m.voluntary(np.array([5.0, np.nan, 2.0, -np.inf, 3.0]))
    assert np.isnan(odd[1]) and odd[3] == 0.0
    np.testing.assert_array_equal(odd[[0, 2, 4]], m.voluntary(np.array([5.0, 2.0, 3.0])))
    with pytest.raises(ValueError, match="finite"):
        m.voluntary(np.array([1.0, np.inf]))  # reaches drawn up to infinity: refused


def test_surgeon_motion_in_one_pass_is_reaches_plus_tremor_bit_for_bit() -> None:
    """The compiled pass that evaluates the whole motion (the reaches and the tremor
    together, as the batched env's reset does for every copy) gives exactly
    ``voluntary + tremor``, for one episode and for a batch, on the control grid and
    on odd times (before the first reach, nan, unsorted); and the tremor is there
    (the pass does not drop it)."""
    from telesurg_env.references import _Reaching

    t = np.arange(2001) * 0.005
    together = _Reaching(Surgeon(correction_prob=0.7), [rng(s) for s in range(6)])
    together.cover(float(t[-1]))
    every = slice(None)
    whole = together.motion(every, t)
    np.testing.assert_array_equal(whole, together.voluntary(every, t) + together.tremor(every, t))
    assert np.abs(whole - together.voluntary(every, t)).max() > 5e-5  # tremor included
    # The tremor is the documented a(t) sin(2 pi f t), a = mean + depth sin(2 pi f_mod t
    # + phase), here in numpy (the same operations in the same order: to the bit).
    r = together
    a = np.sin(2 * np.pi * r.modulation_hz[:, None] * t + r.mod_phase[:, None])
    a = a * r.tremor_depth_m[:, None] + r.tremor_mean_m[:, None]
    np.testing.assert_array_equal(
        together.tremor(every, t), a * np.sin(2 * np.pi * r.tremor_hz[:, None] * t)
    )
    fresh = _Reaching(Surgeon(), [rng(9)])  # no reach drawn yet: the tremor alone needs none
    assert fresh.tremor(0, np.array(0.0)) == 0.0 and np.isfinite(fresh.tremor(0, t)).all()
    m = Surgeon().realize(rng(3))
    odd = np.array([7.0, np.nan, 0.0, 3.5, 1e-3, 9.0, 2.0])
    np.testing.assert_array_equal(m(odd), m.voluntary(odd) + m.tremor(odd))
    np.testing.assert_array_equal(m(t), m.voluntary(t) + m.tremor(t))
    scalar = m(3.3)  # a scalar time gives a numpy float, as the sum of the parts did
    assert isinstance(scalar, float) and scalar == m.voluntary(3.3) + m.tremor(3.3)
    with pytest.raises(ValueError, match="1-D"):
        together.motion(every, t.reshape(-1, 1))
