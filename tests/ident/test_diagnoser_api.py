"""The Diagnoser as a scikit-learn estimator: parameters, clone, repr, validation, the
not-fitted error and the input it expects."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from sklearn.base import clone

from telesurg_env.params import paper_axis
from telesurg_ident.data import Recording
from telesurg_ident.diagnose import Diagnoser, NotFittedError
from telesurg_ident.generator import make_case
from telesurg_ident.select import SETTINGS_RANGES, Settings


@pytest.fixture(scope="module")
def fitted() -> tuple[Diagnoser, Recording]:
    """A quick fit: a 3 s generated PI recording, the nominal model only."""
    rec = make_case(12, effect=None, encoder="paper", duration_s=3.0).recording
    return Diagnoser(candidates=(), resimulate_closed_loop=False).fit(rec), rec


def test_get_params_are_the_constructor_arguments() -> None:
    d = Diagnoser("linear", refine=3, min_gain=0.1, window_s=0.02)
    params = d.get_params()
    assert set(params) == {
        "nominal",
        "candidates",
        "base_params",
        "min_gain",
        "cutoff_hz",
        "window_s",
        "refine",
        "resimulate_closed_loop",
        "input_model",
        "settings",
    }
    assert params["nominal"] == "linear" and params["refine"] == 3
    assert params["min_gain"] == 0.1 and params["window_s"] == 0.02
    assert Diagnoser(**params).get_params() == params


def test_clone_gives_an_unfitted_copy_with_the_same_parameters(
    fitted: tuple[Diagnoser, Recording],
) -> None:
    d, _ = fitted
    c = clone(d)
    assert c is not d and c.get_params() == d.get_params()
    with pytest.raises(NotFittedError, match="not fitted"):
        c.report()
    settings = Settings(n_bootstrap=500)
    c = clone(Diagnoser(refine=4, settings=settings, base_params=paper_axis("x")))
    assert c.refine == 4 and c.settings == settings and c.base_params == paper_axis("x")


def test_scikit_learns_check_is_fitted_reads_the_diagnoser(
    fitted: tuple[Diagnoser, Recording],
) -> None:
    from sklearn.exceptions import NotFittedError as SklearnNotFitted
    from sklearn.utils.validation import check_is_fitted

    d, _ = fitted
    check_is_fitted(d)
    with pytest.raises(SklearnNotFitted):
        check_is_fitted(Diagnoser())
    with pytest.raises(SklearnNotFitted):
        check_is_fitted(clone(d))


def test_set_params_checks_like_the_constructor_and_changes_nothing_on_error() -> None:
    d = Diagnoser()
    assert d.set_params(refine=5, nominal="linear") is d
    assert (d.refine, d.nominal) == (5, "linear")
    with pytest.raises(ValueError, match=r"refine must be an integer in \[0, 10\]"):
        d.set_params(refine=-3, nominal="paper")
    assert (d.refine, d.nominal) == (5, "linear")
    with pytest.raises(ValueError, match=r"invalid parameter\(s\) \['alpha'\]"):
        d.set_params(alpha=2)
    # A new settings object brings its min_gain unless min_gain was set on its own
    # (the parameters stay as given: None is the settings' own).
    assert d.set_params(settings=Settings(min_gain=0.2)).min_gain is None
    assert d._min_gain == 0.2
    d = Diagnoser(min_gain=0.1).set_params(settings=Settings(min_gain=0.2))
    assert d.min_gain == 0.1 and d._min_gain == 0.1
    assert d.set_params(base_params=None).get_params()["base_params"] is None


# (scikit-learn recommends checking the parameters in fit; the Diagnoser checks them
# when it is made and in set_params, so that a bad one fails before any work, and
# scikit-learn's check says so in a warning for each parameter it tries to break.)
@pytest.mark.filterwarnings("ignore:.*recommended to delay parameter validation:UserWarning")
def test_scikit_learns_own_estimator_checks_pass() -> None:
    """scikit-learn's checks of an estimator's parameters: defaults stored as given
    (None stays None), ``set_params`` then ``get_params`` gives back what was set, and
    clone's identity check, also for a list of candidates."""
    from sklearn.utils.estimator_checks import (
        check_get_params_invariance,
        check_parameters_default_constructible,
        check_set_params,
    )

    check_parameters_default_constructible("Diagnoser", Diagnoser())
    check_set_params("Diagnoser", Diagnoser())
    check_get_params_invariance("Diagnoser", Diagnoser())
    c = clone(Diagnoser(candidates=["coulomb_friction"], settings=Settings(min_gain=0.1)))
    assert c.candidates == ["coulomb_friction"] and c._min_gain == 0.1


def test_repr_shows_the_parameters_that_differ_from_the_defaults() -> None:
    assert repr(Diagnoser()) == "Diagnoser()"
    assert repr(Diagnoser("linear", refine=3)) == "Diagnoser(nominal='linear', refine=3)"
    assert repr(Diagnoser(min_gain=0.05)) == "Diagnoser(min_gain=0.05)"
    # Settings show only what differs from their defaults.
    assert repr(Diagnoser(settings=Settings(min_gain=0.1))) == (
        "Diagnoser(settings=Settings(min_gain=0.1))"
    )
    assert repr(Settings()) == "Settings()"


def test_not_fitted_error_is_a_value_error_and_an_attribute_error() -> None:
    assert issubclass(NotFittedError, ValueError)
    assert issubclass(NotFittedError, AttributeError)
    with pytest.raises(ValueError, match="not fitted"):
        Diagnoser().predict(make_case(1, effect=None, duration_s=3.0).recording)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"refine": -3}, ValueError, r"refine must be an integer in \[0, 10\], got -3"),
        ({"refine": 2.5}, ValueError, r"refine must be an integer"),
        ({"refine": True}, ValueError, r"refine must be an integer"),
        ({"min_gain": -1}, ValueError, r"min_gain must be a number in \[0, 1\), got -1"),
        ({"min_gain": 1.0}, ValueError, r"min_gain must be a number in \[0, 1\)"),
        ({"cutoff_hz": 0.0}, ValueError, r"cutoff_hz must be a number > 0"),
        ({"window_s": math.nan}, ValueError, r"window_s must be a number > 0"),
        ({"window_s": math.inf}, ValueError, r"window_s must be a number > 0"),
        ({"settings": {"min_gain": 0.1}}, TypeError, r"settings must be a .*Settings"),
        ({"candidates": "coulomb_friction"}, TypeError, r"sequence of effect names"),
        ({"base_params": "z"}, TypeError, r"base_params must be a .*AxisParams"),
        ({"resimulate_closed_loop": "no"}, TypeError, r"resimulate_closed_loop must be True"),
    ],
)
def test_constructor_arguments_are_checked(kwargs: dict, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        Diagnoser(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        # "alpha" is one minus the interval's confidence
        ({"confidence": 2}, r"settings.confidence must be a number in \(0, 1\), got 2"),
        ({"n_segments": 1}, r"settings.n_segments must be an integer >= 2"),
        ({"n_segments": 2.5}, r"settings.n_segments must be an integer"),
        ({"heldout_fraction": 1.0}, r"heldout_fraction"),
        ({"edge_fraction": 0.5}, r"edge_fraction .* \[0, 0.5\)"),
        ({"min_gain": math.nan}, r"settings.min_gain must be a number in \[0, 1\)"),
        ({"still_m_s": math.inf}, r"settings.still_m_s must be a number >= 0 and finite"),
    ],
)
def test_settings_are_checked_when_made(kwargs: dict, match: str) -> None:
    """A Settings out of the range its use allows is refused when it is made (so also by
    ``dataclasses.replace``), naming the field and the range; every field has a range."""
    with pytest.raises(ValueError, match=match):
        Settings(**kwargs)
    with pytest.raises(ValueError, match=match):
        replace(Settings(), **kwargs)
    assert set(SETTINGS_RANGES) == {f.name for f in fields(Settings)}


def test_predict_on_a_bare_array_says_what_it_expects(
    fitted: tuple[Diagnoser, Recording],
) -> None:
    d, rec = fitted
    arr = np.column_stack([rec.t, rec.u, rec.x])
    for method in (d.predict, d.score, d.error_pct):
        with pytest.raises(TypeError, match=r"expects a Recording .* bare numpy array of shape"):
            method(arr)
    with pytest.raises(TypeError, match=r"Diagnoser.fit expects a Recording"):
        Diagnoser().fit(arr)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"model must be one of \('extended', 'nominal'\)"):
        d.predict(rec, model="best")
    assert d.predict(rec).shape == d.predict(rec, model="nominal").shape


def test_predict_and_score_stop_on_a_unit_slip_as_fit_does(
    fitted: tuple[Diagnoser, Recording],
) -> None:
    """u in millivolts stops predict, score and error_pct as it stops fit (they would
    otherwise score it, better than the data in volts)."""
    from dataclasses import replace

    from telesurg_ident.data import DataError

    d, rec = fitted
    mv = replace(rec, u=1000.0 * rec.u, name="in_mV")
    for method in (d.predict, d.score, d.error_pct):
        with pytest.raises(DataError, match=r"in_mV: column 'u' reaches .* is u in mV"):
            method(mv)


def test_fit_checks_a_recording_built_in_python_like_a_loaded_file() -> None:
    """The API gets the command line's checks: clock time stamps, an absurd cell (named
    by its row), a reference in mm stop before any fit; a reference beyond the stops is
    a warning."""
    from telesurg_ident.data import DataError

    t = np.arange(3001) / 100.0
    u = 6.0 * np.sin(t)
    x = 0.05 * np.sin(t)
    with pytest.raises(DataError, match=r"column 't' is 1.7e\+09 .*t - t\[0\]"):
        Diagnoser().fit(Recording(t + 1.7e9, u, x, name="epoch"))
    bad = x.copy()
    bad[1234] = 1e300
    with pytest.raises(DataError, match=r"column 'x' is 1e\+300 at data row 1235"):
        Diagnoser().fit(Recording(t, u, bad, name="cell"))
    with pytest.raises(DataError, match=r"column 'ref' spans .* is ref in mm"):
        Diagnoser().fit(Recording(t, u, x, ref=1000.0 * x, name="mm"))
    from telesurg_ident.data import check_plausible

    warned = check_plausible(
        Recording(t, u, x, ref=x + 0.5, name="off"), supply_v=13.8, travel_m=(-0.2, 0.2)
    )
    assert any("column 'ref' reaches" in w and "zeroed like x" in w for w in warned)


def test_a_required_loop_law_that_is_not_there_is_one_clear_error() -> None:
    from telesurg_ident.data import DataError

    t = np.arange(3001) / 100.0
    rec = Recording(t, 6.0 * np.sin(t), 0.05 * np.sin(t), name="noref")
    with pytest.raises(DataError, match=r"--input-model loop_law\) needs a PI law") as err:
        Diagnoser(input_model="loop_law").fit(rec)
    assert "no reference column" in str(err.value) and "used as it is" not in str(err.value)
