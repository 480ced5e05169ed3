"""Reference motions: the paper's drift waveforms ([1], Table 2) and the surgeon model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from telesurg_env.references import (
    Ramp,
    Sine,
    Step,
    Surgeon,
    Triangle,
    make_reference,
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


# ------------------------------------------------------------------- surgeon
@pytest.mark.parametrize("seed", range(6))
def test_surgeon_starts_at_zero_and_respects_the_speed_limit(seed: int) -> None:
    f = Surgeon().realize(rng(seed))
    x = f(T60)
    assert f(np.array([0.0]))[0] == 0.0
    speed = np.abs(np.diff(x)) * FS_HZ
    assert speed.max() < 0.25  # the paper's assumption, on a 1 ms grid over 60 s
    assert speed.max() <= Surgeon().max_speed_m_s * (1 + 1e-9)
    assert np.abs(x).max() <= Surgeon().max_abs_m
    assert np.abs(x).max() > 5e-3  # it is a real motion, not a flat line


def test_surgeon_is_seeded() -> None:
    a = Surgeon().realize(rng(3))(T60[:5000])
    b = Surgeon().realize(rng(3))(T60[:5000])
    c = Surgeon().realize(rng(4))(T60[:5000])
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 1e-3


def test_surgeon_is_a_function_of_time_only() -> None:
    """Evaluating on different grids gives the same values at the same times."""
    f = Surgeon().realize(rng(5))
    t = np.array([0.3, 1.7, 12.25])
    np.testing.assert_allclose(f(t), [f(np.array([ti]))[0] for ti in t], rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_surgeon_tremor_is_sub_millimetre_at_8_to_12_hz(seed: int) -> None:
    f = Surgeon().realize(rng(seed))
    x = f(T60)
    sos = signal.butter(4, 5.0, "highpass", fs=FS_HZ, output="sos")
    hp = signal.sosfiltfilt(sos, x)[2000:-2000]  # after the fade-in, off the edges
    assert np.abs(hp).max() < 1e-3
    assert np.abs(hp).max() > 0.5 * Surgeon().tremor_amplitude_m  # the tremor is there
    freqs, power = signal.periodogram(hp, fs=FS_HZ)
    assert 8.0 <= freqs[np.argmax(power)] <= 12.0
    # The voluntary motion is low-pass: almost no energy above 5 Hz apart from tremor.
    lo = signal.sosfiltfilt(signal.butter(4, 2.0, "lowpass", fs=FS_HZ, output="sos"), x)
    assert np.std(lo) > 10 * np.std(hp)


def test_surgeon_without_tremor_has_no_high_frequency_content() -> None:
    f = Surgeon(tremor_amplitude_m=0.0).realize(rng(1))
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
def test_surgeon_validation(changes: dict[str, float], word: str) -> None:
    with pytest.raises(ValueError, match=word):
        Surgeon(**changes)  # type: ignore[arg-type]
