"""Env speed, measured against a peer in the same run (never a timed test).

Measures env steps per second through ``gym.make`` for ``TeleSurg/LeadScrew-v0`` and for
Gymnasium's ``Pendulum-v1`` with the same loop and pre-drawn actions, and the batched
``LeadScrewVectorEnv`` at N copies, on one thread and on ``--threads`` (its compiled
step splits the copies over numba's threads). Each figure is the best of ``--repeats``
runs; these four are taken in interleaved rounds (one run of each per round), after
one untimed round, so that a ratio compares runs made under the same load. The batched
run is ``--batched-steps`` steps from a reset: by default one whole 1000-step episode
and the wave of autoresets that ends it.

``--breakdown`` adds where the batched run's time goes, on one thread (``breakdown``)
and on ``--threads`` (``breakdown_threads``): one reset wave of all copies, the
compiled kernel alone over the run's steps, and the rest (the env's own bookkeeping
around the kernel).

The batched env is also measured with its copies out of step (``out_of_step``, on one
thread and ``out_of_step_threads``): each copy ends at its own time, so a few restart
every step, as in training once end stops have desynchronised the copies.

SB3's ``VecEnv`` over the batched env (``agents.vec_env.TeleSurgVecEnv``) is measured
the same way, with every info key in each copy's info dict and with ``info_keys=()``.

When gymnax imports (the ``peers`` extra: ``pip install -e '.[peers]'``), the run
ends with gymnax's ``Pendulum-v1`` under ``jax.vmap`` + ``jax.jit`` at the same N and
number of steps, and the ratios of the batched figures to it; otherwise the JSON says
it was skipped and why.

    python benchmarks/env_speed.py --breakdown --json > docs/speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import gymnasium as gym
import numba
import numpy as np

import telesurg_env  # noqa: F401


def _single(env_id: str, n_steps: int, repeats: int, seed: int = 0, **kwargs: Any) -> float:
    env = gym.make(env_id, **kwargs)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, 1)).astype(np.float32)
    best = 0.0
    for r in range(seed, seed + repeats):
        env.reset(seed=r)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        best = max(best, n_steps / (time.perf_counter() - t0))
    env.close()
    return best


def _actions(num_envs: int, n_steps: int) -> np.ndarray:
    actions = np.random.default_rng(0).uniform(-1, 1, size=(n_steps, num_envs, 1))
    return actions.astype(np.float32)


def _batched(num_envs: int, n_steps: int, repeats: int, threads: int, seed: int = 0) -> float:
    envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=num_envs, num_threads=threads)
    actions = _actions(num_envs, n_steps)
    best = 0.0
    for r in range(seed, seed + repeats):
        envs.reset(seed=r)
        t0 = time.perf_counter()
        for a in actions:
            envs.step(a)
        best = max(best, n_steps * num_envs / (time.perf_counter() - t0))
    envs.close()
    return best


def _out_of_step(num_envs: int, n_steps: int, repeats: int, threads: int) -> dict[str, float]:
    """Env-steps/s of the batched env whose copies end at their own times, as in
    training once end stops have put them out of step: after a reset, each copy is
    driven into its upper end stop from a random step of the first episode on (it
    ends there, and from then on it restarts and truncates out of step with the
    others), then ``n_steps`` random steps are timed, ``repeats`` times in a row (the
    best counts), with the restarts per step they made."""
    envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=num_envs, num_threads=threads)
    rng = np.random.default_rng(0)
    envs.reset(seed=0)
    push_from = rng.integers(0, 1000, num_envs)
    for t in range(1000):
        actions = rng.uniform(-1, 1, size=(num_envs, 1))
        actions[t >= push_from] = 1.0
        envs.step(actions.astype(np.float32))
    best, restarts = 0.0, 0
    for _ in range(repeats):
        actions = _actions(num_envs, n_steps)
        ended = 0
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = envs.step(a)
            ended += int(np.count_nonzero(terminated | truncated))
        speed = n_steps * num_envs / (time.perf_counter() - t0)
        if speed > best:
            best, restarts = speed, ended
    envs.close()
    return {"env_steps_per_s": round(best), "restarts_per_step": round(restarts / n_steps, 2)}


def _sb3_adapter(num_envs: int, n_steps: int, repeats: int, info_keys: Any) -> float:
    """Env-steps/s of SB3's ``VecEnv`` over the batched env (``agents.vec_env``), one
    thread, the batched run's steps and actions; ``info_keys=None``: every info key
    in each copy's info dict, ``()``: none."""
    from agents.vec_env import TeleSurgVecEnv

    venv = TeleSurgVecEnv(num_envs, info_keys=info_keys)
    actions = _actions(num_envs, n_steps)
    best = 0.0
    for r in range(repeats):
        venv.seed(r)
        venv.reset()
        t0 = time.perf_counter()
        for a in actions:
            venv.step_async(a)
            venv.step_wait()
        best = max(best, n_steps * num_envs / (time.perf_counter() - t0))
    venv.close()
    return best


def _breakdown(num_envs: int, n_steps: int, repeats: int, threads: int = 1) -> dict[str, float]:
    """Seconds of one batched run on ``threads``: the whole run, one reset wave of
    every copy, the compiled kernel alone over the run's steps, and the rest."""
    envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=num_envs, num_threads=threads)
    venv = envs.unwrapped
    actions = _actions(num_envs, n_steps)
    volts = actions[:, :, 0].astype(np.float64) * venv.params.supply_v
    every = np.arange(num_envs)

    def best(run: Any) -> float:
        times = []
        for r in range(repeats):
            envs.reset(seed=r)
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        return min(times)

    def whole() -> None:
        for a in actions:
            envs.step(a)

    def kernel() -> None:
        for v in volts:
            venv.sim.advance(v)

    run_s = best(whole)
    wave_s = best(lambda: venv._reset_many(every))
    kernel_s = best(kernel)
    envs.close()
    return {
        "run_s": round(run_s, 4),
        "reset_wave_s": round(wave_s, 4),
        "kernel_s": round(kernel_s, 4),
        "bookkeeping_s": round(run_s - wave_s - kernel_s, 4),
    }


def _gymnax(num_envs: int, n_steps: int, repeats: int) -> dict[str, Any]:
    """gymnax's ``Pendulum-v1`` at ``num_envs`` copies under ``jax.vmap`` + ``jax.jit``
    (its own auto-reset step), on the same number of steps with pre-drawn actions and
    keys, compile time excluded, ``block_until_ready`` before the clock stops, the
    best of ``repeats``: env-steps/s of the whole rollout compiled as one
    ``jax.lax.scan`` that keeps each step's observation, reward, terminated and
    truncated (``env_steps_per_s``, what our env returns each step), of the same scan
    keeping only the reward (``reward_only_env_steps_per_s``: XLA then drops the
    work nothing reads), and of the jitted step called once per step from a Python
    loop, as our env is driven (``step_loop_env_steps_per_s``); with each, the cores
    jax kept busy. Or why it was skipped."""
    try:
        import gymnax
        import jax
        import jax.numpy as jnp
    except ImportError as exc:
        return {"skipped": f"gymnax not importable ({exc}); pip install -e '.[peers]'"}
    env, params = gymnax.make("Pendulum-v1")
    vstep = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    step = jax.jit(vstep)
    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    torque = float(params.max_torque)
    drawn = np.random.default_rng(0).uniform(-torque, torque, size=(n_steps, num_envs, 1))
    actions = jnp.asarray(drawn.astype(np.float32))
    per_step_actions = list(actions)

    def start(seed: int) -> tuple[Any, Any]:
        first, rest = jax.random.split(jax.random.key(seed))
        _, state = reset(jax.random.split(first, num_envs), params)
        keys = jax.random.split(rest, (n_steps, num_envs))
        return jax.block_until_ready((state, keys))

    def body(state: Any, xs: Any) -> tuple[Any, Any]:
        key, action = xs
        obs, state, reward, terminated, truncated, _ = vstep(key, state, action, params)
        return state, (obs, reward, terminated, truncated)

    def reward_body(state: Any, xs: Any) -> tuple[Any, Any]:
        key, action = xs
        _, state, reward, _, _, _ = vstep(key, state, action, params)
        return state, reward

    def scan(step_body: Any) -> Any:
        rollout = jax.jit(lambda state, keys, acts: jax.lax.scan(step_body, state, (keys, acts)))

        def run(seed: int) -> tuple[float, float]:
            state, keys = start(seed)
            t0, cpu0 = time.perf_counter(), time.process_time()
            jax.block_until_ready(rollout(state, keys, actions))
            return time.perf_counter() - t0, time.process_time() - cpu0

        return run

    def loop_run(seed: int) -> tuple[float, float]:
        state, keys = start(seed)
        per_step_keys = jax.block_until_ready(list(keys))
        t0, cpu0 = time.perf_counter(), time.process_time()
        for key, action in zip(per_step_keys, per_step_actions, strict=True):
            out = step(key, state, action, params)
            state = out[1]
        jax.block_until_ready(out)
        return time.perf_counter() - t0, time.process_time() - cpu0

    result: dict[str, Any] = {"jax": jax.__version__, "devices": str(jax.devices())}
    runs = (
        ("env_steps_per_s", scan(body)),
        ("reward_only_env_steps_per_s", scan(reward_body)),
        ("step_loop_env_steps_per_s", loop_run),
    )
    for name, run in runs:
        run(repeats)  # compiles (not timed)
        wall, cpu = min(run(r) for r in range(repeats))
        result[name] = round(n_steps * num_envs / wall)
        # The cores jax kept busy (process CPU time over wall time of the best run).
        result[name.replace("env_steps_per_s", "cores_used")] = round(cpu / wall, 2)
    return result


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
    most = int(numba.config.NUMBA_NUM_THREADS)
    p.add_argument(
        "--threads",
        type=int,
        default=most,
        help=f"threads of the second batched figure, 1 to {most} (default: {most}, "
        "numba's NUMBA_NUM_THREADS)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="runs per figure, the headline figures in interleaved rounds; the best "
        "counts (default: 5)",
    )
    p.add_argument("--breakdown", action="store_true", help="add where the batched run's time goes")
    p.add_argument("--json", action="store_true", help="print one JSON object only")
    args = p.parse_args()
    for name, low in (("steps", 1), ("num_envs", 1), ("batched_steps", 1), ("repeats", 1)):
        if getattr(args, name) < low:
            p.error(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(args, name)}")
    if not 1 <= args.threads <= most:
        p.error(f"--threads must be in [1, {most}], got {args.threads}")
    load_before = os.getloadavg()[0]
    # The headline figures in rounds, each round one run of every figure, the best of
    # each over the rounds: on a shared machine the speed swings by 2x over tens of
    # seconds, and figures measured one after another would be taken in different
    # swings (a ratio of a fast single-env run to a slow batched one, or the reverse).
    runs: dict[str, Any] = {
        "telesurg": lambda r: _single("TeleSurg/LeadScrew-v0", args.steps, 1, seed=r),
        "pendulum": lambda r: _single("Pendulum-v1", args.steps, 1, seed=r),
        "batched": lambda r: _batched(args.num_envs, args.batched_steps, 1, 1, seed=r),
    }
    if args.threads > 1:
        runs["threaded"] = lambda r: _batched(
            args.num_envs, args.batched_steps, 1, args.threads, seed=r
        )
    # One untimed round first: it compiles or loads every kernel and warms the caches,
    # so that even --repeats 1 times steady running (without it, 64 copies over 2000
    # steps measured 15.1x the single env at --repeats 1 and 18.4x at 3).
    for run in runs.values():
        run(args.repeats)
    best = {name: 0.0 for name in runs}
    for r in range(args.repeats):
        for name, run in runs.items():
            best[name] = max(best[name], run(r))
    telesurg, pendulum, batched = best["telesurg"], best["pendulum"], best["batched"]
    result: dict[str, Any] = {
        "telesurg_steps_per_s": round(telesurg),
        "pendulum_steps_per_s": round(pendulum),
        "batched_env_steps_per_s": round(batched),
        "batched_num_envs": args.num_envs,
        "batched_steps": args.batched_steps,
        "telesurg_over_pendulum": round(telesurg / pendulum, 3),
        "batched_over_single": round(batched / telesurg, 1),
    }
    if args.threads > 1:
        threaded = best["threaded"]
        result["batched_threads"] = args.threads
        result["batched_threads_env_steps_per_s"] = round(threaded)
        result["batched_threads_over_single"] = round(threaded / telesurg, 1)
    if args.breakdown:
        result["breakdown"] = _breakdown(args.num_envs, args.batched_steps, args.repeats)
        if args.threads > 1:
            result["breakdown_threads"] = _breakdown(
                args.num_envs, args.batched_steps, args.repeats, args.threads
            )
    # Copies out of step (each restarting at its own time), on one thread and on
    # --threads: what training meets once end stops have desynchronised the copies.
    result["out_of_step"] = _out_of_step(args.num_envs, args.batched_steps, args.repeats, 1)
    if args.threads > 1:
        result["out_of_step_threads"] = _out_of_step(
            args.num_envs, args.batched_steps, args.repeats, args.threads
        )
    for name, keys in (("sb3_adapter", None), ("sb3_adapter_no_info", ())):
        speed = _sb3_adapter(args.num_envs, args.batched_steps, args.repeats, keys)
        result[f"{name}_env_steps_per_s"] = round(speed)
    # Last, so that jax's threads are not there while ours are measured.
    peer = _gymnax(args.num_envs, args.batched_steps, args.repeats)
    result["gymnax_pendulum"] = peer
    if "skipped" not in peer:
        for ours in ("batched", "batched_threads"):
            if f"{ours}_env_steps_per_s" in result:
                mine = result[f"{ours}_env_steps_per_s"]
                result[f"{ours}_over_gymnax"] = round(mine / peer["env_steps_per_s"], 3)
                result[f"{ours}_over_gymnax_step_loop"] = round(
                    mine / peer["step_loop_env_steps_per_s"], 3
                )
    # The machine's load (1-minute average) before and after: on shared cores the
    # figures, and above all the threaded one, depend on it.
    result["load_average"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>32}: {v}")


if __name__ == "__main__":
    main()
