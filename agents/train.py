"""Train a stable-baselines3 agent on a TeleSurg env, resumably.

``train(cfg, seed=..., out_dir=...)`` writes into ``out_dir``:

* ``model.zip`` (the agent with the best held-out evaluation; ``last_model.zip`` is the
  final one) and ``agent.json`` (how to rebuild and run it: algo,
  env id and kwargs, residual base and scale, config hash, seed, steps, command);
* ``checkpoints/`` (``rl_model_<steps>_steps.zip`` and, off-policy, the replay buffer):
  a stopped run resumes from the last one when started again;
* ``logs/`` (SB3 CSV ``progress.csv`` and TensorBoard events), ``eval/evaluations.npz``
  (EvalCallback on held-out seeds, which no training episode uses).
"""

from __future__ import annotations

import json
import re
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import telesurg_env  # noqa: F401
from agents.config import TrainConfig, config_hash
from agents.residual import ResidualWrapper

__all__ = ["EVAL_SEED_OFFSET", "latest_checkpoint", "make_training_env", "train"]

#: Evaluation (held-out) seeds start here; training envs use seed .. seed + n_envs - 1.
EVAL_SEED_OFFSET = 10_000


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


def make_training_env(cfg: TrainConfig, *, seed: int, n_envs: int | None = None) -> Any:
    """An SB3 VecEnv of ``cfg``'s env (with the residual wrapper if configured)."""
    from stable_baselines3.common.env_util import make_vec_env

    wrapper = None
    if cfg.residual is not None:
        base, scale = cfg.residual, cfg.residual_scale

        def wrapper(env: gym.Env) -> gym.Env:
            return ResidualWrapper(env, base, scale)

    return make_vec_env(
        cfg.env_id,
        n_envs=cfg.n_envs if n_envs is None else n_envs,
        seed=seed,
        env_kwargs=dict(cfg.env_kwargs),
        wrapper_class=wrapper,
    )


def latest_checkpoint(ckpt_dir: Path) -> tuple[Path, int] | None:
    """The checkpoint with the most steps in ``ckpt_dir`` (and its step count)."""
    best: tuple[Path, int] | None = None
    for p in ckpt_dir.glob("rl_model_*_steps.zip"):
        m = re.fullmatch(r"rl_model_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[1]):
            best = (p, int(m.group(1)))
    return best


def _zero_last_layer(model: Any) -> None:
    """Residual agents start as the base controller: zero the actor's output layer."""
    import torch

    with torch.no_grad():
        policy = model.policy
        for name in ("action_net", "mu"):
            layer = getattr(policy, name, None) or getattr(
                getattr(policy, "actor", None), name, None
            )
            if isinstance(layer, torch.nn.Linear):
                layer.weight.zero_()
                layer.bias.zero_()
            elif isinstance(layer, torch.nn.Sequential):
                lin = [m for m in layer if isinstance(m, torch.nn.Linear)][-1]
                lin.weight.zero_()
                lin.bias.zero_()
        if hasattr(policy, "actor_target") and hasattr(policy, "actor"):
            policy.actor_target.load_state_dict(policy.actor.state_dict())


def train(
    cfg: TrainConfig,
    *,
    seed: int,
    out_dir: Path,
    eval_freq: int = 5_000,
    n_eval_episodes: int = 5,
    checkpoint_freq: int = 10_000,
    progress_bar: bool = True,
    verbose: int = 0,
) -> Path:
    """Train (or resume) ``cfg`` with ``seed``; return the path of ``model.zip``."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import set_random_seed

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if seed + cfg.n_envs > EVAL_SEED_OFFSET:
        raise ValueError(
            f"seed must be < {EVAL_SEED_OFFSET - cfg.n_envs} (higher seeds are held out)"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_dir = out_dir / "checkpoints"
    # One seeding block: python, numpy, torch; the envs by their reset seeds.
    set_random_seed(seed)
    torch.set_num_threads(1)
    env = make_training_env(cfg, seed=seed)
    eval_env = make_training_env(cfg, seed=EVAL_SEED_OFFSET + seed, n_envs=1)
    algo = _algo_class(cfg.algo)
    found = latest_checkpoint(ckpt_dir)
    if found is not None:
        path, done = found
        model = algo.load(path, env=env, device="cpu")
        buffer = ckpt_dir / f"rl_model_replay_buffer_{done}_steps.pkl"
        if buffer.is_file() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(buffer)
        print(f"resuming {cfg.algo} from {path.name} ({done} steps done)", file=sys.stderr)
    else:
        done = 0
        kwargs = dict(cfg.hyperparams)
        if cfg.algo == "td3" and cfg.action_noise_sigma:
            n_act = int(np.prod(env.action_space.shape))
            kwargs["action_noise"] = NormalActionNoise(
                np.zeros(n_act), cfg.action_noise_sigma * np.ones(n_act)
            )
        model = algo(
            cfg.policy,
            env,
            seed=seed,
            device="cpu",
            verbose=verbose,
            policy_kwargs=cfg.policy_kwargs.to_sb3(),
            **kwargs,
        )
        if cfg.residual is not None:
            _zero_last_layer(model)
    run_name = f"{cfg.env_id.replace('/', '-')}__{cfg.algo}__{seed}__{int(time.time())}"
    model.set_logger(configure(str(out_dir / "logs" / run_name), ["csv", "tensorboard"]))
    callbacks = CallbackList(
        [
            CheckpointCallback(
                save_freq=max(1, checkpoint_freq // cfg.n_envs),
                save_path=str(ckpt_dir),
                save_replay_buffer=cfg.algo in ("sac", "td3"),
            ),
            EvalCallback(
                eval_env,
                n_eval_episodes=n_eval_episodes,
                eval_freq=max(1, eval_freq // cfg.n_envs),
                log_path=str(out_dir / "eval"),
                best_model_save_path=str(out_dir / "best"),
                deterministic=True,
                verbose=0,
            ),
        ]
    )
    remaining = cfg.n_timesteps - done
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=progress_bar,
            reset_num_timesteps=found is None,
        )
    model.logger.close()  # flush and close progress.csv and the TensorBoard writer
    model.save(out_dir / "last_model.zip")
    # The agent kept is the best one on the held-out evaluation seeds (EvalCallback),
    # or the last one if no evaluation ran.
    best = out_dir / "best" / "best_model.zip"
    model_path = out_dir / "model.zip"
    import shutil

    shutil.copy2(best if best.is_file() else out_dir / "last_model.zip", model_path)
    meta = {
        "algo": cfg.algo,
        "env_id": cfg.env_id,
        "env_kwargs": cfg.env_kwargs,
        "residual": cfg.residual,
        "residual_scale": cfg.residual_scale,
        "config": cfg.as_dict(),
        "config_hash": config_hash(cfg),
        "seed": seed,
        "n_timesteps": cfg.n_timesteps,
        "command": " ".join(shlex.quote(a) for a in ["telesurg", *sys.argv[1:]])
        if sys.argv
        else "",
    }
    (out_dir / "agent.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    env.close()
    eval_env.close()
    return model_path
