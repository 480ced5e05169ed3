"""The PI's law over a whole record (``baselines.pi.pi_law``) is the controller's own:
the identification reconstructs a recording's input with it."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.pi import pi_law
from telesurg_env.effects import CoulombFriction
from telesurg_env.params import paper_axis
from telesurg_ident.resim import closed_loop


@pytest.fixture(scope="module")
def hard_record() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The paper's z axis under a stiff PI at 100 Hz: 0.15 m jumps saturate the supply
    and clamp the integrator, and an 8 s dwell on target switches the PWM off."""
    dt = 0.01
    t = np.arange(0.0, 30.0, dt)
    ref = np.where(t < 1.0, 0.0, np.where(t < 6.0, 0.15, np.where(t < 17.0, -0.05, 0.1)))
    u, x = closed_loop(
        paper_axis("z"), [CoulombFriction(level_v=1.5)], ref, dt, kp_v_m=120.0, ki_v_m_s=400.0
    )
    return ref, u, x, dt


def test_it_gives_the_controllers_own_output_period_for_period(hard_record) -> None:
    ref, u, x, dt = hard_record
    supply = paper_axis("z").supply_v
    e = (ref - x)[:-1]
    off = u[:-1] == 0.0  # the power-saving rule's decision, read off the output
    law, w, _ = pi_law(e, off, dt, 120.0, 400.0, supply, supply)
    # The record exercises all of the law's branches.
    assert np.any(np.abs(u) >= supply - 1e-6), "saturated"
    assert np.any(np.abs(w) >= supply - 1e-9), "integrator clamped"
    assert off[200:].sum() > 100, "PWM off on target"
    # The action is a float32 share of the supply: equal to its rounding.
    assert np.max(np.abs(law - u[:-1])) < 1e-5
    # Another integrator rule is another law: without the clamp the output differs.
    unclamped, _, _ = pi_law(e, off, dt, 120.0, 400.0, 1e6, supply)
    assert np.max(np.abs(unclamped - u[:-1])) > 1.0


def test_its_jacobian_is_the_derivative_of_its_output(hard_record) -> None:
    ref, u, x, dt = hard_record
    e = (ref - x)[:-1]
    off = u[:-1] == 0.0
    off[:150] = False  # running from the start, so the starting integral counts
    p = np.array([120.0, 400.0, 0.3, 9.0])  # a limit under the supply: clamps often
    _, _, jac = pi_law(e, off, dt, p[0], p[1], p[3], 13.8, p[2], False, True)
    for i, h in enumerate((1e-4, 1e-4, 1e-6, 1e-6)):
        hi, lo = p.copy(), p.copy()
        hi[i] += h
        lo[i] -= h
        num = (
            pi_law(e, off, dt, hi[0], hi[1], hi[3], 13.8, hi[2])[0]
            - pi_law(e, off, dt, lo[0], lo[1], lo[3], 13.8, lo[2])[0]
        ) / (2 * h)
        # Away from the samples where a clamp or the saturation switches between the
        # two points, the derivative is exact.
        same = np.abs(num - jac[:, i]) < 1e-6 * max(1.0, np.max(np.abs(num)))
        assert same.mean() > 0.99, i
        assert np.any(jac[:, i] != 0.0), i


def _other_loop(e: np.ndarray, kp: float, ki: float, dt: float, supply: float, first: bool):
    """Another loop's PI, written out: conditional integration (no advance while the
    output before it is saturated with the error pushing further), the integrator
    clamped at the supply, the output from the integral after (``first``) or before
    its advance."""
    w, out = 0.0, np.empty(e.size)
    for k, ek in enumerate(e):
        before = kp * ek + w
        held = (before > supply and ek > 0) or (before < -supply and ek < 0)
        after = w if held else min(max(w + ki * ek * dt, -supply), supply)
        out[k] = min(max(kp * ek + (after if first else w), -supply), supply)
        w = after
    return out


@pytest.mark.parametrize("first", [True, False])
def test_conditional_integration_is_that_loops_law(hard_record, first: bool) -> None:
    ref, _, x, dt = hard_record
    e = (ref - x)[:-1]
    off = np.zeros(e.size, dtype=bool)
    law = pi_law(e, off, dt, 120.0, 400.0, 13.8, 13.8, 0.0, False, False, True, first)[0]
    assert np.max(np.abs(law - _other_loop(e, 120.0, 400.0, dt, 13.8, first))) < 1e-12
    # A different law from the project's clamp on this record (its jumps saturate).
    clamp = pi_law(e, off, dt, 120.0, 400.0, 13.8, 13.8, 0.0)[0]
    assert np.max(np.abs(law - clamp)) > 1.0


@pytest.mark.parametrize("first", [True, False])
def test_conditional_integrations_jacobian_is_its_derivative(hard_record, first: bool) -> None:
    ref, u, x, dt = hard_record
    e = (ref - x)[:-1]
    off = u[:-1] == 0.0
    off[:150] = False
    p = np.array([120.0, 400.0, 0.3, 9.0])

    def law(q: np.ndarray, jacobian: bool = False) -> tuple:
        return pi_law(e, off, dt, q[0], q[1], q[3], 13.8, q[2], False, jacobian, True, first)

    jac = law(p, True)[2]
    for i, h in enumerate((1e-4, 1e-4, 1e-6, 1e-6)):
        hi, lo = p.copy(), p.copy()
        hi[i] += h
        lo[i] -= h
        num = (law(hi)[0] - law(lo)[0]) / (2 * h)
        same = np.abs(num - jac[:, i]) < 1e-6 * max(1.0, np.max(np.abs(num)))
        assert same.mean() > 0.99, i
        assert np.any(jac[:, i] != 0.0), i
