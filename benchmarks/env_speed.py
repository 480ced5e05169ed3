"""Env speed, measured against a peer in the same run (never a timed test).

Measures env steps per second through ``gym.make`` for ``TeleSurg/LeadScrew-v0`` and for
Gymnasium's ``Pendulum-v1`` with the same loop and pre-drawn actions, and the batched
``LeadScrewVectorEnv`` at N copies. Each figure is the best of ``--repeats`` runs.

    python benchmarks/env_speed.py --json
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import gymnasium as gym
import numpy as np

import telesurg_env  # noqa: F401


def _single(env_id: str, n_steps: int, repeats: int, **kwargs: Any) -> float:
    env = gym.make(env_id, **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, 1)).astype(np.float32)
    best = 0.0
    for r in range(repeats):
        env.reset(seed=r)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = max(best, n_steps / (time.perf_counter() - t0))
    env.close()
    return best


def _batched(num_envs: int, n_steps: int, repeats: int) -> float:
    envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=num_envs)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, num_envs, 1))
    actions = actions.astype(np.float32)
    best = 0.0
    for r in range(repeats):
        envs.reset(seed=r)
        t0 = time.perf_counter()
        for a in actions:
            envs.step(a)
        best = max(best, n_steps * num_envs / (time.perf_counter() - t0))
    envs.close()
    return best


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--steps", type=int, default=20000, help="steps per single-env run (default: 20000)"
    )
    p.add_argument("--num-envs", type=int, default=1024, help="batched env copies (default: 1024)")
    p.add_argument(
        "--batched-steps",
        type=int,
        default=1200,
        help="steps of the batched run: one 1000-step episode and its wave of resets "
        "included (default: 1200)",
    )
    p.add_argument(
        "--repeats", type=int, default=3, help="runs per figure; the best counts (default: 3)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    args = p.parse_args()
    telesurg = _single("TeleSurg/LeadScrew-v0", args.steps, args.repeats)
    pendulum = _single("Pendulum-v1", args.steps, args.repeats)
    batched = _batched(args.num_envs, args.batched_steps, args.repeats)
    result = {
        "telesurg_steps_per_s": round(telesurg),
        "pendulum_steps_per_s": round(pendulum),
        "batched_env_steps_per_s": round(batched),
        "batched_num_envs": args.num_envs,
        "telesurg_over_pendulum": round(telesurg / pendulum, 3),
        "batched_over_single": round(batched / telesurg, 1),
    }
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>26}: {v}")


if __name__ == "__main__":
    main()
