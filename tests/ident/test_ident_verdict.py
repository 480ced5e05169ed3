"""The verdict (:mod:`telesurg_ident.verdict`) from judged rows alone: it fits and
simulates nothing, so each rule is tested on hand-made held-out losses against the
answer the rule states."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from helpers import true_fit

from telesurg_env.effects import AsymmetricFriction, CoulombFriction, Effect, StribeckFriction
from telesurg_env.params import paper_axis
from telesurg_ident.encoder import EncoderTest
from telesurg_ident.models import ModelSpec
from telesurg_ident.select import Settings, is_nested
from telesurg_ident.verdict import (
    FoundEffect,
    Judged,
    Verdict,
    bic,
    choose,
    found_effects,
    members_by_gain,
    nested_evidence,
)

Z = paper_axis("z")


def _row(effect: Effect, loss: np.ndarray | None, score: float) -> Judged:
    """A judged row as :meth:`Diagnoser.fit` hands it to :func:`choose`: the effect at
    its true parameters, with the given held-out window losses and BIC."""
    return Judged(
        spec=ModelSpec("paper", (effect.name,)),
        fit=true_fit(effect),
        loss_heldout=np.zeros(0) if loss is None else loss,
        bic=score,
    )


def _choose(rows: list[Judged], nominal: np.ndarray, settings: Settings) -> Verdict:
    """:func:`choose` on the paper's z axis, every row a single, against a nominal with
    the held-out losses ``nominal``."""
    base = Judged(spec=ModelSpec("paper"), fit=true_fit(None), loss_heldout=nominal, bic=0.0)
    return choose(rows, rows, base, settings=settings, base_params=Z)


@pytest.mark.parametrize("everywhere", [True, False])
def test_a_bigger_friction_is_kept_only_if_it_explains_more_in_every_segment(
    everywhere: bool,
) -> None:
    """A Stribeck curve that beats Coulomb's level by a third in every held-out segment
    is kept; one whose whole advantage sits in one window is not, though its total and
    its BIC are better, and the family's simplest member is named."""
    rng = np.random.default_rng(1)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = 0.5 * nominal
    if everywhere:
        stribeck = 0.6 * coulomb
    else:
        # Coulomb misses one window badly (40 % of its total) that the Stribeck curve
        # fits exactly; everywhere else the two are the same.
        coulomb[17] += 0.4 * coulomb.sum()
        nominal[17] += 2.0 * coulomb[17]
        stribeck = coulomb.copy()
        stribeck[17] = 0.0
    rows = [
        _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), stribeck, -120.0),
        _row(CoulombFriction(level_v=0.6), coulomb, -100.0),
    ]
    v = _choose(rows, nominal, Settings())
    assert all(r.significant for r in rows)
    want = "stribeck_friction" if everywhere else "coulomb_friction"
    assert v.chosen is not None and v.chosen.effects == (want,)


@pytest.mark.parametrize("share", [0.08, 0.03])
def test_a_breakaway_is_judged_on_what_coulomb_friction_left(share: float) -> None:
    """Coulomb friction explains 80 % of the nominal's held-out error; a Stribeck curve
    that explains ``share`` of the rest in every segment gains 1.6 % or 0.6 % of the
    nominal's, under ``min_gain``: it is kept when ``share`` passes ``nested_gain``
    (5 % of Coulomb's error), and Coulomb friction is named when it does not."""
    rng = np.random.default_rng(4)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = 0.2 * nominal
    rows = [
        _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), (1 - share) * coulomb, -120),
        _row(CoulombFriction(level_v=0.6), coulomb, -100.0),
    ]
    v = _choose(rows, nominal, Settings())
    want = "stribeck_friction" if share > Settings().nested_gain else "coulomb_friction"
    assert v.chosen is not None and v.chosen.effects == (want,)
    # Asked to halve Coulomb friction's error, the breakaway does not count, and the
    # report says why.
    v = _choose(rows, nominal, Settings(nested_gain=0.5))
    assert v.chosen is not None and v.chosen.effects == ("coulomb_friction",)
    assert v.nested is not None
    assert v.nested.member == "stribeck_friction" and not v.nested.kept
    assert v.nested.gain_over_simplest == pytest.approx(share)
    assert "stribeck_friction ranked first, but it explains" in nested_evidence(
        v.nested, "coulomb_friction"
    )


def test_a_stricter_nested_gain_is_not_capped_by_the_nominal_s_min_gain() -> None:
    """A Stribeck curve explaining 30 % of Coulomb friction's error (6 % of the
    nominal's, over ``min_gain``) is not kept when ``nested_gain`` asks 40 %: the
    family's rule is judged on Coulomb friction's error alone."""
    rng = np.random.default_rng(5)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = 0.2 * nominal
    rows = [
        _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), 0.7 * coulomb, -120),
        _row(CoulombFriction(level_v=0.6), coulomb, -100.0),
    ]
    for needed, want in ((0.25, "stribeck_friction"), (0.4, "coulomb_friction")):
        v = _choose(rows, nominal, Settings(nested_gain=needed))
        assert v.chosen is not None and v.chosen.effects == (want,)
        assert v.nested is not None and v.nested.kept is (want == "stribeck_friction")
    # Kept, its evidence says by how much; not kept, Coulomb friction's says why.
    assert nested_evidence(v.nested, "coulomb_friction").startswith(
        "; stribeck_friction ranked first, but it explains 30.0 % of coulomb_friction's"
    )
    v = _choose(rows, nominal, Settings(nested_gain=0.25))
    assert nested_evidence(v.nested, "stribeck_friction").startswith(
        "; it explains 30.0 % of coulomb_friction's held-out error"
    )
    assert "25.0 % needed" in nested_evidence(v.nested, "stribeck_friction")


def test_a_bigger_member_that_is_not_significant_is_reported_so() -> None:
    """Coulomb friction named first, beside a Stribeck curve with the better BIC whose
    velocity sits at the edge of its range: the report says it was not significant and
    why, not that it ranked below."""
    rng = np.random.default_rng(7)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=0.6), 0.4 * nominal, -120.0)
    stribeck = _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), 0.2 * nominal, -130.0)
    stribeck.at_edge = ["stribeck_velocity_m_s"]
    v = _choose([stribeck, coulomb], nominal, Settings())
    assert v.chosen is coulomb
    assert v.nested is not None
    assert v.nested.chosen_first is False and v.nested.significant is False
    assert nested_evidence(v.nested, "coulomb_friction") == (
        "; stribeck_friction: it is not significant on its own (at the edge of its search "
        "range: stribeck_velocity_m_s)"
    )


@pytest.mark.parametrize("fraction", [0.05, 0.0])
def test_sides_a_few_percent_apart_are_coulomb_friction_in_the_verdict(fraction: float) -> None:
    """Friction that differs by direction with sides of 2.62 and 2.70 V (80 mV apart,
    over ``nested_v``) explains a tenth of Coulomb friction's error in every segment:
    within ``nested_fraction`` of its level it is Coulomb friction (benchmark seed
    2008), and without that rule it would be named."""
    rng = np.random.default_rng(6)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=2.66), 0.2 * nominal, -100.0)
    asym = _row(AsymmetricFriction(positive_v=2.62, negative_v=2.70), 0.18 * nominal, -120.0)
    v = _choose([asym, coulomb], nominal, Settings(nested_fraction=fraction))
    assert v.chosen is (coulomb if fraction else asym)
    assert v.nested is not None and v.nested.same_levels is bool(fraction)
    if fraction:
        assert "its levels are coulomb_friction's under another name" in nested_evidence(
            v.nested, "coulomb_friction"
        )


@pytest.mark.parametrize(("negative_v", "nested"), [(2.70, True), (2.40, False), (0.19, False)])
def test_sides_within_a_share_of_their_level_are_one_level(negative_v: float, nested: bool) -> None:
    """Sides of 2.62 and 2.70 V are 80 mV apart, over ``nested_v`` (50 mV) but within
    ``nested_fraction`` (5 %) of the level: Coulomb friction under another name. Sides
    of 2.62 and 2.40 V, or a 0.13 V level beside 0.19 V (60 mV, 46 % of it), are
    not."""
    positive_v = 0.13 if negative_v == 0.19 else 2.62
    asym = true_fit(AsymmetricFriction(positive_v=positive_v, negative_v=negative_v))
    assert is_nested(asym, Settings()) is nested
    assert is_nested(asym, Settings(nested_fraction=0.0)) is False
    # The share is of the larger side, either way round: 2.50 and 2.63 V are 130 mV
    # apart, 5.2 % of the lower side and 4.9 % of the higher.
    for p, n in ((2.63, 2.50), (2.50, 2.63)):
        assert is_nested(true_fit(AsymmetricFriction(positive_v=p, negative_v=n)), Settings())


def test_the_weight_check_says_when_it_changes_the_verdict() -> None:
    """On z, Coulomb friction fitted with a weight term of -0.4 V (the carriage's is
    0.112 V) is friction that differs by direction with the carriage's weight (which
    explains about as much: 2 % less): the verdict becomes the asymmetric friction,
    and the diagnoser says why (users with an axis that carries no weight see it). A
    weight term 0.19 V off, as a new user's plant that follows the paper's equation
    gives with no asymmetry at all, is within ``weight_share`` (twice the carriage's)."""
    rng = np.random.default_rng(2)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=1.2), 0.4 * nominal, -120.0)
    inv_k1 = coulomb.fit.beta["inv_k1"]

    def weight(k3g_v: float) -> None:
        coulomb.fit = replace(
            coulomb.fit, beta={**coulomb.fit.beta, "gravity_over_k1": -k3g_v * inv_k1}
        )

    weight(-0.4)
    asym = _row(AsymmetricFriction(positive_v=1.8, negative_v=0.6), 0.41 * nominal, -110.0)
    v = _choose([coulomb, asym], nominal, Settings())
    assert v.chosen is asym
    assert v.weight_note is not None
    assert "weight term K3g = -0.4 V" in v.weight_note and "--axis" in v.weight_note
    # The family comparison is marked as overridden, and no evidence clause is made.
    assert v.nested is not None and v.nested.overridden_by_weight_check is True
    assert nested_evidence(v.nested, "asymmetric_friction") == ""
    # A weight term allowed to be off by 100 times the carriage's: the level stands.
    lax = replace(Settings(), weight_share=100.0)
    assert _choose([coulomb, asym], nominal, lax).chosen is coulomb
    # 0.30 V, 0.19 V off: the level stands at the default, not at half the carriage's.
    weight(0.30)
    assert _choose([coulomb, asym], nominal, Settings()).chosen is coulomb
    assert _choose([coulomb, asym], nominal, Settings(weight_share=0.5)).chosen is asym
    # With the carriage's own weight the level stands, and nothing is said.
    coulomb.fit = true_fit(CoulombFriction(level_v=1.2))
    v = _choose([coulomb, asym], nominal, Settings())
    assert v.chosen is coulomb and v.weight_note is None
    # Sides a few per cent apart are one level: no weight check turns Coulomb
    # friction into them (with the rule off, it does).
    weightless = true_fit(CoulombFriction(level_v=2.66))
    coulomb.fit = replace(
        weightless,
        beta={**weightless.beta, "gravity_over_k1": 0.4 * weightless.beta["inv_k1"]},
    )
    close = _row(AsymmetricFriction(positive_v=2.62, negative_v=2.70), 0.41 * nominal, -110.0)
    for fraction, want in ((0.05, coulomb), (0.0, close)):
        assert _choose([coulomb, close], nominal, Settings(nested_fraction=fraction)).chosen is want


@pytest.mark.parametrize(("asym_share", "want"), [(0.31, "asymmetric"), (0.45, "stribeck")])
def test_the_weight_check_leaves_a_friction_that_explains_clearly_more(
    asym_share: float, want: str
) -> None:
    """A Stribeck curve fitted on z with a weight term 0.3 V under the carriage's,
    beside friction that differs by direction (weight pinned): when the asymmetric
    friction explains about as much, the weight term is its stand-in and it is named;
    when the Stribeck curve explains clearly more (a third of the asymmetric friction's
    error, in every segment), the curve stands (benchmark seed 2001)."""
    rng = np.random.default_rng(4)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=0.6), 0.6 * nominal, -100.0)
    stribeck = _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), 0.3 * nominal, -130.0)
    stribeck.fit = replace(
        stribeck.fit,
        beta={**stribeck.fit.beta, "gravity_over_k1": 0.2 * stribeck.fit.beta["inv_k1"]},
    )
    asym = _row(AsymmetricFriction(positive_v=0.5, negative_v=0.3), asym_share * nominal, -110.0)
    v = _choose([stribeck, asym, coulomb], nominal, Settings())
    assert v.chosen is (asym if want == "asymmetric" else stribeck)
    assert (v.weight_note is not None) is (want == "asymmetric")


def test_nothing_significant_is_no_effect_and_the_gains_are_set_on_every_row() -> None:
    """Rows that gain under ``min_gain``, or whose interval reaches zero, or that are
    not physical, or that sit at an edge, are not chosen: the verdict is no effect.
    Every row still gets its gain and interval."""
    rng = np.random.default_rng(3)
    nominal = rng.uniform(0.9, 1.1, 200)
    small = _row(CoulombFriction(level_v=0.6), 0.985 * nominal, -200.0)  # 1.5 % < 2 %
    noisy = _row(StribeckFriction(running_v=0.4, breakaway_excess_v=1.5), nominal.copy(), -190.0)
    noisy.loss_heldout[:100] *= 0.5  # half the segments gain, half lose
    noisy.loss_heldout[100:] *= 1.4
    unphysical = _row(CoulombFriction(level_v=0.7), 0.5 * nominal, -180.0)
    unphysical.valid = False
    edge = _row(CoulombFriction(level_v=0.8), 0.5 * nominal, -170.0)
    edge.at_edge = ["level"]
    rows = [small, noisy, unphysical, edge]
    v = _choose(rows, nominal, Settings())
    assert v.chosen is None and v.nested is None
    assert small.heldout_gain == pytest.approx(0.015)
    assert noisy.gain_ci[0] < 0.0 < noisy.gain_ci[1]
    assert unphysical.heldout_gain == pytest.approx(0.5) and not unphysical.significant
    assert not edge.significant
    # The same rows with the edge gone: that one is chosen.
    edge.at_edge = []
    assert _choose(rows, nominal, Settings()).chosen is edge


def test_a_pair_is_kept_only_if_it_beats_its_best_member_clearly() -> None:
    """A pair is named only when it explains ``min_gain`` of the nominal's error (or
    half its best member's) beyond that member in every segment; a pair that adds 1 %
    is its best member."""
    rng = np.random.default_rng(8)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=0.6), 0.5 * nominal, -100.0)
    delay = Judged(
        spec=ModelSpec("paper", ("transport_delay",)),
        fit=true_fit(None),
        loss_heldout=0.8 * nominal,
        bic=-90.0,
    )
    for pair_share, want in ((0.49, coulomb), (0.3, None)):
        pair = Judged(
            spec=ModelSpec("paper", ("coulomb_friction", "transport_delay")),
            fit=true_fit(None),
            loss_heldout=pair_share * nominal,
            bic=-130.0,
        )
        base = Judged(spec=ModelSpec("paper"), fit=true_fit(None), loss_heldout=nominal, bic=0.0)
        v = choose(
            [pair, coulomb, delay], [coulomb, delay], base, settings=Settings(), base_params=Z
        )
        assert v.chosen is (want or pair)
        # Without the member's share, any gain held in every segment keeps the pair.
        loose = replace(Settings(), pair_share_of_member=0.0)
        v = choose([pair, coulomb, delay], [coulomb, delay], base, settings=loose, base_params=Z)
        assert v.chosen is pair
        # A pair's members are named best first, by their own gains.
        assert members_by_gain(pair, [coulomb, delay]) == ["coulomb_friction", "transport_delay"]


def test_found_effects_name_the_chosen_members_then_the_encoder_error() -> None:
    """The report's effects: the chosen row's effect with its fitted plug-in parameters,
    gain and interval, then the encoder's error with its p-value; their JSON form has
    the keys the report documents."""
    rng = np.random.default_rng(9)
    nominal = rng.uniform(0.9, 1.1, 200)
    coulomb = _row(CoulombFriction(level_v=0.6), 0.5 * nominal, -100.0)
    v = _choose([coulomb], nominal, Settings())
    enc = EncoderTest(
        decided=True, present=True, expected_counts=40.0, observed_counts=2.0, p_value=1e-6
    )
    found = found_effects(v, [coulomb], enc)
    assert [f.name for f in found] == ["coulomb_friction", "encoder_direction_error"]
    first = found[0]
    assert isinstance(first, FoundEffect)
    assert first.params == pytest.approx({"level_v": 0.6})
    assert first.heldout_gain == pytest.approx(0.5)
    assert "explains 50.0 % of the nominal's held-out error" in first.evidence
    assert set(first.as_dict()) == {
        "name",
        "params",
        "heldout_gain",
        "heldout_gain_ci95",
        "evidence",
    }
    assert found[1].as_dict()["p_value"] == 1e-6 and found[1].params == {}
    assert found_effects(Verdict(None), [coulomb], None) == []


def test_bic_charges_each_parameter_the_log_of_the_samples() -> None:
    """BIC = n ln(loss / n) + k ln(n), with ``n`` scaled by the effective share."""
    assert bic(2.0, 100, 3, 1.0) == pytest.approx(100 * np.log(0.02) + 3 * np.log(100))
    assert bic(2.0, 100, 3, 0.5) == pytest.approx(50 * np.log(0.02) + 3 * np.log(50))
    assert bic(1.0, 100, 4, 1.0) - bic(1.0, 100, 3, 1.0) == pytest.approx(np.log(100))
