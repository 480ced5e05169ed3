"""The polish's Nelder-Mead (``telesurg_ident.search``) is scipy's, step for step, and
stays so when its objective stops a trial once the trial has lost."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from telesurg_ident.search import nelder_mead


def _rosenbrock(z: np.ndarray) -> float:
    return float(np.sum(100.0 * (z[1:] - z[:-1] ** 2) ** 2 + (1.0 - z[:-1]) ** 2))


def _bowl(z: np.ndarray) -> float:
    # A tilted quadratic whose minimum lies outside the box: the bounds act.
    return float(np.sum((z - np.array([2.0, -1.0, 0.5])[: z.size]) ** 2 * np.arange(1, z.size + 1)))


CASES = [
    (_rosenbrock, np.array([[-1.2, 1.0], [-0.9, 1.0], [-1.2, 1.3]]), (-2.0, 2.0), 200),
    (_rosenbrock, np.array([[-1.2, 1.0], [-0.9, 1.0], [-1.2, 1.3]]), (-2.0, 2.0), 17),
    (_rosenbrock, np.array([[0.0, 0.0, 0.0], [0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.5]]), (-1, 3), 60),
    # Vertices beyond the upper bound are reflected into the box, as scipy does.
    (
        _bowl,
        np.array([[0.2, 0.1, 0.0], [1.4, 0.1, 0.0], [0.2, 0.6, 0], [0.2, 0.1, 0.9]]),
        (0, 1),
        40,
    ),
    (_bowl, np.array([[0.5, 0.5], [0.75, 0.5], [0.5, 0.3]]), (0.0, 1.0), 9),
]


def _ours(cost, simplex, box, maxfev):  # type: ignore[no-untyped-def]
    n = simplex.shape[1]
    lower, upper = np.full(n, box[0], dtype=float), np.full(n, box[1], dtype=float)
    return nelder_mead(cost, simplex, lower, upper, maxfev=maxfev, xatol=1e-6, fatol=1e-9)


def _scipy(f, simplex, box, maxfev):  # type: ignore[no-untyped-def]
    n = simplex.shape[1]
    return minimize(
        f,
        simplex[0],
        method="Nelder-Mead",
        bounds=[box] * n,
        options={"initial_simplex": simplex, "maxfev": maxfev, "xatol": 1e-6, "fatol": 1e-9},
    )


@pytest.mark.parametrize("case", range(len(CASES)))
def test_nelder_mead_takes_scipys_steps(case: int) -> None:
    """The same points, the same answer and the same number of calls as
    :func:`scipy.optimize.minimize` (bounded Nelder-Mead from a given simplex), up to
    a budget that runs out in the middle of a shrink."""
    f, simplex, box, maxfev = CASES[case]
    ours_points: list[np.ndarray] = []
    theirs_points: list[np.ndarray] = []

    def ours_f(z: np.ndarray, bound: float) -> float:
        ours_points.append(z.copy())
        return f(z)

    def theirs_f(z: np.ndarray) -> float:
        theirs_points.append(z.copy())
        return f(z)

    ours = _ours(ours_f, simplex, box, maxfev)
    theirs = _scipy(theirs_f, simplex, box, maxfev)
    assert np.array_equal(np.array(ours_points), np.array(theirs_points))
    assert np.array_equal(ours.x, theirs.x)
    assert ours.fun == theirs.fun and ours.nfev == theirs.nfev


@pytest.mark.parametrize("case", range(len(CASES)))
def test_a_trial_stopped_once_it_has_lost_changes_nothing(case: int) -> None:
    """Told what each trial must beat, an objective that answers ``inf`` as soon as a
    trial is known to exceed it (here: whenever it does) leaves the search scipy's; and
    the bound it is told is never one the trial would have beaten."""
    f, simplex, box, maxfev = CASES[case]
    stopped = 0

    def bounded(z: np.ndarray, bound: float) -> float:
        nonlocal stopped
        value = f(z)
        if value > bound:
            stopped += 1
            return math.inf
        return value

    ours = _ours(bounded, simplex, box, maxfev)
    theirs = _scipy(f, simplex, box, maxfev)
    assert np.array_equal(ours.x, theirs.x)
    assert ours.fun == theirs.fun and ours.nfev == theirs.nfev
    if maxfev >= 40:
        assert stopped > 0  # (the bound was used)


def test_the_simplex_must_have_one_more_row_than_columns() -> None:
    with pytest.raises(ValueError, match=r"shape \(N \+ 1, N\)"):
        nelder_mead(
            lambda z, b: 0.0,
            np.zeros((2, 2)),
            np.zeros(2),
            np.ones(2),
            maxfev=5,
            xatol=1e-3,
            fatol=1e-3,
        )


def test_bounds_and_budget_are_checked() -> None:
    simplex = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])
    with pytest.raises(ValueError, match="lower bound is greater"):
        nelder_mead(lambda z, b: 0.0, simplex, np.ones(2), np.zeros(2), maxfev=5, xatol=0, fatol=0)
    with pytest.raises(ValueError, match="finite maxfev"):
        _ours(lambda z, b: 0.0, simplex, (0.0, 1.0), math.inf)
