"""Train a stable-baselines3 agent on a TeleSurg env, resumably.

``train(cfg, seed=..., out_dir=...)`` writes into ``out_dir``:

* ``model.zip`` (the agent with the best held-out evaluation; ``last_model.zip`` is the
  final one) and ``agent.json`` (how to rebuild and run it: algo,
  env id and kwargs, residual base and scale, config hash, seed, steps, command);
* ``checkpoints/`` (``rl_model_<steps>_steps.zip`` and, off-policy, the replay buffer):
  a stopped run resumes from the last one when started again;
* ``logs/`` (SB3 CSV ``progress.csv`` and TensorBoard events), ``eval/evaluations.npz``
  (held-out evaluations).

How evaluations and step counts work (so that "best" means best):

* SB3 trains in chunks: PPO collects ``n_steps x n_envs`` steps and then updates, the
  off-policy algorithms ``train_freq x n_envs``. A budget that is not a whole number of
  chunks is rounded up to one (with a warning) and the rounded budget is what the
  agent's record and config say, equal to the model's ``num_timesteps``.
* Evaluations and checkpoints happen between chunks, after an update, never in the
  middle of a rollout: the evaluated policy is the one just updated. Their period is
  ``eval_freq`` rounded up to whole chunks, and the final policy is always evaluated.
  No evaluation runs before the first update, so the exported ``model.zip`` is the
  untrained policy only when training never updated it (then a warning says so).
* Every evaluation resets the evaluation env to the same seeds (``10 000 + seed``, never
  used in training), so one policy scores the same each time and the best of several
  is picked on the policy, not on the noise.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import shutil
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

import telesurg_env  # noqa: F401
from agents.config import TrainConfig, config_hash, settings_changed
from agents.residual import ResidualWrapper

__all__ = [
    "EVAL_SEED_OFFSET",
    "SeededEvalCallback",
    "chunk_steps",
    "latest_checkpoint",
    "make_training_env",
    "planned_steps",
    "train",
]

#: Evaluation (held-out) seeds start here; training envs use seed .. seed + n_envs - 1.
EVAL_SEED_OFFSET = 10_000
_ON_POLICY = ("ppo", "recurrentppo")


def _algo_class(algo: str) -> Any:
    """The SB3 class of ``algo`` (RecurrentPPO from sb3-contrib)."""
    from stable_baselines3 import PPO, SAC, TD3

    if algo == "recurrentppo":
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError:
            raise ValueError(
                "--algo recurrentppo needs sb3-contrib: pip install sb3-contrib (the 'recurrent' "
                "extra)"
            ) from None
        return RecurrentPPO
    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


def _warn(message: str) -> None:
    # A UserWarning: `telesurg train` prints it as one line, a library caller can filter it.
    warnings.warn(message, UserWarning, stacklevel=3)


def chunk_steps(cfg: TrainConfig) -> int:
    """Env steps SB3 collects between two updates: ``n_steps x n_envs`` for PPO,
    ``train_freq x n_envs`` for SAC and TD3 (SB3's defaults when not configured)."""
    if cfg.algo in _ON_POLICY:
        return int(cfg.hyperparams.get("n_steps", 2048)) * cfg.n_envs
    return int(cfg.hyperparams.get("train_freq", 1)) * cfg.n_envs


def planned_steps(cfg: TrainConfig) -> int:
    """``cfg.n_timesteps`` rounded up to whole chunks: what SB3 really trains."""
    chunk = chunk_steps(cfg)
    return math.ceil(cfg.n_timesteps / chunk) * chunk


#: The env whose copies the batched env steps together (``--batched``).
BATCHED_ENV_ID = "TeleSurg/LeadScrew-v0"


def check_batched(cfg: TrainConfig) -> None:
    """Refuse a config the batched env cannot train (before anything is written)."""
    if cfg.env_id != BATCHED_ENV_ID:
        raise ValueError(
            f"--batched trains on {BATCHED_ENV_ID}'s batched env, got --env {cfg.env_id}"
        )
    if cfg.residual is not None:
        raise ValueError(
            f"--batched does not take a residual agent (the config's residual: "
            f"{cfg.residual}): its wrapper runs a controller per single env"
        )


def make_training_env(
    cfg: TrainConfig, *, seed: int, n_envs: int | None = None, batched: bool = False
) -> Any:
    """An SB3 VecEnv of ``cfg``'s env (with the residual wrapper if configured): SB3's
    ``make_vec_env`` over ``n_envs`` single envs, or with ``batched`` all of them in one
    :class:`~agents.vec_env.TeleSurgVecEnv` (one compiled call a step; copy ``i`` is the
    single env seeded ``seed + i``, as ``make_vec_env``'s env ``i``), with SB3's
    ``VecMonitor`` for the episode statistics ``Monitor`` gives the single envs."""
    from stable_baselines3.common.env_util import make_vec_env

    n = cfg.n_envs if n_envs is None else n_envs
    if batched:
        from stable_baselines3.common.vec_env import VecMonitor

        from agents.vec_env import TeleSurgVecEnv

        check_batched(cfg)
        # No info entries per copy: SB3 reads none, and building them costs more than
        # the physics at large N (docs/speed.md); the ended copies' terminal
        # observation and time-limit flag are there regardless.
        venv = TeleSurgVecEnv(n, info_keys=(), **cfg.env_kwargs)
        venv.seed(seed)
        return VecMonitor(venv)
    wrapper = None
    if cfg.residual is not None:
        base, scale, taps = cfg.residual, cfg.residual_scale, cfg.residual_taps
        correct = cfg.residual_correct

        def wrapper(env: gym.Env) -> gym.Env:
            return ResidualWrapper(env, base, scale, taps, correct)

    return make_vec_env(
        cfg.env_id,
        n_envs=n,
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


class SeededEvalCallback(EvalCallback):
    """SB3's ``EvalCallback``, run after updates only and on the same seeds each time.

    Parameters
    ----------
    eval_env : VecEnv
        The held-out evaluation env; reset to ``eval_seed`` before every evaluation.
    eval_seed : int
        Seed of every evaluation's first episode (the others follow from it).
    eval_every : int
        Env steps between evaluations, at least; checked between rollouts.
    **kwargs
        ``EvalCallback``'s (``n_eval_episodes``, ``log_path``, ...).
    """

    def __init__(self, eval_env: Any, *, eval_seed: int, eval_every: int, **kwargs: Any):
        super().__init__(eval_env, eval_freq=1, **kwargs)
        self.eval_seed = int(eval_seed)
        self.eval_every = int(eval_every)
        self._steps_at_eval = 0
        self._updates_at_eval = 0

    def restore(self, npz: Path, *, best_saved: bool) -> None:
        """Continue the evaluation log of a resumed run (and its best score)."""
        if not npz.is_file():
            return
        with np.load(npz) as ev:
            steps, results, lengths = ev["timesteps"], ev["results"], ev["ep_lengths"]
        if results.ndim != 2 or results.shape[1] != self.n_eval_episodes:
            # Other evaluation episodes: scores not comparable; keep the old log aside.
            npz.rename(npz.with_name(f"evaluations_before_{int(steps.max(initial=0))}.npz"))
            return
        self.evaluations_timesteps = [int(t) for t in steps]
        self.evaluations_results = [list(map(float, r)) for r in results]
        self.evaluations_length = [list(map(int, n)) for n in lengths]
        if best_saved and self.evaluations_results:
            self.best_mean_reward = max(float(np.mean(r)) for r in self.evaluations_results)

    def _init_callback(self) -> None:
        super()._init_callback()
        self._steps_at_eval = int(self.model.num_timesteps)
        self._updates_at_eval = int(self.model._n_updates)

    def evaluate(self) -> bool:
        """Evaluate the current policy now, on the fixed seeds."""
        self.num_timesteps = int(self.model.num_timesteps)
        self._steps_at_eval = self.num_timesteps
        self._updates_at_eval = int(self.model._n_updates)
        self.eval_env.seed(self.eval_seed)
        return EvalCallback._on_step(self)  # eval_freq is 1: it evaluates

    def _on_step(self) -> bool:
        return True  # never in the middle of a rollout

    def _on_rollout_start(self) -> None:
        # A rollout starts after the previous chunk's update (if any).
        updated = self.model._n_updates > self._updates_at_eval
        if updated and self.model.num_timesteps - self._steps_at_eval >= self.eval_every:
            self.evaluate()

    def _on_training_end(self) -> None:
        if self.model._n_updates > self._updates_at_eval:
            self.evaluate()


class _Checkpoints(BaseCallback):
    """``rl_model_<steps>_steps.zip`` between rollouts (after an update) and at the
    end, so a resumed run starts from a whole chunk."""

    def __init__(self, ckpt_dir: Path, every: int, replay: bool) -> None:
        super().__init__()
        self.ckpt_dir, self.every, self.replay = ckpt_dir, int(every), bool(replay)
        self._last = 0

    def _init_callback(self) -> None:
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        self._last = int(self.model.num_timesteps)

    def save(self) -> None:
        n = self._last = int(self.model.num_timesteps)
        self.model.save(self.ckpt_dir / f"rl_model_{n}_steps.zip")
        if self.replay:
            self.model.save_replay_buffer(self.ckpt_dir / f"rl_model_replay_buffer_{n}_steps.pkl")

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps - self._last >= self.every:
            self.save()

    def _on_training_end(self) -> None:
        if self.model.num_timesteps > self._last:
            self.save()


def _held_algorithm(path: Path) -> str:
    from agents.policy import zip_algorithm

    try:
        return zip_algorithm(path)
    except Exception as err:
        raise ValueError(f"{path}: cannot be read ({type(err).__name__}: {err})") from None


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
    batched: bool = False,
) -> Path:
    """Train (or resume) ``cfg`` with ``seed``; return the path of ``model.zip``.

    Parameters
    ----------
    cfg : TrainConfig
        The run; ``n_timesteps`` is rounded up to whole chunks (:func:`planned_steps`).
    seed : int
        Training seed, in [0, 10 000 - n_envs) (higher seeds are held out).
    out_dir : Path
        Run folder; a folder with checkpoints is resumed (same algorithm only).
    eval_freq : int
        Env steps between held-out evaluations, >= 1, rounded up to whole chunks
        (default 5000); the final policy is always evaluated.
    n_eval_episodes : int
        Episodes per evaluation, >= 1 (default 5).
    checkpoint_freq : int
        Env steps between checkpoints, >= 1 (default 10 000); the end is always saved.
    batched : bool
        Train on the batched env (:func:`make_training_env`): the same episodes as the
        ``n_envs`` single envs, stepped in one compiled call (``TeleSurg/LeadScrew-v0``
        only, no residual agent). The held-out evaluation is the single env's either
        way.
    """
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.utils import set_random_seed

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    if seed + cfg.n_envs > EVAL_SEED_OFFSET:
        raise ValueError(
            f"seed must be < {EVAL_SEED_OFFSET - cfg.n_envs} (higher seeds are held out)"
        )
    for name, value in (
        ("eval_freq", eval_freq),
        ("n_eval_episodes", n_eval_episodes),
        ("checkpoint_freq", checkpoint_freq),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    if batched:
        check_batched(cfg)
    ckpt_dir = out_dir / "checkpoints"
    found = latest_checkpoint(ckpt_dir)
    if found is not None:
        held = _held_algorithm(found[0])
        if held != cfg.algo:
            raise ValueError(
                f"{out_dir} holds a {held} run ({found[0].name}), not {cfg.algo}: resume it "
                f"with --algo {held} or train {cfg.algo} into another --out"
            )
    # A resumed run continues the run in --out: its config (but the step budget) and
    # its seed must be the run's own, or agent.json would describe another run.
    identity = {**{k: v for k, v in cfg.as_dict().items() if k != "n_timesteps"}, "seed": seed}
    identity = json.loads(json.dumps(identity, sort_keys=True, default=str))
    run_file = out_dir / "run.json"
    stored_run = (
        json.loads(run_file.read_text()) if found is not None and run_file.is_file() else None
    )
    changed = (
        None if stored_run is None else settings_changed(stored_run.get("identity", {}), identity)
    )
    if changed is not None:
        was, now = changed
        raise ValueError(
            f"{out_dir} holds a run made with {was}; this one asks for {now}: resume it "
            "with its own settings (a bigger --steps is fine), or train into another --out"
        )
    requested = cfg.n_timesteps
    chunk = chunk_steps(cfg)
    cfg = replace(cfg, n_timesteps=planned_steps(cfg))
    if cfg.n_timesteps != requested:
        what = "n_steps x n_envs" if cfg.algo in _ON_POLICY else "train_freq x n_envs"
        _warn(
            f"{requested} steps is not a whole number of {cfg.algo} rollouts ({what} = "
            f"{chunk}); training {cfg.n_timesteps}"
        )
    eval_every = max(chunk, math.ceil(eval_freq / chunk) * chunk)
    ckpt_every = max(chunk, math.ceil(checkpoint_freq / chunk) * chunk)
    algo = _algo_class(cfg.algo)  # (a missing sb3-contrib: before anything is written)
    out_dir.mkdir(parents=True, exist_ok=True)
    # Which env stepped which part of the run (--batched or not: the same episodes).
    segments = [] if stored_run is None else list(stored_run.get("segments", []))
    start = 0 if found is None else found[1]
    if start < cfg.n_timesteps or not segments:  # (a run already done trains nothing)
        segments.append({"from_step": start, "batched": batched})
    run_file.write_text(
        json.dumps({"identity": identity, "segments": segments}, indent=2, sort_keys=True) + "\n"
    )
    # One seeding block: python, numpy, torch; the envs by their reset seeds.
    set_random_seed(seed)
    torch.set_num_threads(1)
    env = make_training_env(cfg, seed=seed, batched=batched)
    eval_env = make_training_env(cfg, seed=EVAL_SEED_OFFSET + seed, n_envs=1)
    if found is not None:
        path, done = found
        try:
            model = algo.load(path, env=env, device="cpu")
        except (ValueError, KeyError) as err:
            env.close()
            eval_env.close()
            why = " ".join(str(err).split())[:300]
            raise ValueError(f"{path}: cannot resume it with this config ({why})") from None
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
    best = out_dir / "best" / "best_model.zip"
    evaluator = SeededEvalCallback(
        eval_env,
        eval_seed=EVAL_SEED_OFFSET + seed,
        eval_every=eval_every,
        n_eval_episodes=n_eval_episodes,
        log_path=str(out_dir / "eval"),
        best_model_save_path=str(best.parent),
        deterministic=True,
        verbose=0,
    )
    if found is not None:
        evaluator.restore(out_dir / "eval" / "evaluations.npz", best_saved=best.is_file())
    callbacks = CallbackList(
        [_Checkpoints(ckpt_dir, ckpt_every, cfg.algo in ("sac", "td3")), evaluator]
    )
    remaining = cfg.n_timesteps - done
    if remaining > 0:
        with warnings.catch_warnings():
            # The held-out evaluation is the single env's on purpose, also when the
            # training env is the batched one (SB3 warns that their types differ).
            warnings.filterwarnings("ignore", message="Training and eval env are not of the same")
            model.learn(
                total_timesteps=remaining,
                callback=callbacks,
                progress_bar=progress_bar,
                reset_num_timesteps=found is None,
            )
    model.logger.close()  # flush and close progress.csv and the TensorBoard writer
    model.save(out_dir / "last_model.zip")
    trained = int(model.num_timesteps)
    # The agent kept is the best one on the held-out evaluation seeds; every evaluation
    # followed an update, so it is the untrained policy only if none happened.
    model_path = out_dir / "model.zip"
    if not best.is_file():
        _warn(f"no evaluation ran (no update in {trained} steps): model.zip is the last policy")
    shutil.copy2(best if best.is_file() else out_dir / "last_model.zip", model_path)
    meta = {
        "algo": cfg.algo,
        "env_id": cfg.env_id,
        "env_kwargs": cfg.env_kwargs,
        "residual": cfg.residual,
        "residual_scale": cfg.residual_scale,
        "residual_taps": cfg.residual_taps,
        "residual_correct": cfg.residual_correct,
        "config": cfg.as_dict(),
        "config_hash": config_hash(cfg),
        "seed": seed,
        # True or False for the whole run; a list of its parts if it was resumed with the
        # other (each part's first step and flag).
        "batched": segments[0]["batched"]
        if all(seg["batched"] == segments[0]["batched"] for seg in segments)
        else [[seg["from_step"], seg["batched"]] for seg in segments],
        "n_timesteps": trained,
        "n_timesteps_requested": requested,
        "eval_every_steps": eval_every,
        "eval_seed": EVAL_SEED_OFFSET + seed,
        "command": " ".join(shlex.quote(a) for a in ["telesurg", *sys.argv[1:]])
        if sys.argv
        else "",
    }
    (out_dir / "agent.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    env.close()
    eval_env.close()
    return model_path
