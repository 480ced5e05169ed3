"""Reference motions of the surgeon's forearm along one axis (metres, from 0 at t = 0).

Each reference is a small frozen dataclass; :meth:`Reference.realize` draws whatever is
random (only the surgeon-like motion is) from the env's ``np_random`` and returns a
function of time, evaluated vectorised on any time grid (IR frame times, control
instants, plots).

The default surgeon (:class:`Surgeon`, ``"surgeon"``) makes minimum-jerk reaches
(Flash and Hogan 1985) with unpredictable onsets, corrective sub-movements and
physiological tremor; a sum-of-sinusoids surgeon is ``"surgeon_sines"``
(:class:`SurgeonSines`). See ``docs/references.md`` for the distributions.

Includes the paper's drift waveforms ([1], Table 2): ``0.1 sin(2 pi 0.25 t)`` m for
68 s and ``0.1 tri(2 pi 0.375 t)`` m for 41 s, where ``tri`` is the unit triangle wave
in phase with ``sin`` (``tri(theta) = (2/pi) arcsin(sin theta)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numba
import numpy as np

__all__ = [
    "REFERENCES",
    "MinimumJerkMotion",
    "Ramp",
    "Reaches",
    "Reference",
    "Sine",
    "Step",
    "Surgeon",
    "SurgeonSines",
    "Triangle",
    "make_reference",
    "min_jerk",
    "min_jerk_speed",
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
    #: Whether :meth:`realize` draws from its generator (a fixed waveform does not).
    random: ClassVar[bool] = False

    def realize(self, rng: np.random.Generator) -> TimeFunction:
        """A function ``t -> position (m)`` for one episode."""
        raise NotImplementedError

    def realize_many(self, rngs: Sequence[np.random.Generator]) -> TimeFunction:
        """N episodes at once: a function ``t`` (1-D) ``->`` positions of shape
        ``(N, t.size)``, row ``i`` exactly ``realize(rngs[i])(t)``."""
        motions = [self.realize(g) for g in rngs]

        def motion(t: np.ndarray) -> np.ndarray:
            return np.stack([np.asarray(f(t), dtype=np.float64) for f in motions])

        return motion

    def for_travel(self, travel_min_m: float, travel_max_m: float) -> Reference:
        """This reference fitted to an axis's travel (m); the envs call it with their
        axis's end stops. Most references are fixed waveforms and return themselves."""
        return self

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
class SurgeonSines(Reference):
    """The first surgeon model (``"surgeon_sines"``): a sum of fixed sinusoids, with tremor.

    Kept for comparison with earlier results; the default surgeon is now
    :class:`Surgeon` (minimum-jerk reaches). A sum of fixed sinusoids is, in
    principle, perfectly predictable from its history, and its worst-case speed
    scaling keeps it well below its bound: over 300 seeds its peak speed has a
    median of 0.058 m/s and a maximum of 0.093 m/s (``docs/references.md``).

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

    kind: ClassVar[str] = "surgeon_sines"
    random: ClassVar[bool] = True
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
            raise ValueError(
                "SurgeonSines.tremor_amplitude_m must be in [0, 1e-3) m (sub-millimetre)"
            )
        if int(self.n_components) != self.n_components or self.n_components < 1:
            raise ValueError("SurgeonSines.n_components must be an integer >= 1")
        if self.max_speed_m_s > 0.25:
            raise ValueError(
                "SurgeonSines.max_speed_m_s must be <= 0.25 m/s (the paper's assumption)"
            )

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


#: Peak of the minimum-jerk speed profile over its mean: ``max s'(tau) = 30/16`` at
#: ``tau = 1/2``, so a reach of ``D`` in ``T`` peaks at ``1.875 D / T`` ([2]).
MIN_JERK_PEAK_RATIO = 1.875
#: Physiological tremor band (Hz) [3].
TREMOR_BAND_HZ = (8.0, 12.0)
#: Band of the tremor's slow amplitude modulation (Hz).
TREMOR_MODULATION_HZ = (0.1, 0.5)
#: Uniform draws per reach (fixed, so a motion's first reaches never depend on how
#: many more are drawn: an episode can be extended with its past unchanged).
_DRAWS_PER_REACH = 8


def _clip_unit(tau: float) -> float:
    """One ``tau`` clipped to [0, 1] (compiled too: :func:`_voluntary_rows`)."""
    return min(max(tau, 0.0), 1.0)


def _unit(tau: Any) -> Any:
    """``tau`` clipped to [0, 1]: a float stays a float (one reach drawn alone), anything
    else becomes an array (the same values)."""
    if type(tau) is float:
        return _clip_unit(tau)
    return np.minimum(np.maximum(np.asarray(tau, dtype=np.float64), 0.0), 1.0)


def _profile(u: Any) -> Any:
    """The minimum-jerk profile at ``u`` in [0, 1]: the one definition, run by numpy on
    arrays (:func:`min_jerk`) and compiled on floats (:func:`_voluntary_rows`)."""
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


# numpy's error model: a division by zero gives inf or nan, as numpy's does (a time at
# infinity meets the padding's zero durations), instead of raising.
_clip_unit_compiled = numba.njit(cache=True, error_model="numpy")(_clip_unit)
_profile_compiled = numba.njit(cache=True, error_model="numpy")(_profile)


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk position profile ``10 tau^3 - 15 tau^4 + 6 tau^5`` of [2],
    clipped to 0 before the movement (``tau < 0``) and 1 after it (``tau > 1``).

    Examples
    --------
    >>> float(min_jerk(np.array(0.5)))
    0.5
    """
    return _profile(_unit(tau))


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _voluntary_rows(
    onset: np.ndarray,
    start: np.ndarray,
    primary: np.ndarray,
    primary_s: np.ndarray,
    correction_onset: np.ndarray,
    correction: np.ndarray,
    correction_s: np.ndarray,
    rows: np.ndarray,
    t: np.ndarray,
    out: np.ndarray,
    tremor: np.ndarray,
    reaches: bool,
) -> None:
    """``out[j, k]``: the reaches of episode ``rows[j]`` (the :class:`Reaches` columns,
    one table row per episode) at ``t[k]``, 0 before the first onset; each sample is
    the reach in progress (the last onset ``<= t[k]``), found by walking forward
    from the last one found while ``t`` increases, and by bisection otherwise.

    With a ``tremor`` table (one row per episode: ``2 pi`` times the modulation's
    frequency, its phase, the depth, the mean amplitude, ``2 pi`` times the tremor's
    frequency), each sample adds the tremor ``a(t) sin(2 pi f t)`` of
    :meth:`_Reaching.tremor`, in the same operations and order: the whole motion in one
    pass; with an empty one (0 columns), the reaches alone. Without ``reaches``, the
    tremor alone (the reach tables are not read: they may be empty). This is the one
    place the tremor is computed."""
    width = onset.shape[1]
    shake = tremor.shape[1] > 0
    for j in range(rows.size):
        r = rows[j]
        first = onset[r, 0] if reaches else 0.0
        i, found_at = 0, first  # reach 0 is the one in progress at its onset
        for k in range(t.size):
            tk = t[k]
            wave = 0.0
            if shake:
                # a = mean + depth sin(2 pi f_mod t + phase), then a sin(2 pi f t)
                a = tremor[r, 0] * tk
                a += tremor[r, 1]
                a = math.sin(a)
                a *= tremor[r, 2]
                a += tremor[r, 3]
                a *= math.sin(tremor[r, 4] * tk)
                wave = a
            if not reaches:
                out[j, k] = wave
                continue
            if tk < first:
                out[j, k] = 0.0 + wave if shake else 0.0
                continue
            if tk >= found_at:
                while i + 1 < width and onset[r, i + 1] <= tk:
                    i += 1
            else:  # earlier than the last sample placed, or nan
                i = np.searchsorted(onset[r], tk, side="right") - 1
            found_at = tk
            u1 = _clip_unit_compiled((tk - onset[r, i]) / primary_s[r, i])
            u2 = _clip_unit_compiled((tk - correction_onset[r, i]) / correction_s[r, i])
            x = (
                start[r, i]
                + primary[r, i] * _profile_compiled(u1)
                + correction[r, i] * _profile_compiled(u2)
            )
            out[j, k] = x + wave if shake else x


#: :func:`_voluntary_rows`'s tremor table for the reaches alone.
_NO_TREMOR = np.empty((1, 0))


def min_jerk_speed(tau: np.ndarray) -> np.ndarray:
    """``d/dtau`` of :func:`min_jerk`: ``30 tau^2 (1 - tau)^2`` in [0, 1], 0 outside."""
    u = _unit(tau)
    return 30.0 * u * u * (1.0 - u) ** 2


@dataclass(frozen=True)
class Reaches:
    """The voluntary motion of one episode as a table of minimum-jerk reaches.

    Reach ``i`` starts at ``onset_s[i]`` from ``start_m[i]`` and moves ``primary_m[i]``
    in ``primary_s[i]``; a corrective sub-movement of ``correction_m[i]`` (0 if none)
    starts at ``correction_onset_s[i]`` and lasts ``correction_s[i]``. The two add
    (superposition of sub-movements, as in [4]). The reach ends at ``end_s[i]``; the
    arm dwells at ``start_m[i + 1]`` until ``onset_s[i + 1]``.
    """

    onset_s: np.ndarray
    start_m: np.ndarray
    primary_m: np.ndarray
    primary_s: np.ndarray
    correction_onset_s: np.ndarray
    correction_m: np.ndarray
    correction_s: np.ndarray
    end_s: np.ndarray

    @property
    def target_m(self) -> np.ndarray:
        """Where each reach ends."""
        return self.start_m + self.primary_m + self.correction_m

    @property
    def dwell_s(self) -> np.ndarray:
        """The rest after each reach, before the next onset (one fewer than reaches)."""
        return self.onset_s[1:] - self.end_s[:-1]

    @property
    def peak_speed_bound_m_s(self) -> np.ndarray:
        """The bound each reach's speed respects by construction (m/s): the primary's
        ``1.875 |D| / T``, or with a correction of the same sign, its peak plus the
        primary's speed at the correction's onset (the primary only slows after it)."""
        p = MIN_JERK_PEAK_RATIO * np.abs(self.primary_m) / self.primary_s
        tau = (self.correction_onset_s - self.onset_s) / self.primary_s
        at_onset = np.abs(self.primary_m) / self.primary_s * min_jerk_speed(tau)
        c = MIN_JERK_PEAK_RATIO * np.abs(self.correction_m) / self.correction_s
        return np.maximum(p, at_onset + c)


class _ArrayOps:
    """Elementwise choices for the episodes' arrays (:func:`_reach` on N episodes)."""

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    where = staticmethod(np.where)


class _ScalarOps:
    """The same choices for one episode's floats (the single env's reset: no array
    overhead). Ties and results are those of :class:`_ArrayOps` (both return the first
    argument on a tie)."""

    maximum = staticmethod(max)
    minimum = staticmethod(min)

    @staticmethod
    def where(condition: Any, a: Any, b: Any) -> Any:
        return a if condition else b


def _dwell(s: Surgeon, u: Any, ops: Any = _ArrayOps) -> Any:
    """The dwells drawn from the uniforms ``u`` (one per episode)."""
    d = s.dwell_min_s - (s.dwell_mean_s - s.dwell_min_s) * np.log1p(-u)
    return ops.minimum(d, s.dwell_max_s)


def _reach(
    s: Surgeon, bounds: tuple[float, float], vmax: Any, x0: Any, t0: Any, u: Any, ops: Any
) -> tuple[tuple[Any, ...], Any, Any]:
    """The next reach from ``x0`` at ``t0`` (floats for one episode with
    :class:`_ScalarOps`, arrays for several with :class:`_ArrayOps`), drawn from the
    uniforms ``u`` (``u[k]``: the k-th of ``_DRAWS_PER_REACH``), under the voluntary
    speed bound ``vmax``, targets within ``bounds`` (:attr:`Surgeon.target_range_m`).
    Returns its :class:`Reaches` columns, in order, and where and when the next reach
    starts."""
    lo, hi = bounds
    m = s.min_reach_m
    # Target uniform over the range, at least min_reach_m away from here.
    left, right = ops.maximum(0.0, x0 - m - lo), ops.maximum(0.0, hi - x0 - m)
    v = u[0] * (left + right)
    target = ops.where(v < left, lo + v, x0 + m + (v - left))
    corrected = u[3] < s.correction_prob
    # The primary misses by up to correction_error of the reach; the corrective
    # sub-movement brings it to the target.
    miss = (2.0 * u[4] - 1.0) * s.correction_error * abs(target - x0)
    end = ops.where(corrected, ops.minimum(ops.maximum(target + miss, lo), hi), target)
    d1 = end - x0
    peak = s.min_peak_speed_m_s + u[1] * (vmax - s.min_peak_speed_m_s)
    t1 = ops.minimum(
        ops.maximum(MIN_JERK_PEAK_RATIO * abs(d1) / peak, s.min_reach_s), s.max_reach_s
    )
    t1 = ops.maximum(t1, MIN_JERK_PEAK_RATIO * abs(d1) / vmax)  # the bound holds exactly
    tau = 0.6 + 0.3 * u[5]
    left_speed = abs(d1) / t1 * min_jerk_speed(tau)
    d2 = ops.where(corrected, target - end, 0.0)
    t2 = ops.maximum(0.15 + 0.25 * u[6], MIN_JERK_PEAK_RATIO * abs(d2) / (vmax - left_speed))
    t2 = ops.where(corrected, t2, 1.0)
    c_on = ops.where(corrected, t0 + tau * t1, t0)
    end_s = ops.maximum(t0 + t1, c_on + t2)
    row = (t0, x0, d1, t1, c_on, d2, t2, end_s)
    return row, x0 + d1 + d2, end_s + _dwell(s, u[7], ops)


class _Reaching:
    """The random part of N episodes of :class:`Surgeon`, drawn together.

    Episode ``i`` draws from its own generator ``rngs[i]`` exactly what it would draw
    alone, in the same order: five uniforms for the tremor, one for the first dwell,
    then blocks of 16 reaches of ``_DRAWS_PER_REACH`` uniforms each, as far as the
    latest time asked for. Each reach follows from the one before it, so the episodes
    advance together, one reach at a time, as arrays; every episode's numbers are the
    same whether it is drawn alone (``N = 1``: :class:`MinimumJerkMotion`) or with
    others (:meth:`Surgeon.sample_many`).

    The reach tables have one row per episode; a row's reaches beyond its own count
    are padding (onset ``inf``, so no time ever falls in them).
    """

    def __init__(self, surgeon: Surgeon, rngs: Sequence[np.random.Generator]) -> None:
        s = self._s = surgeon
        self._rngs = list(rngs)
        self._bounds = surgeon.target_range_m
        f_lo, f_hi = TREMOR_BAND_HZ
        m_lo, m_hi = TREMOR_MODULATION_HZ
        a_lo, a_hi = s.tremor_min_m, s.tremor_max_m
        # Tremor first (a fixed number of draws), then the first dwell, then the reaches.
        u = np.array([g.random(5) for g in self._rngs]).reshape(-1, 5)
        self.tremor_hz = f_lo + (f_hi - f_lo) * u[:, 0]
        centre = a_lo + (a_hi - a_lo) * (0.25 + 0.5 * u[:, 1])
        self.tremor_mean_m = centre
        self.tremor_depth_m = np.minimum(centre - a_lo, a_hi - centre) * (0.5 + 0.5 * u[:, 2])
        self.modulation_hz = m_lo + (m_hi - m_lo) * u[:, 3]
        self.mod_phase = 2 * np.pi * u[:, 4]
        w, wm = 2 * np.pi * self.tremor_hz, 2 * np.pi * self.modulation_hz
        #: |d/dt a(t) sin(w t)| <= a_max w + |a'|_max (m/s).
        self.tremor_speed_bound_m_s = (centre + self.tremor_depth_m) * w + (
            self.tremor_depth_m * wm
        )
        #: The voluntary motion's bound: the whole motion stays under max_speed_m_s.
        self.voluntary_speed_bound_m_s = s.max_speed_m_s - self.tremor_speed_bound_m_s
        # The tremor's terms, one row per episode, for the compiled pass
        # (_voluntary_rows, which computes the tremor).
        self._tremor_table = np.column_stack(
            [
                2 * np.pi * self.modulation_hz,
                self.mod_phase,
                self.tremor_depth_m,
                self.tremor_mean_m,
                2 * np.pi * self.tremor_hz,
            ]
        )
        n = len(self._rngs)
        self._x = np.zeros(n)
        self._t = _dwell(s, np.array([g.random() for g in self._rngs]))
        #: Reaches drawn per episode.
        self.count = np.zeros(n, dtype=np.int64)
        self.tables = {f.name: np.empty((n, 0)) for f in fields(Reaches)}

    def cover(self, t_max: float) -> None:
        """Draw, per episode, blocks of reaches until one starts after ``t_max`` (s)."""
        if t_max == np.inf:
            raise ValueError("the surgeon's motion is drawn at finite times only, got t = inf")
        need = (self._t <= t_max) | (self.count == 0)
        while need.any():
            rows = np.flatnonzero(need)
            blocks = np.empty((rows.size, 16, _DRAWS_PER_REACH))
            for i, block in zip(rows, blocks, strict=True):
                self._rngs[i].random(out=block)  # the same numbers as size=(16, 8)
            width = int(self.count[rows].max()) + 16
            have = next(iter(self.tables.values())).shape[1]
            if width > have:
                for name, table in self.tables.items():
                    pad = np.full(
                        (table.shape[0], width - have), np.inf if name == "onset_s" else 0.0
                    )
                    self.tables[name] = np.concatenate([table, pad], axis=1)
            if rows.size == 1:
                self._draw_one(int(rows[0]), blocks[0])
            else:
                self._draw_rows(rows, blocks)
            self.count[rows] += 16
            need = self._t <= t_max

    def _draw_rows(self, rows: np.ndarray, blocks: np.ndarray) -> None:
        """A block of 16 reaches for each of the episodes ``rows``, as arrays."""
        vmax = self.voluntary_speed_bound_m_s[rows]
        x0, t0 = self._x[rows], self._t[rows]
        for j in range(16):
            row, x0, t0 = _reach(self._s, self._bounds, vmax, x0, t0, blocks[:, j].T, _ArrayOps)
            at = self.count[rows] + j
            for table, value in zip(self.tables.values(), row, strict=True):
                table[rows, at] = value
        self._x[rows], self._t[rows] = x0, t0

    def _draw_one(self, i: int, block: np.ndarray) -> None:
        """A block of 16 reaches for episode ``i`` alone, in floats."""
        vmax = float(self.voluntary_speed_bound_m_s[i])
        x0, t0 = float(self._x[i]), float(self._t[i])
        rows = []
        for u in block.tolist():  # Python floats: the same IEEE arithmetic
            row, x0, t0 = _reach(self._s, self._bounds, vmax, x0, t0, u, _ScalarOps)
            rows.append(row)
        start = int(self.count[i])
        for table, column in zip(self.tables.values(), zip(*rows, strict=True), strict=True):
            table[i, start : start + 16] = column
        self._x[i], self._t[i] = x0, t0

    def reaches(self, i: int) -> Reaches:
        """Episode ``i``'s reaches drawn so far."""
        n = int(self.count[i])
        return Reaches(**{name: table[i, :n].copy() for name, table in self.tables.items()})

    def voluntary(self, i: int | slice, t: np.ndarray) -> np.ndarray:
        """The minimum-jerk reaches of episode ``i`` at times ``t`` (any shape), or of
        the episodes ``i`` (a slice) at times ``t`` (1-D): one row each."""
        return self._evaluate(i, t, with_tremor=False)

    def tremor(self, i: int | slice, t: np.ndarray) -> np.ndarray:
        """Episode ``i``'s tremor at ``t`` (any shape), or the episodes ``i`` (a slice)
        at ``t`` (1-D, one row each): ``a(t) sin(2 pi f t)``."""
        return self._evaluate(i, t, with_tremor=True, with_reaches=False)

    def motion(self, i: int | slice, t: np.ndarray) -> np.ndarray:
        """:meth:`voluntary` plus :meth:`tremor`, bit for bit, in one compiled pass
        (no Python between the rows: the batched env's reset evaluates it on every
        copy's row)."""
        return self._evaluate(i, t, with_tremor=True)

    def _evaluate(
        self, i: int | slice, t: np.ndarray, with_tremor: bool, with_reaches: bool = True
    ) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        one = isinstance(i, (int, np.integer))
        if not one and t.ndim != 1:
            raise ValueError(f"several episodes are evaluated at 1-D times, got shape {t.shape}")
        rows = np.array([i]) if one else np.arange(self.count.size)[i]
        flat = np.ascontiguousarray(t.reshape(-1))
        out = np.empty((rows.size, flat.size))
        tab = self.tables
        _voluntary_rows(
            tab["onset_s"],
            tab["start_m"],
            tab["primary_m"],
            tab["primary_s"],
            tab["correction_onset_s"],
            tab["correction_m"],
            tab["correction_s"],
            rows,
            flat,
            out,
            self._tremor_table if with_tremor else _NO_TREMOR,
            with_reaches,
        )
        return out.reshape(t.shape) if one else out


class MinimumJerkMotion:
    """One episode of :class:`Surgeon`: ``motion(t)`` in metres, for any ``t >= 0``.

    Reaches are drawn lazily from the episode's generator, in order, as far as the
    latest time asked for; evaluation is analytic per reach (a function of time only,
    the same on any grid). ``voluntary(t)`` and ``tremor(t)`` are its two parts. N
    episodes at once, the same numbers: :meth:`Surgeon.sample_many`.
    """

    def __init__(self, surgeon: Surgeon, rng: np.random.Generator) -> None:
        self._r = r = _Reaching(surgeon, [rng])
        self.tremor_hz = float(r.tremor_hz[0])
        self.tremor_mean_m = float(r.tremor_mean_m[0])
        self.tremor_depth_m = float(r.tremor_depth_m[0])
        self.modulation_hz = float(r.modulation_hz[0])
        #: |d/dt a(t) sin(w t)| <= a_max w + |a'|_max (m/s).
        self.tremor_speed_bound_m_s = float(r.tremor_speed_bound_m_s[0])
        #: The voluntary motion's bound: the whole motion stays under max_speed_m_s.
        self.voluntary_speed_bound_m_s = float(r.voluntary_speed_bound_m_s[0])

    def reaches(self, t_end_s: float) -> Reaches:
        """The reaches that start before ``t_end_s`` (s)."""
        self._r.cover(t_end_s)
        r = self._r.reaches(0)
        n = int(np.searchsorted(r.onset_s, t_end_s, side="left"))
        return Reaches(**{f.name: getattr(r, f.name)[:n] for f in fields(Reaches)})

    def voluntary(self, t: np.ndarray) -> np.ndarray:
        """The sequence of minimum-jerk reaches at times ``t`` (s), in metres."""
        t = np.asarray(t, dtype=np.float64)
        if t.size == 0:
            return np.zeros_like(t)
        self._r.cover(float(np.max(t)))
        return self._r.voluntary(0, t)

    def tremor(self, t: np.ndarray) -> np.ndarray:
        """Physiological tremor at ``t`` (s): ``a(t) sin(2 pi f t)``, ``a`` slowly
        modulated within ``[tremor_min_m, tremor_max_m]``; 0 at ``t = 0``."""
        return self._r.tremor(0, np.asarray(t, dtype=np.float64))

    def __call__(self, t: np.ndarray) -> np.ndarray:
        """``voluntary(t) + tremor(t)`` (bit for bit, in one pass)."""
        t = np.asarray(t, dtype=np.float64)
        if t.size == 0:
            return np.zeros_like(t)
        self._r.cover(float(np.max(t)))
        x = self._r.motion(0, t)
        return x[()] if x.ndim == 0 else x  # a scalar time: a numpy float, as numpy's sum


@dataclass(frozen=True)
class Surgeon(Reference):
    """The surgeon's forearm (default reference): minimum-jerk reaches plus tremor.

    Human reaching is a sequence of minimum-jerk movements [2]: from rest at ``x0`` to
    ``x1`` in ``T``, ``x(t) = x0 + (x1 - x0)(10 tau^3 - 15 tau^4 + 6 tau^5)``,
    ``tau = (t - t0) / T``, whose speed peaks at ``1.875 |x1 - x0| / T`` mid-way. Each
    episode draws, from the env's ``np_random``:

    * targets uniform in the middle ``travel_fraction`` of ``travel_m`` (the env
      narrows ``travel_m`` to its axis's travel), at least ``min_reach_m`` from the
      current position;
    * a peak speed uniform in ``[min_peak_speed_m_s, v_vol]`` per reach, hence its
      duration ``1.875 D / v``, kept within ``[min_reach_s, max_reach_s]`` and never
      shorter than ``1.875 D / v_vol``;
    * dwells of ``dwell_min_s`` plus an exponential (memoryless: the next onset
      cannot be predicted from how long the arm has rested), mean ``dwell_mean_s``,
      capped at ``dwell_max_s``, including the first one from ``t = 0``;
    * with probability ``correction_prob``, a primary movement that misses by up to
      ``correction_error`` of the reach, and a corrective minimum-jerk sub-movement
      (0.15-0.4 s) to the target, starting at 60-90 % of the primary [4];
    * physiological tremor [3]: ``a(t) sin(2 pi f t)``, ``f`` uniform in 8-12 Hz,
      ``a(t)`` within ``[tremor_min_m, tremor_max_m]``, modulated at 0.1-0.5 Hz.

    The speed bound holds exactly: the whole motion's speed never exceeds
    ``max_speed_m_s`` (the paper's 0.25 m/s [1]). The voluntary part's bound is
    ``v_vol = max_speed_m_s - `` the tremor's bound (``a_max 2 pi f + |a'|_max``, 12-24
    mm/s), and each corrective sub-movement is slow enough that the two sub-movements'
    speeds add to at most ``v_vol``. The motion starts at rest at 0 and stays within
    the target range plus the tremor.

    References
    ----------
    .. [2] T. Flash and N. Hogan, "The coordination of arm movements: an
       experimentally confirmed mathematical model", J. Neurosci. 5(7), 1985.
    .. [3] R. J. Elble and W. C. Koller, *Tremor*, Johns Hopkins, 1990 (physiological
       tremor, 8-12 Hz, sub-millimetre at the hand).
    .. [4] T. E. Milner, "A model for the generation of movements requiring endpoint
       precision", Neuroscience 49(2), 1992 (overlapping corrective sub-movements).
    """

    kind: ClassVar[str] = "surgeon"
    random: ClassVar[bool] = True
    max_speed_m_s: float = 0.25
    min_peak_speed_m_s: float = 0.03
    travel_m: tuple[float, float] = (-0.2, 0.2)
    travel_fraction: float = 0.75
    min_reach_m: float = 0.01
    min_reach_s: float = 0.3
    max_reach_s: float = 3.0
    dwell_min_s: float = 0.1
    dwell_mean_s: float = 0.6
    dwell_max_s: float = 4.0
    correction_prob: float = 0.5
    correction_error: float = 0.1
    tremor_min_m: float = 1e-4
    tremor_max_m: float = 3e-4

    def __post_init__(self) -> None:
        self._positive(
            "max_speed_m_s",
            "min_peak_speed_m_s",
            "travel_fraction",
            "min_reach_m",
            "min_reach_s",
            "max_reach_s",
            "dwell_min_s",
            "dwell_mean_s",
            "dwell_max_s",
        )
        if self.max_speed_m_s > 0.25:
            raise ValueError(
                f"Surgeon.max_speed_m_s must be in (0, 0.25] m/s (the paper's bound), "
                f"got {self.max_speed_m_s!r}"
            )
        tremor_bound = self.tremor_max_m * 2 * np.pi * (TREMOR_BAND_HZ[1] + TREMOR_MODULATION_HZ[1])
        if not self.min_peak_speed_m_s < self.max_speed_m_s - tremor_bound:
            raise ValueError(
                f"Surgeon.min_peak_speed_m_s must be < max_speed_m_s - the tremor's speed "
                f"({self.max_speed_m_s - tremor_bound:.4f} m/s), got {self.min_peak_speed_m_s!r}"
            )
        if not self.travel_fraction <= 1.0:
            raise ValueError(
                f"Surgeon.travel_fraction must be in (0, 1], got {self.travel_fraction!r}"
            )
        try:
            lo, hi = (float(v) for v in self.travel_m)
        except (TypeError, ValueError):
            raise ValueError(
                f"Surgeon.travel_m must be (lo, hi) in metres, got {self.travel_m!r}"
            ) from None
        object.__setattr__(self, "travel_m", (lo, hi))
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < 0.0 < hi):
            raise ValueError(f"Surgeon.travel_m must be (lo, hi) with lo < 0 < hi, got {lo, hi}")
        if max(-lo, hi) > MAX_REFERENCE_M:
            raise ValueError(
                f"Surgeon.travel_m must be within ±{MAX_REFERENCE_M} m, got {self.travel_m!r}"
            )
        if not self.min_reach_m < 0.5 * self.travel_fraction * (hi - lo):
            raise ValueError(
                "Surgeon.min_reach_m must be < half the target range "
                f"({0.5 * self.travel_fraction * (hi - lo)} m), got {self.min_reach_m!r}"
            )
        if not self.min_reach_s <= self.max_reach_s:
            raise ValueError(
                f"Surgeon needs min_reach_s <= max_reach_s, got {self.min_reach_s!r}, "
                f"{self.max_reach_s!r}"
            )
        if not self.dwell_min_s <= self.dwell_mean_s <= self.dwell_max_s:
            raise ValueError(
                "Surgeon needs dwell_min_s <= dwell_mean_s <= dwell_max_s, got "
                f"{self.dwell_min_s!r}, {self.dwell_mean_s!r}, {self.dwell_max_s!r}"
            )
        for name in ("correction_prob", "correction_error"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"Surgeon.{name} must be in [0, 1], got {value!r}")
        if not 0.0 <= self.tremor_min_m <= self.tremor_max_m < 1e-3:
            raise ValueError(
                "Surgeon needs 0 <= tremor_min_m <= tremor_max_m < 1e-3 m (sub-millimetre), "
                f"got {self.tremor_min_m!r}, {self.tremor_max_m!r}"
            )

    @property
    def target_range_m(self) -> tuple[float, float]:
        """Where targets are drawn: the middle ``travel_fraction`` of ``travel_m``."""
        lo, hi = self.travel_m
        margin = 0.5 * (1.0 - self.travel_fraction) * (hi - lo)
        return lo + margin, hi - margin

    def for_travel(self, travel_min_m: float, travel_max_m: float) -> Surgeon:
        """This surgeon with ``travel_m`` narrowed to an axis's travel."""
        lo, hi = self.travel_m
        narrowed = (max(lo, float(travel_min_m)), min(hi, float(travel_max_m)))
        return self if narrowed == self.travel_m else replace(self, travel_m=narrowed)

    def realize(self, rng: np.random.Generator) -> MinimumJerkMotion:
        return MinimumJerkMotion(self, rng)

    def realize_many(self, rngs: Sequence[np.random.Generator]) -> TimeFunction:
        """N episodes drawn together (the batched env's reset): row ``i`` of
        ``motion(t)`` is exactly ``realize(rngs[i])(t)``, the reaches of all episodes
        drawn one reach at a time as arrays (:class:`_Reaching`)."""
        r = _Reaching(self, rngs)
        every = slice(None)

        def motion(t: np.ndarray) -> np.ndarray:
            t = np.asarray(t, dtype=np.float64)
            r.cover(float(np.max(t)))
            return r.motion(every, t)

        return motion


def paper_drift_sine() -> tuple[Sine, float]:
    """[1] Table 2: ``0.1 sin(2 pi 0.25 t)`` m, applied for 68 s."""
    return Sine(0.1, 0.25), 68.0


def paper_drift_triangle() -> tuple[Triangle, float]:
    """[1] Table 2: ``0.1 tri(2 pi 0.375 t)`` m, applied for 41 s."""
    return Triangle(0.1, 0.375), 41.0


REFERENCES: dict[str, type[Reference]] = {
    cls.kind: cls for cls in (Step, Ramp, Sine, Triangle, Surgeon, SurgeonSines)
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
