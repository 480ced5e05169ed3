"""The observation layout of one axis, defined once.

Every env's observation is made of blocks, one per axis (the single-axis and batched
envs: one block; the 4-DOF env: x, y, z, theta), each ``4 + H`` entries long, with
``H = ref_history``:

=========================  ==========================================  ======
index                      entry                                       unit
=========================  ==========================================  ======
:data:`ENCODER` (0)        encoder reading (after the sensor link)     mm
:data:`REFERENCE` (1)      reference as received now                   mm
:data:`ERROR` (2)          received reference - encoder reading        mm
``3 .. 2 + H``             received reference 1 .. H periods ago       mm
``3 + H``                  previous action                             1
=========================  ==========================================  ======

Positions are in millimetres (:data:`MM_PER_M`) from the centre of travel; theta's block
in the 4-DOF env is in degrees. The envs build their observations with these indices,
and the controllers (``baselines``) and the identification's closed-loop re-simulation
(:mod:`telesurg_ident.resim`) read them with the same names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ENCODER",
    "ERROR",
    "HISTORY_START",
    "MM_PER_M",
    "M_PER_MM",
    "POSITION_BOUND_MM",
    "REFERENCE",
    "ObservationLayout",
    "observation_bounds",
]

#: Index of the encoder reading (mm) in an axis's block.
ENCODER = 0
#: Index of the reference as received now (mm).
REFERENCE = 1
#: Index of "received reference - encoder reading" (mm): what a PI acts on.
ERROR = 2
#: Index of the first past reference (received one period ago, mm).
HISTORY_START = 3

#: Observation units per metre of position (positions are observed in mm).
MM_PER_M = 1e3
#: Metres per observation unit (the inverse, as a factor: readers multiply by it).
M_PER_MM = 1e-3

#: Bounds of position-like observation entries (mm): the travel and the camera's view
#: are far inside; a drifting single-channel encoder is clipped here.
POSITION_BOUND_MM = 1000.0


@dataclass(frozen=True)
class ObservationLayout:
    """Where each entry sits in one axis's block, for a given ``ref_history``.

    Examples
    --------
    >>> lay = ObservationLayout(ref_history=4)
    >>> lay.size, lay.history, lay.previous_action
    (8, slice(3, 7, None), 7)
    >>> lay.index(ERROR, axis=1)
    10
    """

    ref_history: int = 4

    def __post_init__(self) -> None:
        if isinstance(self.ref_history, bool) or not isinstance(self.ref_history, int):
            raise TypeError(f"ref_history must be an int >= 0, got {self.ref_history!r}")
        if self.ref_history < 0:
            raise ValueError(f"ref_history must be an int >= 0, got {self.ref_history}")

    @property
    def size(self) -> int:
        """Length of one axis's block (``4 + ref_history``)."""
        return HISTORY_START + self.ref_history + 1

    @property
    def history(self) -> slice:
        """The past received references, newest first (1 .. H periods ago)."""
        return slice(HISTORY_START, HISTORY_START + self.ref_history)

    @property
    def previous_action(self) -> int:
        """Index of the previous action (in [-1, 1])."""
        return HISTORY_START + self.ref_history

    def index(self, entry: int, axis: int = 0) -> int:
        """Index of ``entry`` (e.g. :data:`ERROR`) in the block of axis ``axis``."""
        return axis * self.size + entry

    @classmethod
    def from_size(cls, block_size: int) -> ObservationLayout:
        """The layout whose block is ``block_size`` long (``ref_history = size - 4``)."""
        if block_size < HISTORY_START + 1:
            raise ValueError(f"block_size must be >= {HISTORY_START + 1}, got {block_size}")
        return cls(int(block_size) - HISTORY_START - 1)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high bounds of one block (float32)."""
        high = np.full(self.size, POSITION_BOUND_MM, dtype=np.float32)
        high[ERROR] = 2 * POSITION_BOUND_MM
        high[self.previous_action] = 1.0
        return -high, high


def observation_bounds(ref_history: int) -> tuple[np.ndarray, np.ndarray]:
    """Low and high bounds of one axis's observation block."""
    return ObservationLayout(ref_history).bounds()
