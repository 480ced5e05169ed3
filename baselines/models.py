"""Linear models of an axis for controller design (python-control LTI objects).

The paper's state equation without the deadzone and gravity is linear:
``K2 xdd + K1 xd = V``, i.e. ``X(s)/V(s) = 1 / (s (K2 s + K1))``. Controllers are
designed on it and on its zero-order-hold discretisation at the control period.
"""

from __future__ import annotations

import control
import numpy as np

from telesurg_env.params import AxisParams

__all__ = ["axis_ss", "axis_tf", "discrete_axis"]


def axis_tf(p: AxisParams) -> control.TransferFunction:
    """``1 / (s (K2 s + K1))``: carriage position (m) per armature volt."""
    return control.tf([1.0], [p.k2_v_s2_m, p.k1_v_s_m, 0.0])


def axis_ss(p: AxisParams) -> control.StateSpace:
    """State space with states ``[x, xd]`` ([1]'s state equations, u = V)."""
    a = np.array([[0.0, 1.0], [0.0, -p.k1_v_s_m / p.k2_v_s2_m]])
    b = np.array([[0.0], [1.0 / p.k2_v_s2_m]])
    c = np.array([[1.0, 0.0]])
    return control.ss(a, b, c, 0.0)


def discrete_axis(p: AxisParams, dt: float) -> control.StateSpace:
    """Zero-order-hold discretisation of :func:`axis_ss` at period ``dt``."""
    return control.c2d(axis_ss(p), dt, method="zoh")
