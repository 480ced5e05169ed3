"""Independent random streams per episode, all spawned from the env's ``np_random``.

Each random quantity of an episode (the surgeon's motion, the camera's noise, its
dropouts, each link's jitter and loss...) draws from its own child generator, so the
first ``n`` draws of a stream do not depend on how long the episode turns out to be:
an episode can be extended (or a batched copy compared with a single env) and its
past stays exactly what it was.
"""

from __future__ import annotations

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
    "encoder_chatter",  # appended last: the other streams' keys stay as they were
)


class Streams:
    """Named child generators of ``parent``; :meth:`fresh` replays them from the start."""

    def __init__(self, parent: np.random.Generator) -> None:
        bit_gen = parent.bit_generator
        self._kind = type(bit_gen)
        # One child of the env's seed sequence; its own children (one per stream) are
        # built lazily from its spawn key, as ``child.spawn(n)`` would build them.
        child = bit_gen.seed_seq.spawn(1)[0]
        self._recipe = (child.entropy, child.spawn_key, child.pool_size)

    def fresh(self) -> _LazyStreams:
        """Generators positioned at the start of each stream (made on first use)."""
        return _LazyStreams(self._kind, self._recipe)


class _LazyStreams(dict):  # type: ignore[type-arg]
    """A ``{name: Generator}`` mapping that builds each generator when first asked."""

    def __init__(self, kind: type, recipe: tuple) -> None:  # type: ignore[type-arg]
        super().__init__()
        self._kind = kind
        self._recipe = recipe

    def __missing__(self, name: str) -> np.random.Generator:
        if name not in STREAM_NAMES:
            raise KeyError(f"unknown random stream {name!r}; known: {STREAM_NAMES}")
        entropy, key, pool = self._recipe
        seq = np.random.SeedSequence(
            entropy, spawn_key=(*key, STREAM_NAMES.index(name)), pool_size=pool
        )
        gen = np.random.Generator(self._kind(seq))
        self[name] = gen
        return gen
