"""Compile the plant's numba kernels ahead of their first use, in parallel.

The plant (:mod:`telesurg_env.plant`) is compiled by numba on first use and cached
beside the source (``cache=True``). Each entry point inlines the whole control period
for speed, so a fresh install spends about 12 s compiling each of the single env's step,
the batched env's step and the identification's replay, one after the other, in the
first process that uses them; a test run on two workers did all of it in both. This
module runs the smallest workload of each family in its own process, side by side, so
the cache is written once in the time of the slowest one; every later process loads it.

Run it after installing (``python -m telesurg_env.warmup``); the test suite runs it
before its workers start. A family already cached costs a process start and a load.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor

import numpy as np

__all__ = ["FAMILIES", "warm"]


def _single() -> None:
    """The single env's step (``plant.step_one``), through ``gym.make``."""
    import gymnasium as gym

    import telesurg_env  # noqa: F401  (registers the environments)

    env = gym.make("TeleSurg/LeadScrew-v0")
    env.reset(seed=0)
    env.step(np.zeros(1, dtype=np.float32))
    env.close()


def _batched() -> None:
    """The batched env's fused step and its threaded form, and the batched reset."""
    import numba

    from telesurg_env.envs.vector import LeadScrewVectorEnv

    for n, threads in ((2, 1), (4, min(2, numba.config.NUMBA_NUM_THREADS))):
        env = LeadScrewVectorEnv(num_envs=n, num_threads=threads)
        env.reset(seed=0)
        env.step(np.zeros((n, 1), dtype=np.float32))
        env.close()


def _replay() -> None:
    """The identification's replay of a recording (``plant.replay``)."""
    from telesurg_env.params import paper_axis
    from telesurg_env.simulator import AxisSimulator

    AxisSimulator(paper_axis("z"), dt=1e-3).replay(np.ones(100))


#: The kernel families, each compiled by the smallest workload that calls it.
FAMILIES: dict[str, Callable[[], None]] = {
    "single": _single,
    "batched": _batched,
    "replay": _replay,
}


def _run(job: tuple[str, Callable[[], None]]) -> tuple[str, float]:
    name, workload = job
    start = time.perf_counter()
    workload()
    return name, time.perf_counter() - start


def warm(
    families: tuple[str, ...] | None = None,
    workers: int | None = None,
    *,
    known: Mapping[str, Callable[[], None]] = FAMILIES,
) -> dict:
    """Compile (or load) each family in its own process, ``workers`` at a time (default:
    one per family, at most the CPUs); returns each family's seconds. ``families`` are
    names in ``known`` (default: all of them), the workloads by family: this module's
    :data:`FAMILIES`, or a layer above's that adds its own (:mod:`telesurg.warmup` adds
    the identification's kernels; module-level functions, so a spawned process finds
    them by name).

    Processes are spawned, not forked: a fork of a process that has started numba's
    threads would not have them."""
    families = tuple(known) if families is None else families
    unknown = sorted(set(families) - set(known))
    if unknown:
        raise ValueError(f"unknown kernel families {unknown}; known: {list(known)}")
    if workers is None:
        workers = min(len(families), os.cpu_count() or 1)
    if not (isinstance(workers, int) and workers >= 1):
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        return dict(pool.map(_run, [(name, known[name]) for name in families]))


def _summary(workload: Callable[[], None]) -> str:
    """A workload's docstring's first sentence, without its reST literals."""
    return re.split(r"[.](?:\s|$)", workload.__doc__ or "")[0].replace("``", "").strip()


def main(
    argv: list[str] | None = None,
    *,
    known: Mapping[str, Callable[[], None]] = FAMILIES,
    prog: str = "python -m telesurg_env.warmup",
) -> int:
    """The command line of :func:`warm` over the families ``known`` (each described by
    its workload's docstring)."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Compile the numba kernels into their cache ahead of first use, "
        "one process per kernel family, side by side (about 12 s a family on a fresh "
        "install; a family already cached only loads).",
    )
    described = "; ".join(f"{name} ({_summary(fn)})" for name, fn in known.items())
    parser.add_argument(
        "--family",
        action="append",
        choices=list(known),
        help=f"a family to compile (repeatable; default: all): {described}",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes side by side (default: one per family, at most the CPUs)",
    )
    args = parser.parse_args(argv)
    try:
        seconds = warm(tuple(args.family or known), args.workers, known=known)
    except ValueError as err:
        parser.error(str(err))
    for name, s in seconds.items():
        print(f"{name}: {s:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
