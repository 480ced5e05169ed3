"""The encoder test (``telesurg_ident.encoder``) on records built by hand: a carriage
that coasts on after each reversal of the command (a quadrature encoder shows it), one
whose record shows no coasting (the paper's single-channel encoder counts it
backwards), against a model that predicts the coasting, and the thresholds of
``Settings`` that decide between them."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from telesurg_ident.data import Recording
from telesurg_ident.encoder import EncoderTest, coasting_travel, encoder_test
from telesurg_ident.select import Settings

DT = 1e-3
RES = 1e-5  # the record's encoder step (m)
SPEED = 0.05  # m/s before each reversal
TAU = 0.004  # the model's time constant (s): it coasts SPEED * TAU = 0.2 mm


def record(coasts: bool, n_flips: int = 6) -> tuple[Recording, np.ndarray]:
    """A record whose command reverses every 0.2 s while the carriage moves at SPEED
    the old way, and the model's motion: after each reversal to direction ``d`` the
    velocity is ``d SPEED (1 - 2 exp(-t / TAU))``, so the carriage coasts on the old
    way for ``SPEED TAU (1 - ln 2)`` before it turns. The record shows that coasting
    (``coasts``: a quadrature encoder) or counts it backwards (the single-channel one)."""
    n = 200 * (n_flips + 1)
    k = np.arange(n + 1)
    u = np.where((k // 200) % 2 == 0, 8.0, -8.0)
    x_model, x_true = np.empty(n + 1), np.empty(n + 1)
    x0 = 0.0
    for start in range(0, n + 1, 200):
        seg = np.arange(start, min(start + 200, n + 1))
        t = (seg - start) * DT
        d = 1.0 if u[start] > 0 else -1.0
        if start == 0:
            travel = SPEED * t  # at speed from the start
        else:
            travel = d * SPEED * (t - 2 * TAU * (1 - np.exp(-t / TAU)))
        x_model[seg] = x0 + travel
        # The single-channel encoder counts every edge in the command's direction.
        x_true[seg] = x_model[seg] if coasts or start == 0 else x0 + d * np.abs(travel)
        x0 = x_model[seg[-1]] + (
            d * SPEED * DT if start == 0 else d * SPEED * (1 - 2 * np.exp(-t[-1] / TAU)) * DT
        )
    x_rec = np.round(x_true / RES) * RES
    return Recording(k * DT, u, x_rec), x_model


#: The coasting the model predicts after each reversal (m).
COAST_M = SPEED * TAU * (1 - np.log(2))


def fake_simulator(x_model: np.ndarray) -> object:
    """A model's simulator whose replay is the given motion (the test of the counting,
    not of the physics: the replay is tested against the env elsewhere)."""

    def simulator(fit: object, dt: float) -> object:
        return SimpleNamespace(replay=lambda *a, **k: SimpleNamespace(x=x_model))

    return simulator


FIT = SimpleNamespace(theta={"tau_s": TAU})


def test_coasting_after_reversals_is_counted_in_the_model_and_the_record() -> None:
    rec, model = record(coasts=True)
    expected, observed = coasting_travel(rec, FIT, fake_simulator(model), Settings())
    # Six reversals, each with the model's coasting, measured from the record's reading
    # at the reversal (half a count off at most) to the sample nearest the turn (the
    # carriage turns at TAU ln 2 = 2.8 ms, within half a 1 ms sample: under 2 um).
    assert expected == pytest.approx(6 * COAST_M, abs=6 * (RES / 2 + 2e-6))
    assert observed == pytest.approx(expected, abs=6 * RES)


def test_the_reversal_settings_decide_what_is_counted() -> None:
    """Reversals slower than ``encoder_min_speed_m_s`` are not counted (none here at
    10 m/s), and a window of a tenth of a time constant (three samples at least) sees
    less of the coasting than the six that see all of it."""
    rec, model = record(coasts=True)
    sim = fake_simulator(model)
    none = coasting_travel(rec, FIT, sim, replace(Settings(), encoder_min_speed_m_s=10.0))
    assert none == (0.0, 0.0)
    full = coasting_travel(rec, FIT, sim, Settings())
    short = coasting_travel(rec, FIT, sim, replace(Settings(), encoder_window_taus=0.1))
    assert 0.0 < short[0] < 0.97 * full[0]


def test_a_record_that_shows_the_coasting_has_a_quadrature_encoder() -> None:
    rec, model = record(coasts=True)
    out = encoder_test([rec], FIT, fake_simulator(model), Settings())
    assert out.decided and out.present is False and out.p_value == 1.0
    assert out.as_dict() == {
        "decided": True,
        "present": False,
        "expected_counts": out.expected_counts,
        "observed_counts": out.observed_counts,
        "p_value": 1.0,
    }


def test_a_record_that_shows_no_coasting_has_the_single_channel_encoder() -> None:
    rec, model = record(coasts=False)
    out = encoder_test([rec], FIT, fake_simulator(model), Settings())
    assert out.decided and out.present is True
    assert out.observed_counts < 0.05 * out.expected_counts
    assert out.p_value is not None and out.p_value < 1e-6


def test_the_share_of_the_expected_coasting_decides() -> None:
    """Present where the record shows under ``encoder_present_share`` of the coasting
    the model expects: a record that shows all of it is judged present only with a
    share above what it shows."""
    rec, model = record(coasts=True)
    out = encoder_test([rec], FIT, fake_simulator(model), Settings())
    shown = out.observed_counts / out.expected_counts
    assert 0.9 < shown <= 1.0
    for share, present in ((0.99 * shown, False), (min(1.0, 1.01 * shown), True)):
        if shown == 1.0 and present:
            continue  # (a share of 1 cannot exceed all of it)
        # (Any p-value reports it: the share's rule alone is tested here.)
        s = replace(Settings(), encoder_present_share=share, encoder_report_p_value=1.0)
        assert encoder_test([rec], FIT, fake_simulator(model), s).present is present


def test_no_coasting_seen_is_reported_only_where_its_p_value_is_small() -> None:
    """One reversal: the model expects about 6 counts of coasting and the record shows
    none, which a quadrature encoder gives with p = 0.05: the data cannot decide (a new
    user's record was reported to have the error at p = 0.10). At a threshold above that
    p, it is reported."""
    rec, model = record(coasts=False, n_flips=1)
    out = encoder_test([rec], FIT, fake_simulator(model), Settings())
    assert 4.0 < out.expected_counts < 8.0 and out.observed_counts < 1.0
    assert not out.decided and out.present is None
    assert out.reason is not None and "too little coasting to tell" in out.reason
    assert "(under 0.01 needed)" in out.reason
    loose = encoder_test(
        [rec], FIT, fake_simulator(model), replace(Settings(), encoder_report_p_value=0.2)
    )
    assert loose.present is True and 0.01 < loose.p_value < 0.2


def test_too_little_coasting_decides_nothing() -> None:
    rec, model = record(coasts=False)
    out = encoder_test(
        [rec], FIT, fake_simulator(model), replace(Settings(), encoder_min_expected_counts=1e6)
    )
    assert out == EncoderTest(
        decided=False,
        present=None,
        expected_counts=out.expected_counts,
        observed_counts=out.observed_counts,
        reason="too few reversals of the command while moving: the data cannot decide",
    )
    assert "p_value" not in out.as_dict() and out.as_dict()["reason"].startswith("too few")


def test_the_encoder_s_error_is_reported_in_a_sentence() -> None:
    """The summary printed the test's raw dict ("effect found: encoder_direction_error
    (; channel unit V): {'decided': True, ...}"); it is a sentence with the counts and
    the p-value, and the figures stay in the report's ``encoder_test``."""
    from telesurg_ident.verdict import Verdict, found_effects

    test = EncoderTest(
        decided=True, present=True, expected_counts=12.34, observed_counts=0.0, p_value=2e-3
    )
    (found,) = found_effects(Verdict(None, None), [], test)
    assert found.name == "encoder_direction_error" and found.params == {}
    assert found.evidence == (
        "after the command's reversals the model expects 12.3 counts of coasting on and "
        "the record shows 0.0 (Poisson p = 0.002): a single-channel encoder counts that "
        "coasting backwards"
    )
    absent = EncoderTest(
        decided=True, present=False, expected_counts=12.0, observed_counts=11.0, p_value=1.0
    )
    assert found_effects(Verdict(None, None), [], absent) == []
    assert absent.sentence().endswith("a quadrature encoder's reading")
    undecided = EncoderTest(False, None, 1.0, 0.0, reason="too few reversals")
    assert undecided.sentence() == "undecided: too few reversals"
