"""The encoder test: is the record's encoder the paper's single-channel one?

The paper's encoder has one channel, so it cannot tell the direction: every edge is
counted in the direction of the command ([1]; :mod:`telesurg_env.sensors`). After the
command reverses while the carriage moves, the carriage coasts on the old way for a
few time constants; a quadrature encoder shows that coasting, the single-channel one
counts it backwards and shows next to none. The test compares, over every such
reversal, the coasting a fitted model predicts (its own motion in the simulator,
started where the record says the carriage is) with the coasting the record shows,
in the record's own encoder counts, by a Poisson test. It fits nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import stats

from telesurg_env.simulator import AxisSimulator
from telesurg_ident.data import Recording
from telesurg_ident.models import Fit
from telesurg_ident.resim import encoder_resolution
from telesurg_ident.select import Settings

__all__ = ["EncoderTest", "coasting_travel", "encoder_test"]

#: The resolution assumed for readings that are not quantised (m).
UNQUANTISED_RESOLUTION_M = 5e-6

#: A model's simulator at a sample period: ``simulator(fit, dt)``.
SimulatorOf = Callable[[Fit, float], AxisSimulator]


@dataclass(frozen=True)
class EncoderTest:
    """The test's answer.

    Attributes
    ----------
    decided : bool
        Whether the record can decide it (enough coasting expected).
    present : bool or None
        Whether the record's encoder is the single-channel one (None: undecided).
    expected_counts, observed_counts : float
        The coasting the model predicts and the record shows, in encoder counts.
    p_value : float or None
        The Poisson probability of so little coasting (decided only; 1 when absent).
    reason : str or None
        Why it is undecided.
    """

    decided: bool
    present: bool | None
    expected_counts: float
    observed_counts: float
    p_value: float | None = None
    reason: str | None = None

    def sentence(self) -> str:
        """The test in words, for a reader: what the model expects, what the record
        shows, and how likely so little coasting is with a counting encoder."""
        if not self.decided:
            return f"undecided: {self.reason}"
        p = "" if self.p_value is None else f" (Poisson p = {self.p_value:.2g})"
        return (
            f"after the command's reversals the model expects {self.expected_counts:.1f} "
            f"counts of coasting on and the record shows {self.observed_counts:.1f}{p}: "
            + (
                "a single-channel encoder counts that coasting backwards"
                if self.present
                else "a quadrature encoder's reading"
            )
        )

    def as_dict(self) -> dict[str, Any]:
        """The report's ``encoder_test`` entry (the fields that apply)."""
        d = asdict(self)
        if self.decided:
            d.pop("reason")
        else:
            d.pop("p_value")
        return d


def coasting_travel(
    rec: Recording, fit: Fit, simulator: SimulatorOf, settings: Settings
) -> tuple[float, float]:
    """Travel (m) the model ``fit`` expects the carriage to coast on after each reversal
    of the command while it moves, and the travel the record shows going on the old
    way (a single-channel encoder counts it backwards instead). The expectation is the
    model's own motion in ``simulator(fit, rec.dt)`` (an extended model's friction stops
    the carriage sooner, its dead time later), started at each reversal from where the
    record says the carriage is."""
    u, x = rec.u, rec.x
    flips = np.flatnonzero(np.sign(u[1:]) * np.sign(u[:-1]) < 0) + 1
    back = max(2, int(round(settings.encoder_speed_before_s / rec.dt)))
    window = max(3, int(round(settings.encoder_window_taus * fit.theta["tau_s"] / rec.dt)))
    keep = []
    for k in flips:
        if k <= back or k + window >= u.size:
            continue
        v0 = (x[k] - x[k - back]) / (back * rec.dt)  # causal: not smeared by the flip
        if v0 * u[k - 1] > 0 and abs(v0) >= settings.encoder_min_speed_m_s:
            keep.append((int(k), math.copysign(1.0, v0)))
    if not keep:
        return 0.0, 0.0
    motion = simulator(fit, rec.dt).replay(
        u, x0_m=float(x[0]), x_meas_m=x, anchors=np.array([k for k, _ in keep])
    )
    expected = observed = 0.0
    for k, d in keep:
        sim = (motion.x[k + 1 : k + window] - x[k]) * d
        expected += max(0.0, float(np.max(sim)))
        seg = (x[k : k + window] - x[k]) * d
        observed += max(0.0, float(np.max(seg)))
    return expected, observed


def encoder_test(
    recs: Sequence[Recording], fit: Fit, simulator: SimulatorOf, settings: Settings
) -> EncoderTest:
    """Over the records ``recs``, does the measured position go on the old way after
    each reversal for the coasting that ``fit`` predicts? Counted in the records' own
    encoder counts (their smallest step; :data:`UNQUANTISED_RESOLUTION_M` when the
    readings are not quantised)."""
    res = min(encoder_resolution(r.x) or UNQUANTISED_RESOLUTION_M for r in recs)
    expected = observed = 0.0
    for rec in recs:
        e, o = coasting_travel(rec, fit, simulator, settings)
        expected += e / res
        observed += o / res
    if expected < settings.encoder_min_expected_counts:
        return EncoderTest(
            decided=False,
            present=None,
            expected_counts=expected,
            observed_counts=observed,
            reason="too few reversals of the command while moving: the data cannot decide",
        )
    present = observed < settings.encoder_present_share * expected
    p_value = float(stats.poisson.cdf(observed, 0.5 * expected)) if present else 1.0
    if present and not p_value < settings.encoder_report_p_value:
        return EncoderTest(
            decided=False,
            present=None,
            expected_counts=expected,
            observed_counts=observed,
            reason=(
                f"too little coasting to tell: the model expects {expected:.1f} counts "
                f"after the reversals and the record shows {observed:.1f}, which a "
                f"quadrature encoder shows with p = {p_value:.2g} (under "
                f"{settings.encoder_report_p_value:g} needed)"
            ),
        )
    return EncoderTest(
        decided=True,
        present=bool(present),
        expected_counts=expected,
        observed_counts=observed,
        p_value=p_value,
    )
