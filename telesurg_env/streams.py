"""Independent random streams per episode, all spawned from the env's ``np_random``.

Each random quantity of an episode (the surgeon's motion, the camera's noise, its
dropouts, each link's jitter and loss...) draws from its own child generator, so the
first ``n`` draws of a stream do not depend on how long the episode turns out to be:
an episode can be extended (or a batched copy compared with a single env) and its
past stays exactly what it was.
"""

from __future__ import annotations

import copy

import numpy as np

__all__ = ["STREAM_NAMES", "Streams"]

STREAM_NAMES = (
    "reference",
    "ir_noise",
    "ir_outlier",
    "ir_dropout",
    "command_jitter",
    "command_loss",
    "actuation_jitter",
    "actuation_loss",
    "sensor_jitter",
    "sensor_loss",
    "stepper",
)


class Streams:
    """Named child generators of ``parent``; :meth:`fresh` replays them from the start."""

    def __init__(self, parent: np.random.Generator) -> None:
        children = parent.spawn(len(STREAM_NAMES))
        self._states = {n: copy.deepcopy(g.bit_generator.state) for n, g in zip(STREAM_NAMES, children, strict=True)}
        self._kind = type(parent.bit_generator)

    def fresh(self) -> dict[str, np.random.Generator]:
        """New generators positioned at the start of each stream."""
        out = {}
        for name, state in self._states.items():
            bg = self._kind()
            bg.state = copy.deepcopy(state)
            out[name] = np.random.Generator(bg)
        return out
