"""The per-episode random streams: numpy's generators to the bit, however they are built.

:mod:`telesurg_env.streams` mixes the seed sequences of many episodes' streams together
(the batched env's reset wave) instead of asking numpy for one ``SeedSequence`` at a
time; every generator must still be the one numpy builds from the stream's
``SeedSequence``.
"""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import telesurg_env  # noqa: F401
from telesurg_env.command import episode_command_trace
from telesurg_env.observation import MM_PER_M, POSITION_BOUND_MM
from telesurg_env.streams import STREAM_NAMES, Streams, _MixedSeedSequence, fresh_many

ENTROPIES: list[Any] = [
    0,
    1,
    2**32 - 1,
    2**32,
    2**100 + 7,
    243799254704924441050048792905230269161,  # a 128-bit entropy, as SeedSequence() draws
    [1, 2, 3],
    (5, 2**40),
    [0] * 9,  # longer than the pool: the extra words are mixed in last
    np.uint64(77),
]
SPAWN_KEYS: list[tuple[int, ...]] = [(), (0,), (3, 7), (2**33, 1), (1, 2, 3, 4, 5, 6)]


def numpy_stream(parent_seq: np.random.SeedSequence, child: int, name: str) -> Any:
    """Stream ``name`` of episode ``child`` of ``parent_seq``, built by numpy alone."""
    episode = np.random.SeedSequence(
        parent_seq.entropy,
        spawn_key=(*parent_seq.spawn_key, child),
        pool_size=parent_seq.pool_size,
    )
    return np.random.SeedSequence(
        episode.entropy,
        spawn_key=(*episode.spawn_key, STREAM_NAMES.index(name)),
        pool_size=episode.pool_size,
    )


@pytest.mark.parametrize("pool_size", [4, 8])
@pytest.mark.parametrize("spawn_key", SPAWN_KEYS)
@pytest.mark.parametrize("entropy", ENTROPIES, ids=repr)
def test_mixed_seed_sequence_is_numpys(
    entropy: Any, spawn_key: tuple[int, ...], pool_size: int
) -> None:
    """The compiled mixing gives numpy's pool, and every state numpy would hand a bit
    generator (any word count, 32 or 64 bits), for entropies shorter and longer than
    the pool, multi-word integers and spawn keys."""
    from telesurg_env import streams

    ref = np.random.SeedSequence(entropy, spawn_key=spawn_key, pool_size=pool_size)
    run, key = streams._words(entropy), streams._words(spawn_key)
    assert run is not None and key is not None
    words = run + ([0] * (pool_size - len(run)) if key else []) + key
    pools = streams._mix_pools(
        np.array(words, dtype=np.uint32), np.array([0, len(words)]), pool_size
    )
    np.testing.assert_array_equal(pools[0], ref.pool)
    seq = _MixedSeedSequence(entropy, spawn_key, pool_size, pools[0])
    for n_words, dtype in ((4, np.uint64), (8, np.uint32), (624, np.uint32), (3, np.uint64)):
        got, want = seq.generate_state(n_words, dtype), ref.generate_state(n_words, dtype)
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "kind", [np.random.PCG64, np.random.PCG64DXSM, np.random.MT19937, np.random.Philox]
)
def test_streams_built_together_equal_numpys_generators(kind: type) -> None:
    """``fresh_many`` builds each stream of each episode once for all episodes; every
    generator draws what numpy's own, from the stream's ``SeedSequence``, draws, for
    the first and the second episode of each parent (``Streams(parent)`` twice), and
    ``Streams.child`` gives the same without spawning."""
    parents = [np.random.Generator(kind(np.random.SeedSequence(s))) for s in range(6)]
    first = fresh_many([Streams(p) for p in parents])
    second = fresh_many([Streams(p) for p in parents])
    for i, p in enumerate(parents):
        seq = p.bit_generator.seed_seq
        assert seq.n_children_spawned == 2
        for name in ("reference", "ir_noise", "encoder_chatter"):
            for child, streams in ((0, first), (1, second)):
                want = np.random.Generator(kind(numpy_stream(seq, child, name))).random(20)
                np.testing.assert_array_equal(streams[i][name].random(20), want)
        again = Streams.child(p, 1).fresh()["stepper"].random(5)
        want = np.random.Generator(kind(numpy_stream(seq, 1, "stepper"))).random(5)
        np.testing.assert_array_equal(again, want)
        assert seq.n_children_spawned == 2  # child() does not spawn


def test_entropy_numpy_reads_otherwise_takes_numpys_path() -> None:
    """Entropy given as decimal strings (which numpy reads, the fast path does not) and
    a batch of two kinds of bit generator still give numpy's generators."""
    odd = np.random.Generator(np.random.PCG64(np.random.SeedSequence(["12345", 6])))
    plain = np.random.Generator(np.random.MT19937(np.random.SeedSequence(9)))
    got = fresh_many([Streams(odd), Streams(plain)])
    for streams, parent, kind in (
        (got[0], odd, np.random.PCG64),
        (got[1], plain, np.random.MT19937),
    ):
        want = kind(numpy_stream(parent.bit_generator.seed_seq, 0, "ir_dropout"))
        np.testing.assert_array_equal(
            streams["ir_dropout"].random(10), np.random.Generator(want).random(10)
        )


def test_a_stream_generator_spawns_and_pickles_as_numpys() -> None:
    """A stream's generator is an ordinary numpy generator: it spawns the children its
    seed sequence would, and survives pickling mid-stream."""
    parent = seeding.np_random(3)[0]
    seq = parent.bit_generator.seed_seq
    gen = Streams(parent).fresh()["reference"]
    ref_seq = numpy_stream(seq, 0, "reference")
    mine, theirs = gen.spawn(2), np.random.Generator(np.random.PCG64(ref_seq)).spawn(2)
    for a, b in zip(mine, theirs, strict=True):
        np.testing.assert_array_equal(a.random(4), b.random(4))
    gen.random(7)
    copy = pickle.loads(pickle.dumps(gen))
    np.testing.assert_array_equal(copy.random(5), gen.random(5))


def test_unknown_stream_is_a_clear_key_error() -> None:
    streams = Streams(seeding.np_random(0)[0]).fresh()
    with pytest.raises(KeyError, match="unknown random stream 'nope'"):
        streams["nope"]


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {
            "reference": "surgeon_sines",
            "command_latency_s": 0.15,
            "ir_camera": {"frame_rate_hz": 30.0},
        },
    ],
    ids=["default", "sines_camera_30hz"],
)
def test_batched_reset_waves_draw_each_copys_trace_to_the_bit(kwargs: dict[str, Any]) -> None:
    """Copy ``i`` of the batched env, seeded ``seed + i``, holds exactly the command
    trace of the single env's episode from that seed, in its first episode and, after
    the wave of autoresets, in its second (the parent's second child)."""
    n_envs, horizon, seed = 5, 40, 21
    venv = gym.make_vec(
        "TeleSurg/LeadScrew-v0", num_envs=n_envs, max_episode_steps=horizon, **kwargs
    )
    env = venv.unwrapped
    venv.reset(seed=seed)
    hist, width = env._hist, env._width

    def check(episode: int) -> None:
        # The flat traces are stored step by step (copy b's step k at (hist + k) N + b).
        surgeon = env._surgeon.reshape(width, n_envs)[hist:].T
        received_mm = env._received_mm.reshape(width, n_envs)[hist:].T
        single = gym.make("TeleSurg/LeadScrew-v0", max_episode_steps=horizon, **kwargs)
        for i in range(n_envs):
            single.reset(seed=seed + i)
            for _ in range(episode):
                single.reset()  # the same parent's next child
            trace = episode_command_trace(env.config, seed + i, horizon)
            if episode == 0:
                np.testing.assert_array_equal(surgeon[i], trace.surgeon_m)
                want_mm = np.clip(
                    trace.received_m * MM_PER_M, -POSITION_BOUND_MM, POSITION_BOUND_MM
                )
                np.testing.assert_array_equal(received_mm[i], want_mm)
            own = single.unwrapped  # type: ignore[attr-defined]
            np.testing.assert_array_equal(surgeon[i], own._surgeon[: horizon + 1])
            np.testing.assert_array_equal(
                received_mm[i], own._received_mm[hist : hist + horizon + 1]
            )

    check(0)
    for _ in range(horizon + 1):  # the last step autoresets every copy
        venv.step(np.zeros((n_envs, 1), dtype=np.float32))
    check(1)
    venv.close()
