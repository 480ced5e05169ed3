"""Reference motions of the surgeon's forearm along one axis (metres, from 0 at t = 0).

Each reference is a small frozen dataclass; :meth:`Reference.realize` draws whatever is
random (only the surgeon-like motion is) from the env's ``np_random`` and returns a
function of time, evaluated vectorised on any time grid (IR frame times, control
instants, plots).

Includes the paper's drift waveforms ([1], Table 2): ``0.1 sin(2 pi 0.25 t)`` m for
68 s and ``0.1 tri(2 pi 0.375 t)`` m for 41 s, where ``tri`` is the unit triangle wave
in phase with ``sin`` (``tri(theta) = (2/pi) arcsin(sin theta)``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "REFERENCES",
    "Ramp",
    "Reference",
    "Sine",
    "Step",
    "Surgeon",
    "Triangle",
    "make_reference",
    "paper_drift_sine",
    "paper_drift_triangle",
]

TimeFunction = Callable[[np.ndarray], np.ndarray]

#: Largest reference excursion accepted (m): beyond the travel, well inside the
#: observation bounds (1000 mm).
MAX_REFERENCE_M = 1.0


@dataclass(frozen=True)
class Reference:
    """Base class of the reference motions."""

    kind: ClassVar[str] = ""

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        """A function ``t -> position (m)`` for one episode."""
        raise NotImplementedError

    def _positive(self, *names: str) -> None:
        for name in names:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{type(self).__name__}.{name} must be > 0, got {value!r}")

    def _finite(self, *names: str) -> None:
        for name in names:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value):
                raise ValueError(f"{type(self).__name__}.{name} must be finite, got {value!r}")

    def _within(self, name: str, bound: float) -> None:
        value = getattr(self, name)
        if abs(value) > bound:
            raise ValueError(
                f"{type(self).__name__}.{name} must be in [-{bound}, {bound}] m "
                f"(the arm's travel is ±0.2 m), got {value!r}"
            )


@dataclass(frozen=True)
class Step(Reference):
    """A step of ``amplitude_m`` at ``start_s``. The paper does not state the amplitude
    of its step response; 50 mm is our default."""

    kind: ClassVar[str] = "step"
    amplitude_m: float = 0.05
    start_s: float = 0.1

    def __post_init__(self) -> None:
        self._finite("amplitude_m", "start_s")
        self._within("amplitude_m", MAX_REFERENCE_M)

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        a, t0 = self.amplitude_m, self.start_s
        return lambda t: np.where(np.asarray(t) >= t0, a, 0.0)


@dataclass(frozen=True)
class Ramp(Reference):
    """A ramp of ``slope_m_s`` from ``start_s``, held once it reaches ``max_m``."""

    kind: ClassVar[str] = "ramp"
    slope_m_s: float = 0.05
    start_s: float = 0.1
    max_m: float = 0.15

    def __post_init__(self) -> None:
        self._finite("slope_m_s", "start_s")
        self._positive("max_m")
        self._within("max_m", MAX_REFERENCE_M)

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        s, t0, m = self.slope_m_s, self.start_s, self.max_m
        return lambda t: np.clip(s * np.maximum(np.asarray(t) - t0, 0.0), -m, m)


@dataclass(frozen=True)
class Sine(Reference):
    """``amplitude_m sin(2 pi frequency_hz t)``; default is the paper's drift sine."""

    kind: ClassVar[str] = "sine"
    amplitude_m: float = 0.1
    frequency_hz: float = 0.25

    def __post_init__(self) -> None:
        self._finite("amplitude_m")
        self._within("amplitude_m", MAX_REFERENCE_M)
        self._positive("frequency_hz")

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        a, w = self.amplitude_m, 2 * np.pi * self.frequency_hz
        return lambda t: a * np.sin(w * np.asarray(t))


@dataclass(frozen=True)
class Triangle(Reference):
    """``amplitude_m tri(2 pi frequency_hz t)``; default is the paper's drift triangle."""

    kind: ClassVar[str] = "triangle"
    amplitude_m: float = 0.1
    frequency_hz: float = 0.375

    def __post_init__(self) -> None:
        self._finite("amplitude_m")
        self._within("amplitude_m", MAX_REFERENCE_M)
        self._positive("frequency_hz")

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        a, f = self.amplitude_m, self.frequency_hz

        def tri(t: np.ndarray) -> np.ndarray:
            # Unit triangle in phase with sin: 0 at t=0, +1 at a quarter period.
            phase = (np.asarray(t) * f + 0.25) % 1.0
            return a * (1.0 - 4.0 * np.abs(phase - 0.5))

        return tri


@dataclass(frozen=True)
class Surgeon(Reference):
    """Surgeon-like forearm motion: smooth, band-limited, speed-limited, with tremor.

    The voluntary part is a sum of ``n_components`` sinusoids with frequencies drawn
    log-uniformly in ``[0.05, bandwidth_hz]``, amplitudes falling as ``1/f`` and
    random phases, scaled to an RMS of ``rms_m``, shifted to start at 0, faded in
    over the first ``fade_in_s`` (the arm starts at rest), and scaled down where a
    worst-case (all components in phase) bound says its speed could exceed
    ``max_speed_m_s`` (the paper assumes <= 0.25 m/s [1]) or its position
    ``max_abs_m``; the bound holds for any duration, so the realised RMS is often
    below ``rms_m``.
    Physiological tremor is added: a sinusoid at 8-12 Hz with amplitude
    ``tremor_amplitude_m`` (sub-millimetre) and a slow amplitude modulation.
    """

    kind: ClassVar[str] = "surgeon"
    rms_m: float = 0.04
    bandwidth_hz: float = 0.8
    n_components: int = 8
    max_speed_m_s: float = 0.2
    max_abs_m: float = 0.15
    tremor_amplitude_m: float = 3e-4
    fade_in_s: float = 1.0

    def __post_init__(self) -> None:
        self._positive("rms_m", "bandwidth_hz", "max_speed_m_s", "max_abs_m", "fade_in_s")
        self._within("max_abs_m", MAX_REFERENCE_M)
        if not 0 <= self.tremor_amplitude_m < 1e-3:
            raise ValueError("Surgeon.tremor_amplitude_m must be in [0, 1e-3) m (sub-millimetre)")
        if int(self.n_components) != self.n_components or self.n_components < 1:
            raise ValueError("Surgeon.n_components must be an integer >= 1")
        if self.max_speed_m_s > 0.25:
            raise ValueError("Surgeon.max_speed_m_s must be <= 0.25 m/s (the paper's assumption)")

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        n = int(self.n_components)
        freqs = np.exp(rng.uniform(np.log(0.05), np.log(self.bandwidth_hz), size=n))
        amps = rng.uniform(0.5, 1.0, size=n) / freqs
        phases = rng.uniform(0, 2 * np.pi, size=n)
        amps *= self.rms_m / np.sqrt(0.5 * np.sum(amps**2))
        tremor_f = rng.uniform(8.0, 12.0)
        tremor_phase = rng.uniform(0, 2 * np.pi)
        mod_phase = rng.uniform(0, 2 * np.pi)
        fade = self.fade_in_s
        tremor_a = self.tremor_amplitude_m

        def voluntary(t: np.ndarray) -> np.ndarray:
            t = np.asarray(t, dtype=np.float64)
            s = np.sin(2 * np.pi * freqs * t[..., None] + phases) - np.sin(phases)
            w = np.clip(t / fade, 0.0, 1.0)
            w = w * w * (3 - 2 * w)  # smoothstep fade-in
            # An explicit sum over the components (not a matrix product): the result at
            # each instant does not depend on how many instants are evaluated together.
            return w * np.sum(s * amps, axis=-1)

        # Scale so the speed limit and the travel hold for any duration, by the
        # triangle inequality: |x| <= sum 2 a_i, and |(w s)'| <= |w s'| + |w' s| with
        # |s'| <= S = sum 2 pi f_i a_i and, during the fade-in (tau = t / fade),
        # |w' s| <= 6 tau (1 - tau) / fade * S t <= 6 max(tau^2 (1 - tau)) S = (8/9) S.
        peak = 2.0 * float(np.sum(amps))
        speed = (1.0 + 8.0 / 9.0) * float(np.sum(2 * np.pi * freqs * amps))
        tremor_speed = 2 * np.pi * 12.0 * tremor_a * 1.3
        gain = min(
            1.0,
            (self.max_speed_m_s - tremor_speed) / max(speed, 1e-12),
            (self.max_abs_m - 1.3 * tremor_a) / max(peak, 1e-12),
        )

        def motion(t: np.ndarray) -> np.ndarray:
            t = np.asarray(t, dtype=np.float64)
            w = np.clip(t / fade, 0.0, 1.0)
            env = 1.0 + 0.3 * np.sin(2 * np.pi * 0.2 * t + mod_phase)
            tremor = tremor_a * w * env * np.sin(2 * np.pi * tremor_f * t + tremor_phase)
            return gain * voluntary(t) + tremor

        return motion


def paper_drift_sine() -> tuple[Sine, float]:
    """[1] Table 2: ``0.1 sin(2 pi 0.25 t)`` m, applied for 68 s."""
    return Sine(0.1, 0.25), 68.0


def paper_drift_triangle() -> tuple[Triangle, float]:
    """[1] Table 2: ``0.1 tri(2 pi 0.375 t)`` m, applied for 41 s."""
    return Triangle(0.1, 0.375), 41.0


REFERENCES: dict[str, type[Reference]] = {
    cls.kind: cls for cls in (Step, Ramp, Sine, Triangle, Surgeon)
}


def make_reference(spec: Reference | str | dict[str, Any]) -> Reference:
    """A reference from an instance, a kind name, or ``{"kind": ..., **params}``."""
    if isinstance(spec, Reference):
        return spec
    if isinstance(spec, str):
        spec = {"kind": spec}
    if not isinstance(spec, dict) or "kind" not in spec:
        raise TypeError(
            f"reference must be a Reference, one of {sorted(REFERENCES)} or a dict "
            f"with 'kind', got {spec!r}"
        )
    params = dict(spec)
    kind = params.pop("kind")
    if kind not in REFERENCES:
        raise ValueError(f"reference kind must be one of {sorted(REFERENCES)}, got {kind!r}")
    cls = REFERENCES[kind]
    allowed = {f.name for f in fields(cls)}
    unknown = set(params) - allowed
    if unknown:
        raise TypeError(
            f"unknown parameter(s) {sorted(unknown)} for reference {kind!r}; "
            f"allowed: {sorted(allowed)}"
        )
    return cls(**params)
