"""The polish's search: scipy's bounded Nelder-Mead, told what each trial must beat.

Every trial of the output-error polish is a replay of the record by the simulator
(:meth:`~telesurg_env.simulator.AxisSimulator.replay`), and most trials of a
Nelder-Mead search are only compared with one value of its simplex: a reflected point
that is worse than the worst vertex is never kept, nor is an expansion worse than its
reflection. Such a trial need not be simulated to the end once its summed error has
passed that value (the replay's ``budget``). :func:`scipy.optimize.minimize` cannot
tell its objective that value, so :func:`nelder_mead` takes scipy's steps itself: the
same simplex, the same points and the same answer as
``minimize(method="Nelder-Mead", bounds=..., options={"initial_simplex": ...,
"maxfev": ..., "xatol": ..., "fatol": ...})`` (scipy 1.17; the test suite holds the
two to each other point for point), with each trial given the value it must beat.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["BoundedCost", "Search", "nelder_mead"]

#: ``cost(z, bound)``: the objective at ``z``, or ``inf`` if it is known to exceed
#: ``bound`` (never ``inf`` for a finite value at or below ``bound``).
BoundedCost = Callable[[np.ndarray, float], float]


@dataclass(frozen=True)
class Search:
    """What :func:`nelder_mead` found: the best vertex ``x`` and its value ``fun``,
    and the objective's calls ``nfev`` (scipy's ``OptimizeResult`` fields)."""

    x: np.ndarray
    fun: float
    nfev: int


class _Spent(Exception):
    """The evaluation budget ran out (scipy's ``_MaxFuncCallError``)."""


def nelder_mead(
    cost: BoundedCost,
    simplex: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    maxfev: int,
    xatol: float,
    fatol: float,
) -> Search:
    """Minimise ``cost`` from the initial ``simplex`` (``N + 1`` rows of ``N``) within
    ``[lower, upper]``, with scipy's standard coefficients (reflection 1, expansion 2,
    contraction and shrink 1/2), stopping after ``maxfev`` calls or when the simplex
    is within ``xatol`` and its values within ``fatol``.

    A trial whose value is only compared with one number is asked ``cost(z, bound)``
    with that number; an ``inf`` answer (the value exceeds ``bound``) takes the branch
    the true value would, so the search is scipy's whatever the objective answers.
    """
    sim = np.array(simplex, dtype=np.float64)
    n = sim.shape[1] if sim.ndim == 2 else -1
    if sim.shape != (n + 1, n):
        raise ValueError(f"simplex must have shape (N + 1, N), got {sim.shape}")
    if np.any(lower > upper):
        raise ValueError("nelder_mead: a lower bound is greater than its upper bound")
    if not math.isfinite(maxfev):
        # (scipy then caps the iterations at 200 N; the polish always gives a budget.)
        raise ValueError(f"nelder_mead needs a finite maxfev, got {maxfev}")
    # As scipy: vertices beyond the upper bound reflected into it, then clipped.
    sim = np.clip(np.where(sim > upper, 2 * upper - sim, sim), lower, upper)
    calls = 0

    def f(z: np.ndarray, bound: float = math.inf) -> float:
        nonlocal calls
        if calls >= maxfev:
            raise _Spent
        calls += 1
        return float(cost(np.copy(z), bound))

    fsim = np.full(n + 1, np.inf)
    try:
        for k in range(n + 1):
            fsim[k] = f(sim[k])
    except _Spent:
        pass
    order = np.argsort(fsim)
    sim, fsim = np.take(sim, order, 0), np.take(fsim, order, 0)
    while calls < maxfev:
        try:
            if (
                np.max(np.ravel(np.abs(sim[1:] - sim[0]))) <= xatol
                and np.max(np.abs(fsim[0] - fsim[1:])) <= fatol
            ):
                break
            xbar = np.add.reduce(sim[:-1], 0) / n
            xr = np.clip(2.0 * xbar - sim[-1], lower, upper)
            # Kept only if better than the worst vertex (then its value counts).
            fxr = f(xr, fsim[-1])
            if fxr < fsim[0]:
                xe = np.clip(3.0 * xbar - 2.0 * sim[-1], lower, upper)
                fxe = f(xe, fxr)  # kept only if better than the reflection
                if fxe < fxr:
                    sim[-1], fsim[-1] = xe, fxe
                else:
                    sim[-1], fsim[-1] = xr, fxr
            elif fxr < fsim[-2]:
                sim[-1], fsim[-1] = xr, fxr
            else:
                shrink = False
                if fxr < fsim[-1]:
                    xc = np.clip(1.5 * xbar - 0.5 * sim[-1], lower, upper)
                    fxc = f(xc, fxr)
                    if fxc <= fxr:
                        sim[-1], fsim[-1] = xc, fxc
                    else:
                        shrink = True
                else:
                    xcc = np.clip(0.5 * xbar + 0.5 * sim[-1], lower, upper)
                    fxcc = f(xcc, fsim[-1])
                    if fxcc < fsim[-1]:
                        sim[-1], fsim[-1] = xcc, fxcc
                    else:
                        shrink = True
                if shrink:
                    for j in range(1, n + 1):
                        sim[j] = np.clip(sim[0] + 0.5 * (sim[j] - sim[0]), lower, upper)
                        fsim[j] = f(sim[j])
        except _Spent:
            pass
        order = np.argsort(fsim)
        sim, fsim = np.take(sim, order, 0), np.take(fsim, order, 0)
    return Search(x=sim[0], fun=float(np.min(fsim)), nfev=calls)
