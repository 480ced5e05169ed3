"""The verdict: from judged candidates to the effects a diagnosis reports.

The selection stage's last step. It fits and simulates nothing: it reads
:class:`Judged` rows (each candidate's fit and its held-out window losses, from
:meth:`telesurg_ident.diagnose.Diagnoser.fit`) and the :class:`~telesurg_ident.select.
Settings`, so a rule can be tried again on rows already judged
(``benchmarks/hidden_effects.py --rows`` and ``--rejudge``). Its rules, in order:

1. a row is *significant* when it is physical, has nothing at the edge of a search range,
   lowers the nominal's held-out error by ``min_gain`` and the lower end of its
   block-bootstrap interval over held-out segments is above zero
   (:func:`~telesurg_ident.select.segment_gain`); the first significant row by BIC is
   chosen;
2. a pair is kept over its best single member only if it explains clearly more;
3. within a friction family (Coulomb is Stribeck without the bump, and asymmetric
   friction with equal sides) a bigger member is kept over the simplest one only if it
   beats it clearly (:class:`Nested`);
4. a direction-independent friction that needs an implausible weight term is the
   asymmetric friction with the carriage's weight (:func:`_weight_check`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from telesurg_env.effects import EFFECTS
from telesurg_env.params import AxisParams
from telesurg_ident.encoder import EncoderTest
from telesurg_ident.models import Fit, ModelSpec, Signals, effect_params, physical
from telesurg_ident.select import Settings, absent_notes, is_nested, segment_gain

__all__ = [
    "FoundEffect",
    "Judged",
    "Nested",
    "Verdict",
    "bic",
    "choose",
    "found_effects",
    "members_by_gain",
    "nested_evidence",
    "rejection",
]


@dataclass
class Judged:
    """One candidate model judged on held-out data.

    The judging (:meth:`~telesurg_ident.diagnose.Diagnoser.fit`) sets the fit and its
    held-out losses; :func:`choose` sets ``heldout_gain``, ``gain_ci`` and
    ``significant``.
    """

    #: The structure: nominal plus zero, one or two effects.
    spec: ModelSpec
    #: Its fit on the fit data (``sse``: the fit windows' loss).
    fit: Fit
    #: Each held-out window's loss, ``|e| ** Settings.heldout_loss_power``.
    loss_heldout: np.ndarray
    #: Bayesian information criterion of the held-out loss (the ranking's order).
    bic: float
    #: The held-out signals with the model's motion (None: not simulated, or dropped to
    #: keep the row small).
    heldout: Signals | None = None
    #: Held-out sum of squared travel errors and its number of windows.
    sse_heldout: float = math.nan
    n_heldout: int = 0
    #: For a re-fitted nominal: the candidate whose fit, effects taken out, it is.
    bare_of: str | None = None
    #: Physically valid (:func:`~telesurg_ident.models.physically_valid`).
    valid: bool = True
    #: What sits at the edge of its search range (:func:`~telesurg_ident.select.at_edge`).
    at_edge: list[str] = field(default_factory=list)
    #: Why the record cannot support its fitted parameters
    #: (:meth:`~telesurg_env.effects.Effect.unsupported`), in words ("" when it can).
    unsupported: str = ""
    #: Share of the nominal's held-out loss it explains, and its interval over segments.
    heldout_gain: float = math.nan
    gain_ci: tuple[float, float] = (math.nan, math.nan)
    significant: bool = False
    #: Why it is not significant, in words ("" when it is): :func:`rejection`.
    rejected: str = ""

    @property
    def effects(self) -> tuple[str, ...]:
        """The effects of its structure."""
        return self.spec.effects


@dataclass
class Nested:
    """A friction family's bigger member judged against its simplest one."""

    member: str
    simplest: str
    #: Whether the member was the row chosen first (else: how the best bigger member
    #: fared beside a simplest one chosen first; the verdict stands).
    chosen_first: bool
    #: Whether the member was significant on its own, and what sat at the edge.
    significant: bool
    at_edge: list[str]
    #: Share of the simplest member's held-out loss the member explains, its interval.
    gain_over_simplest: float
    gain_over_simplest_ci95: list[float]
    #: The share ``Settings.nested_gain`` needs.
    needed_share_of_simplest: float
    #: Its levels are the simplest member's (:func:`~telesurg_ident.select.is_nested`).
    same_levels: bool
    kept: bool
    overridden_by_weight_check: bool = False

    def as_dict(self) -> dict[str, Any]:
        """The report's ``nested`` entry."""
        return asdict(self)


@dataclass
class Verdict:
    """What :func:`choose` decided."""

    #: The row whose effects are reported (None: no effect).
    chosen: Judged | None
    #: The friction family comparison, when one was made.
    nested: Nested | None = None
    #: Why the weight check changed the verdict (None: it did not).
    weight_note: str | None = None


@dataclass(frozen=True)
class FoundEffect:
    """One reported effect, with the evidence a user can read."""

    name: str
    #: The fitted plug-in's parameters (:func:`~telesurg_ident.models.effect_params`).
    params: dict[str, float]
    #: A sentence of evidence (the encoder's error: :meth:`EncoderTest.sentence`; its
    #: figures are the report's ``encoder_test``).
    evidence: str
    #: A fitted effect: the share of the nominal's held-out error it explains.
    heldout_gain: float | None = None
    heldout_gain_ci95: tuple[float, float] | None = None
    #: The encoder's error: the encoder test's p-value.
    p_value: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The report's entry: a fitted effect's gain and interval, or the encoder
        test's p-value."""
        out: dict[str, Any] = {"name": self.name, "params": dict(self.params)}
        if self.heldout_gain_ci95 is not None:
            out["heldout_gain"] = self.heldout_gain
            out["heldout_gain_ci95"] = list(self.heldout_gain_ci95)
        else:
            out["p_value"] = self.p_value
        out["evidence"] = self.evidence
        return out


def bic(loss: float, n: int, k: int, n_eff_factor: float) -> float:
    """Bayesian information criterion of a summed loss over ``n`` samples, ``k``
    parameters, with ``n * n_eff_factor`` effective samples (filtered data are
    correlated)."""
    ne = max(n * n_eff_factor, k + 2.0)
    return ne * math.log(max(loss, 1e-300) / n) + k * math.log(ne)


def members_by_gain(chosen: Judged, singles: list[Judged]) -> list[str]:
    """The chosen row's effects, best first: a pair's members by their own held-out gain
    as singles (the order the report names them in)."""
    gain = {r.effects[0]: r.heldout_gain for r in singles}
    return sorted(chosen.effects, key=lambda e: -gain.get(e, 0.0))


def rejection(r: Judged, min_gain: float, settings: Settings) -> str:
    """Why a judged row is not significant, in words ("" when it is): it must be
    physical, fit parameters the record supports (``unsupported``), have no parameter
    at an end of its search range and no absent friction
    level (``at_edge``'s ``"level"``), explain ``min_gain`` of the nominal's held-out
    error, and have the lower end of its interval above zero. The one place that rule
    is written: :func:`choose` sets ``significant`` from it, the report quotes it."""
    if not r.valid:
        return "not physical (a negative friction level)"
    if r.unsupported:
        return r.unsupported
    if r.at_edge:
        edge = [k for k in r.at_edge if k != "level"]
        parts = [f"{', '.join(edge)} at the end of its search range"] if edge else []
        if "level" in r.at_edge:
            notes = absent_notes(r.fit, settings) if r.fit is not None else {}
            parts += list(notes.values()) or [f"a friction level under {settings.min_level_v:g} V"]
        return "; ".join(parts)
    if not r.heldout_gain >= min_gain:
        return (
            f"under the {100 * min_gain:g} % of the nominal's held-out error an effect must explain"
        )
    if not r.gain_ci[0] > 0.0:
        return "its interval reaches zero"
    return ""


def choose(
    results: list[Judged],
    singles: list[Judged],
    nominal: Judged,
    *,
    settings: Settings,
    base_params: AxisParams,
    min_gain: float | None = None,
) -> Verdict:
    """The verdict from the judged rows (each with its held-out window losses,
    ``valid`` and ``at_edge``), best BIC first: the first significant row, kept over a
    smaller one only if it explains clearly more, and checked against the weight. Sets
    each row's ``heldout_gain``, ``gain_ci`` and ``significant``. ``min_gain`` defaults
    to ``settings.min_gain``."""
    min_gain = settings.min_gain if min_gain is None else min_gain
    nested: Nested | None = None
    for r in results:
        r.heldout_gain, r.gain_ci = segment_gain(nominal.loss_heldout, r.loss_heldout, settings)
        r.rejected = rejection(r, min_gain, settings)
        r.significant = not r.rejected
    chosen = next((r for r in results if r.significant), None)
    # A bigger model is kept over a smaller one only if, held out, it explains enough of
    # the error left (a pair: min_gain of the nominal's error, or half its best member's;
    # a friction family's bigger member: nested_gain of its simplest member's), and the
    # improvement holds across the held-out segments (its lower confidence bound is
    # above zero): a fine encoder leaves Coulomb friction's residual of a Stribeck curve
    # far under 5 % of the nominal's error, but far above its noise.
    loss_nominal = float(np.sum(nominal.loss_heldout))
    if chosen is not None and len(chosen.effects) == 2:
        single = min((r for r in singles if r.effects[0] in chosen.effects), key=lambda r: r.bic)
        loss_single = float(np.sum(single.loss_heldout))
        gained = loss_single - float(np.sum(chosen.loss_heldout))
        _, ci = segment_gain(single.loss_heldout, chosen.loss_heldout, settings)
        needed = min(min_gain * loss_nominal, settings.pair_share_of_member * loss_single)
        if single.significant and not (gained >= needed and ci[0] > 0.0):
            chosen = single
    if chosen is not None and len(chosen.effects) == 1:
        family = EFFECTS[chosen.effects[0]].family
        simplest = min(
            (r for r in singles if EFFECTS[r.effects[0]].family == family),
            key=lambda r: len(EFFECTS[r.effects[0]].amplitudes),
        )
        if family is not None and simplest is not chosen and simplest.significant:
            nested = _nested(chosen, simplest, True, settings)
            if not nested.kept:
                # (A bigger member whose fit is its simplest one under another name,
                # equal sides or no bump, is the simplest member.)
                chosen = simplest
        elif family is not None and simplest is chosen:
            # Named first itself: how the best of its family's bigger members fared (for
            # the report; the verdict stands).
            bigger = [
                r
                for r in singles
                if r is not simplest and EFFECTS[r.effects[0]].family == family and r.valid
            ]
            if bigger:
                nested = _nested(min(bigger, key=lambda r: r.bic), simplest, False, settings)
    return _weight_check(Verdict(chosen, nested), singles, settings, base_params)


def _nested(member: Judged, simplest: Judged, ranked_first: bool, settings: Settings) -> Nested:
    """A friction family's bigger member judged against its simplest one: kept only if
    it is the row chosen first, explains ``settings.nested_gain`` of the simplest one's
    held-out error with an interval above zero, and its levels are not the simplest
    one's."""
    gain, ci = segment_gain(simplest.loss_heldout, member.loss_heldout, settings)
    same = is_nested(member.fit, settings)
    return Nested(
        member=member.effects[0],
        simplest=simplest.effects[0],
        chosen_first=ranked_first,
        significant=bool(member.significant),
        at_edge=list(member.at_edge),
        gain_over_simplest=gain,
        gain_over_simplest_ci95=list(ci),
        needed_share_of_simplest=settings.nested_gain,
        same_levels=same,
        kept=bool(ranked_first and gain >= settings.nested_gain and ci[0] > 0.0 and not same),
    )


def _weight_check(
    verdict: Verdict, singles: list[Judged], settings: Settings, base_params: AxisParams
) -> Verdict:
    """A direction-independent friction that needs an implausible weight is an
    asymmetric friction (see :func:`~telesurg_ident.models.pins_gravity`): the weight
    term ``K3 g`` may be off the carriage's by ``settings.weight_share`` of it (and by
    ``settings.weight_min_v``) before the difference counts as friction that depends on
    direction."""
    chosen = verdict.chosen
    if chosen is None or chosen.spec.nominal != "paper" or len(chosen.effects) != 1:
        return verdict
    cls = EFFECTS[chosen.effects[0]]
    if cls.family is None or cls.direction_dependent:
        return verdict
    f = chosen.fit
    g_fit = physical(f.beta, "paper", f.theta).k3g_v
    g0 = base_params.gravity_v
    asym = next(
        (
            r
            for r in singles
            if EFFECTS[r.effects[0]].direction_dependent
            and EFFECTS[r.effects[0]].family == cls.family
        ),
        None,
    )
    # (Unless the chosen friction explains clearly more than the asymmetric one, by
    # the nested rule's measure: then its weight term is not an asymmetry's stand-in.
    # Benchmark seed 2001: a Stribeck curve whose weight term is 0.3 V off explains
    # 17 % of the asymmetric friction's held-out error, interval 7-25 %, and the
    # asymmetric friction nothing of Coulomb friction's.)
    beats, beats_ci = (
        segment_gain(asym.loss_heldout, chosen.loss_heldout, settings)
        if asym is not None
        else (0.0, (0.0, 0.0))
    )
    if (
        asym is not None
        and asym.significant
        and abs(g_fit - g0) > max(settings.weight_share * g0, settings.weight_min_v)
        and not is_nested(asym.fit, settings)
        and not (beats >= settings.nested_gain and beats_ci[0] > 0.0)
    ):
        note = (
            f"{chosen.effects[0]} fits best with a weight term K3g = {g_fit + 0.0:.3g} V, "
            f"where the {base_params.name} axis's carriage gives {g0:.3g} V: with the "
            f"carriage's weight that is {asym.effects[0]}, which is reported. If this axis "
            "carries no weight (or another one), give its axis (--axis x / y) or its "
            "parameters"
        )
        if verdict.nested is not None:
            verdict.nested.overridden_by_weight_check = True
        return Verdict(asym, verdict.nested, note)
    return verdict


def nested_evidence(nested: Nested | None, name: str) -> str:
    """Why a friction family's bigger member was kept over its simplest one, or its
    simplest one named instead (empty when they were not compared, or when another
    rule, the weight check, named the effect)."""
    n = nested
    if n is None or n.overridden_by_weight_check or name not in (n.member, n.simplest):
        return ""
    lo, hi = (100 * v for v in n.gain_over_simplest_ci95)
    g = 100 * n.gain_over_simplest
    share = (
        f"explains {g:.1f} % of {n.simplest}'s held-out error"
        if g >= 0
        else f"leaves {-g:.1f} % more held-out error than {n.simplest}"
    )
    needed = 100 * n.needed_share_of_simplest
    over = f"{share} (interval {lo:.1f} to {hi:.1f} %; {needed:.1f} % needed)"
    if n.kept:
        return f"; it {over}"
    if n.same_levels:
        why = f"its levels are {n.simplest}'s under another name"
    elif not n.significant:
        edge = ", ".join(n.at_edge)
        why = "it is not significant on its own" + (
            f" (at the edge of its search range: {edge})" if edge else ""
        )
    else:
        why = f"it {over}"
    if n.chosen_first:
        return f"; {n.member} ranked first, but {why}"
    return f"; {n.member}: {why}"


def found_effects(
    verdict: Verdict, singles: list[Judged], encoder: EncoderTest | None
) -> list[FoundEffect]:
    """Best first: the fitted effects (a pair's members by their own held-out gain),
    validated on held-out data, then the encoder's error, decided on counts."""
    out: list[FoundEffect] = []
    c = verdict.chosen
    if c is not None:
        lo, hi = c.gain_ci
        for name in members_by_gain(c, singles):
            out.append(
                FoundEffect(
                    name=name,
                    params={k: float(v) for k, v in effect_params(name, c.fit).items()},
                    heldout_gain=c.heldout_gain,
                    heldout_gain_ci95=(lo, hi),
                    evidence=(
                        f"explains {100 * c.heldout_gain:.1f} % of the nominal's held-out "
                        f"error (95 % interval over held-out segments {100 * lo:.1f} to "
                        f"{100 * hi:.1f} %)" + nested_evidence(verdict.nested, name)
                    ),
                )
            )
    if encoder is not None and encoder.present:
        out.append(
            FoundEffect(
                name="encoder_direction_error",
                params={},
                p_value=encoder.p_value,
                evidence=encoder.sentence(),
            )
        )
    return out
