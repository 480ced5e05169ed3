"""Honest verdicts: held-out gains with intervals over segments, search-range edges,
and what the data cannot decide.

Residuals of an output error over windows are correlated (a misfit lasts as long as the
motion that causes it) and quantised (a coarse encoder's counts), so an F-test or a BIC
that counts every window as an independent sample overstates the evidence by orders of
magnitude: 0.02 V of input noise once turned a clean record into p = 1e-187 for a
current limit that is not there. Here the evidence is the held-out error itself, summed
over contiguous segments of the held-out record and resampled by segment (a block
bootstrap): an effect counts when it lowers the held-out error by ``min_gain`` and the
lower end of the interval stays above zero, so that no single stretch of the record
carries the verdict.

Every threshold lives in :class:`Settings`, with its reason.
"""

from __future__ import annotations

import itertools
import math
import numbers
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

from telesurg_env.effects import EFFECTS
from telesurg_ident.models import Fit, Signals, is_scale, physical, search_ranges

__all__ = [
    "SETTINGS_RANGES",
    "Excitation",
    "Settings",
    "absent_levels",
    "absent_notes",
    "at_edge",
    "cannot_decide",
    "check_range",
    "excitation",
    "heldout_windows",
    "is_nested",
    "nested_gap",
    "segment_gain",
    "window_loss",
]


@dataclass(frozen=True)
class Settings:
    """The identification's thresholds, each with the reason for its value."""

    #: Smallest share of the nominal's held-out error an effect must explain (with the
    #: lower end of its interval above zero). Measured on the rows of the benchmark's
    #: 38 no-effect cases and the fresh seeds' 14 (D, mass and the deadzone off by up
    #: to 30 %; 2026-12-18): one candidate on one of them explains any of it with an
    #: interval above zero, 1.0 % (seed 2063's current limit), and the smallest true
    #: effect found, seed 2021's current limit, explains 3.1 % (interval 1.4-5.0 %).
    #: 2 % is a factor of 1.5-2 from both. (It was 5 %, set when a re-fitted mismatch
    #: left gains of that order; the best-nominal baseline now takes them.)
    min_gain: float = 0.02
    #: The held-out loss of a window's travel error ``e``: ``|e| ** power``, 1 the
    #: absolute error, 2 the squared. Every held-out judgement (the gains, their
    #: intervals, the ranking) sums it; the fits themselves stay least squares. A
    #: friction model that places one stick wrong misses a whole window's travel, and
    #: squared that one window outweighs the rest of the record: on seed 2089 a single
    #: window held 73 % of a fitted Stribeck curve's squared held-out error and hid a
    #: gain over Coulomb friction on nearly every other window. Absolute errors also
    #: took two false effects of the benchmark away (seeds 2122 and 2131) and added one
    #: (2134) on 89 of its cases.
    heldout_loss_power: float = 1.0
    #: The loss of every fit scored by simulation (the refinements' passes, the
    #: profiles, the output-error polish and the re-fitted nominals): ``|e| **
    #: fit_loss_power`` summed over the fit windows' travel errors; the regression's
    #: steps are least squares whatever it is. Judged by one loss and fitted by another,
    #: a fit can miss what the judge would reward: on seed 2001, on the re-fitted
    #: Coulomb model's parameters, the truth's Stribeck bump lowers the fit windows'
    #: squared error by 0.7 % only, and the held-out absolute error by 12 % of the
    #: nominal's. Yet fitting by the absolute error (1) names 73 of the
    #: benchmark's 95 decidable cases right against least squares' 76, and reports an
    #: effect on one of its 38 no-effect cases (seed 2116), so least squares (2) stays
    #: (``docs/hidden/fit_loss_power_1.json``, docs/identification.md).
    fit_loss_power: float = 2.0
    #: Held-out blocks, interleaved with the fit data, and the block bootstrap's
    #: segments: ten keep each one several moves long on a 60 s record's 18 s held out,
    #: are enough for a percentile interval, and spread the held-out data over the whole
    #: record, so fit and held-out data see the same excitation (a record that ends in a
    #: dwell would otherwise leave nothing to judge on).
    n_segments: int = 10
    #: Share of each of the ``n_segments`` cycles of the record that is held out (its
    #: last windows; the rest is fitted).
    heldout_fraction: float = 0.3
    #: Bootstrap resamples (the interval's ends move by < 0.01 beyond 2000).
    n_bootstrap: int = 2000
    #: Contiguous segments of the held-out windows the bootstrap resamples (each of at
    #: least 5 windows). An effect that shows only in the fast moves (a current limit)
    #: sits in a few of the record's stretches: resampled as ten, one draw in ten
    #: misses them all and the interval's lower end falls below zero however large the
    #: gain (seed 2069: a 97 % gain with its interval reaching -0.10).
    bootstrap_segments: int = 40
    #: Two-sided confidence of the interval on the held-out gain.
    confidence: float = 0.95
    #: A nonlinear parameter within this share of its search range from either end is
    #: "at the edge": the data asked for more than the range allows, so the fit is a
    #: stand-in for some other misfit, not a measurement.
    edge_fraction: float = 0.02
    #: A friction effect whose largest level is under this (V) is not a finding: 0.1 V
    #: is 2 % of the paper's deadzone and under the loop law's residual on a noisy
    #: input, while the smallest level the test library draws is 0.3 V.
    min_level_v: float = 0.1
    #: A bigger friction family member within this of its simplest one (V: sides within
    #: 50 mV, a bump under 50 mV) is that member under another name.
    nested_v: float = 0.05
    #: ... or within this share of its largest level. Chosen on one case: seed 2008's
    #: Coulomb friction of 2.71 V on z came out as sides of 2.62 and 2.70 V (80 mV
    #: apart, 3 % of the level), which the nested rule judged on Coulomb friction's
    #: error (``nested_gain``) would otherwise have named; no other answer of the
    #: benchmark or the fresh seeds depends on it. It holds for a breakaway too: one
    #: under 5 % of its running level is Coulomb friction (the test library draws
    #: breakaways of 1-3 V).
    nested_fraction: float = 0.05
    #: A bigger friction family member is kept over its simplest one only if it explains
    #: this share of the simplest one's held-out error (with the interval's lower end
    #: above zero), not ``min_gain`` of the nominal's: Coulomb friction has already
    #: explained most of a Stribeck curve's error, and the breakaway is judged on what
    #: is left (seed 2057: 11 % of it, interval 7-15 %, but 2.7 % of the nominal's).
    nested_gain: float = 0.05
    #: Below this share of time in motion nothing about friction can be learnt.
    min_moving_fraction: float = 0.03
    #: Direction-dependent friction needs the motion to reverse at least this often
    #: (each direction seen twice at least, so no single move carries a side).
    min_reversals: int = 3
    #: A friction level the same both ways needs both directions (one way only, it
    #: trades with the weight term on z and with the deadzone).
    min_reversals_level: int = 1
    #: A breakaway (Stribeck) bump shows at starts from rest: at least this many.
    min_starts: int = 5
    #: A band of extra friction needs the carriage to cover at least this much travel
    #: (twice the widest band searched).
    min_span_m: float = 0.02
    #: Simulations an output-error polish may spend per vertex of its simplex (one more
    #: than the parameters polished), at most ``polish_evaluations``: 26 for the
    #: nominal's threshold alone, 39-40 for a friction's 2-4 parameters. (At 8 per
    #: vertex a Coulomb fit, 24 simulations, was left short of a Stribeck one, 40, on
    #: an independent plant's Coulomb friction, which then named Stribeck: seed 2016.)
    polish_per_vertex: int = 13
    polish_evaluations: int = 40
    #: The encoder test on the nominal model, before any effect is judged: below this
    #: p-value (the record's coasting after reversals under half of what the nominal
    #: expects, Poisson) the single-channel encoder is built into every candidate. The
    #: nominal's expectation is itself a model, so only overwhelming evidence changes
    #: the models that are judged; the final test, on the extended model, reports it.
    encoder_p_value: float = 1e-6
    #: The encoder test decides nothing when the model expects fewer counts of coasting
    #: after the reversals than this in all (a few reversals while moving slowly): a
    #: Poisson count of 2 against an expectation of 4 is no evidence either way.
    encoder_min_expected_counts: float = 4.0
    #: The record's single-channel encoder is present when the coasting it shows is under
    #: this share of what the model expects: a quadrature encoder shows most of it (the
    #: model's friction and lag are estimates, so not all), the single-channel one next
    #: to none (it counts the coasting backwards). The Poisson test's mean is half the
    #: expectation, so a present verdict at 0.4 is still judged by its p-value.
    encoder_present_share: float = 0.4
    #: ... and the final test reports the encoder's error only below this p-value; above
    #: it the data cannot decide (a new user's record was reported to have it at p =
    #: 0.10, 4.6 counts expected and none seen). The benchmark's 14 cases with the error
    #: give p of 1e-7 and below (2026-12-18), so this loses none of them.
    encoder_report_p_value: float = 0.01
    #: The carriage's speed before a reversal is measured over this (s), causally: a
    #: centred difference would smear the reversal into it.
    encoder_speed_before_s: float = 0.02
    #: A reversal counts only where the carriage moved at least this fast (m/s) the way
    #: it was driven before it: slower, the coasting is under a count.
    encoder_min_speed_m_s: float = 1e-2
    #: The coasting is looked for over this many of the model's time constants after
    #: each reversal (the lag's decay to 0.25 %).
    encoder_window_taus: float = 6.0
    #: A pair is kept over its best single member only if, held out, it explains
    #: ``min_gain`` of the nominal's error beyond that member, or this share of the
    #: member's own error (a pair whose member already explains most of the nominal's
    #: error need not find 5 % more of it).
    pair_share_of_member: float = 0.5
    #: The weight check: a direction-independent friction whose weight term ``K3 g`` is
    #: off the carriage's by more than this share of it ... Twice the carriage's: a new
    #: user's plant that follows the paper's equation both ways (the project's screw
    #: turns by another relation while the load drives it) gives the nominal a weight
    #: term of 0.16-0.30 V on z with no asymmetry at all, and under half the carriage's
    #: (0.5, the value before 2026-12-18) two of its Stribeck curves became friction
    #: that differs by direction; the benchmark's asymmetric frictions that need the
    #: check are 0.68 and 2.06 V off (seeds 2002, 2082), its symmetric ones within 0.1 V.
    weight_share: float = 2.0
    #: ... and by more than this (V; a horizontal axis's K3 g is 0, so a share alone
    #: would count any weight term) is friction that differs by direction.
    weight_min_v: float = 0.05
    #: The recorded input is replaced by the loop law's output (errors-in-variables by
    #: the loop's structure, :mod:`telesurg_ident.inputs`) only where the law explains
    #: this share of the input's variance: a PI law that misses part of the controller
    #: (an anti-windup, another structure) explains less, and its output is not the
    #: command.
    input_min_r2: float = 0.99
    #: ... and leaves a residual this close to white (its |lag-1 autocorrelation|): a
    #: law that misses part of the controller leaves a correlated residual, which is
    #: then not the input's noise.
    input_max_residual_correlation: float = 0.3
    #: Below this residual (V) the recorded input is already exact (a logged command,
    #: not a measured one) and is used as it is: the law would only add its round-off.
    input_exact_v: float = 1e-4
    #: A stretch at least this long with a zero command is the PWM switched off (s),
    #: after which the PI's integrator restarts (five periods of the paper's 100 Hz
    #: loop; a zero crossing of a running command lasts one sample).
    input_off_min_s: float = 0.05
    #: Without a reference no loop law can take the recorded input's noise out: it is
    #: averaged over this (s), centred, between its jumps (a step over
    #: ``input_jump_sigmas`` times the noise: the PWM switched on or off, a reference
    #: step's kick), so no jump is smeared and a ramp through the threshold stays where
    #: it was. 20 ms is 20 samples at 1 kHz (20 mV of noise left at 4.5 mV, under the
    #: 5 mV the diagnosis warns at) and four PI periods of the paper's 100 Hz loop.
    input_smooth_s: float = 0.02
    input_jump_sigmas: float = 6.0
    #: Speed below which the carriage counts as still (m/s): under a quarter of a
    #: 0.3125 mm count per 50 ms window, the coarse encoder's own floor.
    still_m_s: float = 1.5e-3

    def __repr__(self) -> str:
        """``Settings(...)`` with the fields that differ from their defaults."""
        changed = [
            f"{f.name}={getattr(self, f.name)!r}"
            for f in fields(self)
            if getattr(self, f.name) != f.default
        ]
        return f"Settings({', '.join(changed)})"

    def __post_init__(self) -> None:
        """Every field within the range its use allows (:data:`SETTINGS_RANGES`), or a
        ValueError that names it and the range."""
        for name, bounds in SETTINGS_RANGES.items():
            check_range(f"settings.{name}", getattr(self, name), *bounds)


#: The valid range of each :class:`~telesurg_ident.select.Settings` field, from how it is
#: used: (low, high, low included, high included, integer).
SETTINGS_RANGES: dict[str, tuple[float, float, bool, bool, bool]] = {
    # a share of the nominal's held-out error; 1 or more could never be gained
    "min_gain": (0.0, 1.0, True, False, False),
    # the bootstrap resamples segments: one segment has no spread
    "n_segments": (2, math.inf, True, False, True),
    # something must be fitted and something held out in every cycle
    "heldout_fraction": (0.0, 1.0, False, False, False),
    # (the interval's ends move by < 0.01 beyond 2000; each resample costs memory)
    "n_bootstrap": (1, 100_000, True, True, True),
    "bootstrap_segments": (2, math.inf, True, False, True),
    # a two-sided interval's confidence ("alpha" = 1 - confidence)
    "confidence": (0.0, 1.0, False, False, False),
    # within this share of either end: half the range or more would be all edge
    "edge_fraction": (0.0, 0.5, True, False, False),
    "min_level_v": (0.0, math.inf, True, False, False),
    "nested_v": (0.0, math.inf, True, False, False),
    # a share of the level; 1 or more would call every member its simplest one
    "nested_fraction": (0.0, 1.0, True, False, False),
    # a share of the simplest member's held-out error; 1 or more could never be gained
    "nested_gain": (0.0, 1.0, True, False, False),
    "min_moving_fraction": (0.0, 1.0, True, True, False),
    "min_reversals": (0, math.inf, True, False, True),
    "min_reversals_level": (0, math.inf, True, False, True),
    "min_starts": (0, math.inf, True, False, True),
    "min_span_m": (0.0, math.inf, True, False, False),
    "polish_evaluations": (1, math.inf, True, False, True),
    "polish_per_vertex": (1, math.inf, True, False, True),
    # between the absolute and the squared error
    "heldout_loss_power": (1.0, 2.0, True, True, False),
    "fit_loss_power": (1.0, 2.0, True, True, False),
    # a probability
    "encoder_p_value": (0.0, 1.0, True, True, False),
    # counts of coasting: none expected decides nothing
    "encoder_min_expected_counts": (0.0, math.inf, False, False, False),
    # a share of the expected coasting; above 1 a quadrature encoder would be "present"
    "encoder_present_share": (0.0, 1.0, False, True, False),
    # a probability: at 1 every "present" is reported, at 0 none
    "encoder_report_p_value": (0.0, 1.0, False, True, False),
    # a time, a speed and a count of time constants: none would see no reversal
    "encoder_speed_before_s": (0.0, math.inf, False, False, False),
    "encoder_min_speed_m_s": (0.0, math.inf, True, False, False),
    "encoder_window_taus": (0.0, math.inf, False, False, False),
    # a share of the member's error; 1 or more could never be gained
    "pair_share_of_member": (0.0, 1.0, True, False, False),
    "weight_share": (0.0, math.inf, True, False, False),
    "weight_min_v": (0.0, math.inf, True, False, False),
    # a share of the input's variance; 1 would refuse every law but an exact one
    "input_min_r2": (0.0, 1.0, True, True, False),
    # an autocorrelation's magnitude
    "input_max_residual_correlation": (0.0, 1.0, True, True, False),
    "input_exact_v": (0.0, math.inf, True, False, False),
    "input_off_min_s": (0.0, math.inf, True, False, False),
    "input_smooth_s": (0.0, math.inf, True, False, False),
    "input_jump_sigmas": (0.0, math.inf, False, False, False),
    "still_m_s": (0.0, math.inf, True, False, False),
}


def check_range(
    name: str, value: Any, low: float, high: float, low_in: bool, high_in: bool, integer: bool
) -> None:
    """Raise a ValueError naming ``name`` and its range unless ``value`` is in it."""
    ok_type = isinstance(value, numbers.Integral if integer else numbers.Real) and not (
        isinstance(value, bool | np.bool_)
    )
    inside = ok_type and (
        (value >= low if low_in else value > low) and (value <= high if high_in else value < high)
    )
    if not inside:
        kind = "an integer" if integer else "a number"
        if math.isinf(high):
            where = f"{'>=' if low_in else '>'} {low:g}" + (
                "" if high_in or integer else " and finite"
            )
        else:
            where = f"in {'[' if low_in else '('}{low:g}, {high:g}{']' if high_in else ')'}"
        raise ValueError(f"{name} must be {kind} {where}, got {value!r}")


@dataclass(frozen=True)
class Excitation:
    """How much the record exercises the plant (measured on the fit data)."""

    moving_fraction: float
    reversals: int
    starts: int
    span_m: float
    peak_current_a: float

    def summary(self) -> dict[str, float]:
        """The JSON-able fields."""
        return asdict(self)


def heldout_windows(n_windows: int, settings: Settings) -> np.ndarray:
    """Which of ``n_windows`` windows are held out: the last ``heldout_fraction`` of
    each of ``n_segments`` equal cycles of the record (blocks, so that a held-out
    window's neighbours, whose misfit it shares, are mostly held out too)."""
    edges = np.linspace(0, n_windows, settings.n_segments + 1)
    out = np.zeros(n_windows, dtype=bool)
    for lo, hi in itertools.pairwise(edges):
        cut = int(round(hi - settings.heldout_fraction * (hi - lo)))
        out[cut : int(round(hi))] = True
    return out


def scored_only(sig: Signals) -> np.ndarray | None:
    """The samples a replay scored on ``sig``'s kept windows need not simulate (for
    :meth:`~telesurg_env.simulator.AxisSimulator.replay`'s ``skip``): those of the
    windows it does not keep, but the last one before each kept stretch, which leads
    the motion in (the replay anchors the position at every window; the velocity held
    over the gap dies out with the lag's time constant, a few ms, well inside a
    window), and those after the last window. ``None`` when every window is kept."""
    if sig.keep is None or bool(np.all(sig.keep)):
        return None
    b = sig.bounds
    run = sig.keep.copy()
    run[:-1] |= sig.keep[1:]
    skip = np.zeros(sig.u.size, dtype=bool)
    skip[b[0] : b[-1]] = np.repeat(~run, np.diff(b))
    skip[b[-1] :] = True
    return skip


def excitation(sig: Signals, base: dict[str, float], settings: Settings) -> Excitation:
    """Motion, reversals, starts from rest, travel covered and the peak current (from
    the input less the back-EMF at the measured speed) of windowed signals, over the
    windows they keep."""
    assert sig.x_raw is not None
    b = sig.bounds
    travel = sig.x_raw[b[1:]] - sig.x_raw[b[:-1]]
    at = np.ones(travel.size, dtype=bool) if sig.keep is None else sig.keep
    travel = travel[at]
    speed = np.abs(travel) / (sig.window * sig.dt)
    moving = speed > settings.still_m_s
    direction = np.sign(travel[moving])
    reversals = int(np.sum(direction[1:] != direction[:-1]))
    starts = int(np.sum(moving[1:] & ~moving[:-1]))
    # The samples of the kept windows.
    samples = np.zeros(sig.u.size, dtype=bool)
    for i0, i1 in zip(b[:-1][at], b[1:][at], strict=True):
        samples[i0:i1] = True
    if not samples.any():
        samples[:] = True
    lo, hi = np.percentile(sig.x[samples], [1, 99])
    u, v = sig.u[samples], sig.v[samples]
    on = np.abs(u) >= 0.5  # any drive: the deadzone is not known yet
    current = np.abs(u * on - base["back_emf_v_s_m"] * v) / base["armature_resistance_ohm"]
    return Excitation(
        moving_fraction=float(np.mean(moving)) if moving.size else 0.0,
        reversals=reversals,
        starts=starts,
        span_m=float(hi - lo),
        peak_current_a=float(np.percentile(current, 99.9)),
    )


def cannot_decide(effect: str, exc: Excitation, settings: Settings) -> str:
    """Why the data cannot decide ``effect`` (empty when it can): too little motion for
    any of them, else what the effect's own plug-in asks of the record."""
    if exc.moving_fraction < settings.min_moving_fraction:
        return (
            f"too little motion: the carriage moves {100 * exc.moving_fraction:.1f} % of "
            f"the time (needs {100 * settings.min_moving_fraction:.0f} %)"
        )
    return EFFECTS[effect].cannot_decide(exc, settings)


def window_loss(err: np.ndarray, settings: Settings) -> np.ndarray:
    """The held-out loss of each window's travel error ``err`` (m):
    ``|err| ** settings.heldout_loss_power``."""
    return np.abs(err) ** settings.heldout_loss_power


def segment_gain(
    loss_small: np.ndarray, loss_big: np.ndarray, settings: Settings
) -> tuple[float, tuple[float, float]]:
    """Held-out gain ``1 - L_big / L_small`` of one model over another (``L`` the summed
    :func:`window_loss` of the held-out windows, given per window), and its
    block-bootstrap interval over contiguous segments of the held-out windows."""
    n = int(loss_small.size)
    k = int(min(settings.bootstrap_segments, max(2, n // 5)))
    edges = np.linspace(0, n, k + 1).astype(np.int64)[:-1]
    a = np.add.reduceat(loss_small, edges)
    b = np.add.reduceat(loss_big, edges)
    total = float(a.sum())
    if total <= 0.0:
        return 0.0, (0.0, 0.0)
    gain = 1.0 - float(b.sum()) / total
    rng = np.random.default_rng(0)
    idx = rng.integers(0, k, size=(settings.n_bootstrap, k))
    with np.errstate(divide="ignore", invalid="ignore"):
        g = 1.0 - b[idx].sum(axis=1) / a[idx].sum(axis=1)
    g = g[np.isfinite(g)]
    alpha = 1.0 - settings.confidence
    lo, hi = np.quantile(g, [alpha / 2, 1 - alpha / 2]) if g.size else (gain, gain)
    return gain, (float(lo), float(hi))


def absent_levels(fit: Fit, settings: Settings) -> list[str]:
    """The fit's friction effects that are not there: all their levels under
    ``min_level_v``, or one that the effect declares
    :attr:`~telesurg_env.effects.Effect.essential` (a friction under ``min_level_v`` is
    a stand-in for some other misfit, not a measurement). Each member of a pair is
    judged on its own: a pair whose one member has no level is the other member under
    another name (benchmark seed 2134: a position band at 0 V beside a breakaway)."""
    return list(absent_notes(fit, settings))


def absent_notes(fit: Fit, settings: Settings) -> dict[str, str]:
    """:func:`absent_levels` with each effect's reason in words
    (:meth:`~telesurg_env.effects.Effect.absent_note`), by effect."""
    if fit.spec.nominal != "paper":
        return {}
    k1 = 1.0 / fit.beta["inv_k1"] if fit.beta.get("inv_k1") else math.inf
    out = {}
    for e in fit.spec.effects:
        cls = EFFECTS[e]
        if not cls.amplitudes:
            continue
        level = {col: -fit.beta[col] * k1 for col, _ in cls.amplitudes}
        if max(level.values()) < settings.min_level_v or any(
            level[c] < settings.min_level_v for c in cls.essential
        ):
            out[e] = cls.absent_note(level, settings.min_level_v)
    return out


def at_edge(fit: Fit, sig: Signals, settings: Settings) -> list[str]:
    """The fit's nonlinear parameters that sit at an end of their search range, and
    ``"level"`` when one of its friction effects is absent (:func:`absent_levels`)."""
    out = ["level"] if absent_levels(fit, settings) else []
    for key, (lo, hi) in search_ranges(fit.spec, sig).items():
        if key not in fit.theta:
            continue
        v = fit.theta[key]
        if is_scale((lo, hi)):
            # A range of a decade or more is a scale: its edges are measured in log.
            lo, hi, v = math.log(lo), math.log(hi), math.log(max(v, 1e-300))
        span = hi - lo
        if v <= lo + settings.edge_fraction * span or v >= hi - settings.edge_fraction * span:
            out.append(key)
    return out


def nested_gap(fit: Fit) -> tuple[float, float]:
    """How far a friction family member's fit is from its simplest member (V): the
    largest difference between its levels and the nested ones at its first level, and
    its largest level (``(inf, 0)`` outside a family)."""
    cls = EFFECTS[fit.spec.effects[0]]
    if cls.family is None:
        return math.inf, 0.0
    phys = physical(fit.beta, fit.spec.nominal, fit.theta)
    levels = {col: phys.friction[col] for col, _ in cls.amplitudes}
    nested = cls.nested_levels(levels[cls.amplitudes[0][0]])
    gap = max(abs(levels[c] - nested[c]) for c in levels)
    return gap, max(abs(v) for v in levels.values())


def is_nested(fit: Fit, settings: Settings) -> bool:
    """Whether a friction family member's fit is its family's simplest member under
    another name: its levels within ``settings.nested_v`` of the nested ones, or within
    ``settings.nested_fraction`` of its largest level (sides of 2.62 and 2.70 V are one
    level, either way round: benchmark seed 2008)."""
    gap, level = nested_gap(fit)
    return gap < max(settings.nested_v, settings.nested_fraction * level)
