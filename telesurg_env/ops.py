"""Two interchangeable math back-ends for the one implementation of the physics.

The plant equations in :mod:`telesurg_env.plant` are written once, against a tiny
namespace of functions (``exp``, ``log``, ``where``, ``clip``, ``floor``, ``sign``).
:data:`SCALAR` runs them on Python floats (the single env: no NumPy call overhead on
the hot path), :data:`ARRAY` runs the same code on NumPy arrays of N axes or N envs (the
batched env, the 4-DOF env, identification). A test checks that both agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ARRAY", "SCALAR", "Ops"]


@dataclass(frozen=True)
class Ops:
    """A math back-end: element-wise functions on floats or on arrays."""

    name: str
    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    where: Callable[[Any, Any, Any], Any]
    clip: Callable[[Any, Any, Any], Any]
    floor: Callable[[Any], Any]
    sign: Callable[[Any], Any]
    minimum: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]


def _s_where(cond: Any, a: Any, b: Any) -> Any:
    return a if cond else b


def _s_clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)


def _s_sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


SCALAR = Ops(
    name="scalar",
    exp=math.exp,
    log=math.log,
    where=_s_where,
    clip=_s_clip,
    floor=math.floor,
    sign=_s_sign,
    minimum=min,
    maximum=max,
)


def _a_clip(x: Any, lo: Any, hi: Any) -> Any:
    # Two ufunc calls: much cheaper than np.clip's Python wrapper on small arrays.
    return np.minimum(np.maximum(x, lo), hi)


ARRAY = Ops(
    name="array",
    exp=np.exp,
    log=np.log,
    where=np.where,
    clip=_a_clip,
    floor=np.floor,
    sign=np.sign,
    minimum=np.minimum,
    maximum=np.maximum,
)
