"""Independent random streams per episode, all spawned from the env's ``np_random``.

Each random quantity of an episode (the surgeon's motion, the camera's noise, its
dropouts, each link's jitter and loss...) draws from its own child generator, so the
first ``n`` draws of a stream do not depend on how long the episode turns out to be:
an episode can be extended (or a batched copy compared with a single env) and its
past stays exactly what it was.

A stream's generator is the one numpy builds from the stream's
:class:`numpy.random.SeedSequence` (``np.random.Generator(PCG64(seq))``), to the bit.
Only the way there is quicker: numpy builds one seed sequence at a time (about 20 us
each, a third of the batched env's reset wave at 1024 copies), so the seed sequences
of many episodes' streams are mixed together by one compiled loop (:func:`_mix_pools`,
numpy's ``SeedSequence`` algorithm, checked against numpy in ``tests/env/test_streams.py``),
and each generator is seeded from its precomputed words.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from typing import Any

import numba
import numpy as np
from numpy.random.bit_generator import ISeedSequence, ISpawnableSeedSequence

__all__ = ["STREAM_NAMES", "Streams", "fresh_many"]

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
_STREAM_INDEX = {name: i for i, name in enumerate(STREAM_NAMES)}

# numpy's SeedSequence constants (numpy/random/bit_generator.pyx, after M. E. O'Neill's
# seed_seq_fe): 32-bit words, held in uint64 so that products and differences wrap
# only above bit 63, then masked back to 32 bits.
_MASK32 = np.uint64(0xFFFFFFFF)
_INIT_A = np.uint64(0x43B0D7E5)
_MULT_A = np.uint64(0x931E8875)
_INIT_B = np.uint64(0x8B51F9DD)
_MULT_B = np.uint64(0x58F38DED)
_MIX_MULT_L = np.uint64(0xCA01F9DD)
_MIX_MULT_R = np.uint64(0x4973F715)
_XSHIFT = np.uint64(16)


@numba.njit(cache=True)
def _hashmix(value: np.uint64, hash_const: np.uint64) -> tuple[np.uint64, np.uint64]:
    value = value ^ hash_const
    hash_const = (hash_const * _MULT_A) & _MASK32
    value = (value * hash_const) & _MASK32
    return value ^ (value >> _XSHIFT), hash_const


@numba.njit(cache=True)
def _mix(x: np.uint64, y: np.uint64) -> np.uint64:
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK32
    return result ^ (result >> _XSHIFT)


@numba.njit(cache=True, nogil=True)
def _mix_pools(words: np.ndarray, starts: np.ndarray, pool_size: int) -> np.ndarray:
    """The entropy pools of ``starts.size - 1`` seed sequences: row ``r`` mixes the
    assembled entropy ``words[starts[r]:starts[r + 1]]`` (uint32) as
    ``SeedSequence.mix_entropy`` does."""
    pools = np.empty((starts.size - 1, pool_size), dtype=np.uint32)
    pool = np.zeros(pool_size, dtype=np.uint64)
    for r in range(starts.size - 1):
        first, n = starts[r], starts[r + 1] - starts[r]
        h = _INIT_A
        # The entropy up to the pool size (zeros past its end), then every pool word
        # into every other, then the remaining entropy into every pool word.
        for i in range(pool_size):
            word = np.uint64(words[first + i]) if i < n else np.uint64(0)
            pool[i], h = _hashmix(word, h)
        for src in range(pool_size):
            for dst in range(pool_size):
                if src != dst:
                    hashed, h = _hashmix(pool[src], h)
                    pool[dst] = _mix(pool[dst], hashed)
        for src in range(pool_size, n):
            for dst in range(pool_size):
                hashed, h = _hashmix(np.uint64(words[first + src]), h)
                pool[dst] = _mix(pool[dst], hashed)
        for i in range(pool_size):
            pools[r, i] = np.uint32(pool[i])
    return pools


@numba.njit(cache=True, nogil=True)
def _state_words(pools: np.ndarray, n_words: int) -> np.ndarray:
    """``SeedSequence.generate_state(n_words, np.uint32)`` of each pool (one per row)."""
    out = np.empty((pools.shape[0], n_words), dtype=np.uint32)
    pool_size = pools.shape[1]
    for r in range(pools.shape[0]):
        h = _INIT_B
        for k in range(n_words):
            value = np.uint64(pools[r, k % pool_size]) ^ h
            h = (h * _MULT_B) & _MASK32
            value = (value * h) & _MASK32
            out[r, k] = np.uint32(value ^ (value >> _XSHIFT))
    return out


def _words(x: Any) -> list[int] | None:
    """An int, or a flat sequence of ints, as numpy reads a seed: 32-bit words, lowest
    first (``0`` is one word); None for anything else (numpy's own path then)."""
    if type(x) is int or (isinstance(x, np.integer) and not isinstance(x, np.bool_)):
        n = int(x)
        if n < 0:
            return None
        out = [n & 0xFFFFFFFF]
        n >>= 32
        while n:
            out.append(n & 0xFFFFFFFF)
            n >>= 32
        return out
    if isinstance(x, (list, tuple, range, np.ndarray)):
        flat: list[int] = []
        for v in x:
            if type(v) is int and 0 <= v <= 0xFFFFFFFF:
                flat.append(v)  # the common case: one word
                continue
            w = _words(v) if np.ndim(v) == 0 else None
            if w is None:
                return None
            flat += w
        return flat
    return None


def _state(words32: np.ndarray, dtype: Any) -> np.ndarray:
    """``generate_state``'s answer from its uint32 words (pairs, lowest first, for
    uint64, whatever the machine's byte order), as numpy returns it."""
    if np.dtype(dtype) == np.dtype(np.uint64):
        return words32.astype("<u4").view("<u8").astype(np.uint64)
    return words32.copy()


class _MixedSeedSequence(ISpawnableSeedSequence):
    """``np.random.SeedSequence(entropy, spawn_key=..., pool_size=...)``, its pool
    mixed in a batch (:func:`_mix_pools`) and, for the bit generator's own request,
    its state words too. Spawns real :class:`numpy.random.SeedSequence` children."""

    def __init__(
        self,
        entropy: Any,
        spawn_key: tuple[int, ...],
        pool_size: int,
        pool: np.ndarray,
        preset: tuple[int, Any, np.ndarray] | None = None,
    ) -> None:
        self.entropy = entropy
        self.spawn_key = spawn_key
        self.pool_size = pool_size
        self.pool = pool
        self.n_children_spawned = 0
        self._preset = preset

    def generate_state(self, n_words: int, dtype: Any = np.uint32) -> np.ndarray:
        preset = self._preset
        # (The bit generator's own request first: a dtype equals its scalar type.)
        if preset is not None and preset[0] == n_words and preset[1] == dtype:
            return preset[2].copy()
        dtype = np.dtype(dtype)
        if dtype not in (np.dtype(np.uint32), np.dtype(np.uint64)):
            raise ValueError("only support uint32 or uint64")
        n32 = n_words * (2 if dtype == np.dtype(np.uint64) else 1)
        return _state(_state_words(self.pool[None, :], n32)[0], dtype)

    def spawn(self, n_children: int) -> list[np.random.SeedSequence]:
        if n_children < 0:
            raise ValueError("n_children must be non-negative")
        first = self.n_children_spawned
        self.n_children_spawned += n_children
        return [
            np.random.SeedSequence(
                self.entropy, spawn_key=(*self.spawn_key, i), pool_size=self.pool_size
            )
            for i in range(first, first + n_children)
        ]


class _Probe(ISeedSequence):
    """Records what a bit generator asks of its seed sequence."""

    def __init__(self) -> None:
        self.asked: list[tuple[int, np.dtype]] = []  # type: ignore[type-arg]

    def generate_state(self, n_words: int, dtype: Any = np.uint32) -> np.ndarray:
        self.asked.append((int(n_words), np.dtype(dtype)))
        return np.zeros(n_words, dtype=dtype)


@functools.cache
def _request(kind: type) -> tuple[int, np.dtype] | None:  # type: ignore[type-arg]
    """The one ``generate_state(n_words, dtype)`` call that ``kind(seed_seq)`` makes
    (PCG64: 4 uint64 words), or None if it makes another number of calls."""
    probe = _Probe()
    try:
        kind(probe)
    except Exception:  # a bit generator that refuses an all-zero state: ask each time
        return None
    return probe.asked[0] if len(probe.asked) == 1 else None


class Streams:
    """Named child generators of ``parent``; :meth:`fresh` replays them from the start.

    ``Streams(parent)`` spawns one child of ``parent``'s seed sequence (the episode);
    the streams are that child's children, one per name of :data:`STREAM_NAMES`.
    """

    def __init__(self, parent: np.random.Generator) -> None:
        bit_gen = parent.bit_generator
        # One child of the env's seed sequence; its own children (one per stream) are
        # built lazily from its spawn key, as ``child.spawn(n)`` would build them.
        child = bit_gen.seed_seq.spawn(1)[0]
        self._kind = type(bit_gen)
        self._recipe = (child.entropy, tuple(child.spawn_key), int(child.pool_size))

    @classmethod
    def child(cls, parent: np.random.Generator, index: int) -> Streams:
        """The streams of ``parent``'s child ``index``: those that the ``index + 1``-th
        ``Streams(parent)`` of a freshly seeded ``parent`` gives, without spawning
        (``parent``'s count of children is left as it is; the batched env keeps its
        own count per copy)."""
        bit_gen = parent.bit_generator
        seq = bit_gen.seed_seq
        out = cls.__new__(cls)
        out._kind = type(bit_gen)
        out._recipe = (seq.entropy, (*seq.spawn_key, int(index)), int(seq.pool_size))
        return out

    def fresh(self) -> _LazyStreams:
        """Generators positioned at the start of each stream (made on first use)."""
        return fresh_many([self])[0]


def fresh_many(streams: Sequence[Streams]) -> list[_LazyStreams]:
    """:meth:`Streams.fresh` of each of ``streams``, built together: the first time
    any of them is asked for a stream, that stream is built for all of them at once
    (the same generators as each built alone)."""
    batch = _StreamBatch(streams)
    return list(batch.members)  # (the caller may extend its list)


class _StreamBatch:
    """The streams of several episodes, each stream built for all of them at once."""

    def __init__(self, streams: Sequence[Streams]) -> None:
        self.members = [_LazyStreams(self) for _ in streams]
        self._kinds = [s._kind for s in streams]
        self._recipes = [s._recipe for s in streams]
        self._prefix: list[list[int] | None] | None = None
        self._plan: tuple[list[int], np.ndarray, np.ndarray, np.ndarray] | None = None

    def _assembled_prefixes(self) -> list[list[int] | None]:
        """Each episode's assembled entropy without the stream's own spawn-key word:
        numpy's ``get_assembled_entropy`` (the run entropy padded with zeros to the
        pool size, as there is a spawn key, then the spawn key's words)."""
        if self._prefix is None:
            prefixes: list[list[int] | None] = []
            for entropy, key, pool in self._recipes:
                run, spawn = _words(entropy), _words(key)
                if run is None or spawn is None:
                    prefixes.append(None)
                    continue
                prefixes.append(run + [0] * (pool - len(run)) + spawn)
            self._prefix = prefixes
        return self._prefix

    def _fast_plan(self) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
        """The episodes whose streams are mixed in a batch (the others' entropy numpy
        reads in some other way, or a mixed batch), their assembled entropy words with
        a slot for the stream's spawn-key word, where those slots are, and the rows'
        starts in the words (for :func:`_mix_pools`)."""
        if self._plan is None:
            prefixes = self._assembled_prefixes()
            recipes, kinds = self._recipes, self._kinds
            fast = [
                i
                for i, p in enumerate(prefixes)
                if p is not None and recipes[i][2] == recipes[0][2] and kinds[i] is kinds[0]
            ]
            rows = [prefixes[i] + [0] for i in fast]  # type: ignore[operator]
            words = np.array(list(itertools.chain.from_iterable(rows)), dtype=np.uint32)
            starts = np.array([0, *itertools.accumulate(map(len, rows))], dtype=np.int64)
            self._plan = (fast, words, starts[1:] - 1, starts)
        return self._plan

    def build(self, name: str) -> None:
        """Build stream ``name`` for every episode."""
        index = _STREAM_INDEX[name]
        fast, template, slots, starts = self._fast_plan()
        for i in sorted(set(range(len(self._recipes))) - set(fast)):
            # Entropy numpy reads in some other way (strings...), or a mixed batch:
            # numpy's own seed sequence.
            entropy, key, pool = self._recipes[i]
            seq = np.random.SeedSequence(entropy, spawn_key=(*key, index), pool_size=pool)
            self.members[i].put(name, np.random.Generator(self._kinds[i](seq)))
        if not fast:
            return
        kind, pool_size = self._kinds[fast[0]], self._recipes[fast[0]][2]
        words = template.copy()
        words[slots] = index
        pools = _mix_pools(words, starts, pool_size)
        request = _request(kind)
        if request is None:
            states: list[Any] = [None] * len(fast)
        else:
            n_words, dtype = request
            n32 = n_words * (2 if dtype == np.dtype(np.uint64) else 1)
            states = list(_state(_state_words(pools, n32), dtype))
        members, recipes, make = self.members, self._recipes, np.random.Generator
        for j, i in enumerate(fast):
            entropy, key, pool = recipes[i]
            preset = None if request is None else (n_words, dtype, states[j])
            seq = _MixedSeedSequence(entropy, (*key, index), pool, pools[j], preset)
            members[i].put(name, make(kind(seq)))


class _LazyStreams(dict):  # type: ignore[type-arg]
    """A ``{name: Generator}`` mapping that builds each generator when first asked
    (with the other episodes of its batch: :func:`fresh_many`)."""

    def __init__(self, batch: _StreamBatch) -> None:
        super().__init__()
        self._batch = batch

    def put(self, name: str, gen: np.random.Generator) -> None:
        """Set stream ``name`` unless this episode already holds one."""
        dict.setdefault(self, name, gen)

    def __missing__(self, name: str) -> np.random.Generator:
        if name not in _STREAM_INDEX:
            raise KeyError(f"unknown random stream {name!r}; known: {STREAM_NAMES}")
        self._batch.build(name)
        return dict.__getitem__(self, name)
