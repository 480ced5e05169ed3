"""A trained agent as a :class:`~baselines.base.Controller` (for the leaderboard)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.residual import ResidualCore, base_for_env
from baselines.base import episode_starts

__all__ = ["AgentController", "AgentLoadError", "load_agent"]


class AgentLoadError(ValueError):
    """A trained agent that is missing, incomplete or corrupt."""


class AgentController:
    """An SB3 model (optionally residual on a base controller) behind ``predict``."""

    def __init__(self, model: Any, meta: dict[str, Any], core: ResidualCore | None) -> None:
        self.model = model
        self.meta = meta
        self.core = core

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs = np.asarray(observation, dtype=np.float32)
        if self.core is None:
            action, _ = self.model.predict(obs, deterministic=deterministic)
            return np.asarray(action, np.float32), state
        start = episode_starts(episode_start, 1 if obs.ndim == 1 else obs.shape[0])
        aug, a_base = self.core.augment(obs, start)
        a_agent, _ = self.model.predict(aug, deterministic=deterministic)
        return self.core.combine(a_base, a_agent), state


def _why_corrupt(model_path: Path, err: Exception) -> str:
    """One line on what is wrong with a stable-baselines3 ``model.zip`` that failed to
    load: torch's own messages run to several lines of advice on ``weights_only``."""
    import io
    import zipfile

    import torch

    if not zipfile.is_zipfile(model_path):
        return "not a zip archive"
    with zipfile.ZipFile(model_path) as zf:
        names = zf.namelist()
        if "data" not in names:
            return "no 'data' entry: not a stable-baselines3 save"
        for name in names:
            if not name.endswith(".pth"):
                continue
            try:
                torch.load(io.BytesIO(zf.read(name)), map_location="cpu", weights_only=True)
            except Exception as member_err:
                return f"its {name} is not a readable PyTorch file ({type(member_err).__name__})"
    first = next((line.strip() for line in str(err).splitlines() if line.strip()), "")
    return f"{type(err).__name__}: {first[:200]}"


def load_agent(agent_dir: Path, env: gym.Env) -> AgentController:
    """Load ``agent_dir/model.zip`` + ``agent.json`` for use on ``env``.

    ``env`` supplies what the residual base controller needs (axis parameters, period,
    measured latencies). Raises :class:`AgentLoadError` naming the file on any problem.
    """
    from stable_baselines3 import PPO, SAC, TD3

    meta_path, model_path = agent_dir / "agent.json", agent_dir / "model.zip"
    for p in (meta_path, model_path):
        if not p.is_file():
            raise AgentLoadError(f"trained agent file missing: {p}")
    try:
        meta = json.loads(meta_path.read_text())
        algo = {"ppo": PPO, "sac": SAC, "td3": TD3}[meta["algo"]]
    except (ValueError, KeyError) as err:
        raise AgentLoadError(f"{meta_path}: not a valid agent description ({err})") from None
    try:
        model = algo.load(model_path, device="cpu")
    except Exception as err:  # zip/pickle/torch errors all mean "corrupt"
        why = _why_corrupt(model_path, err)
        raise AgentLoadError(f"{model_path}: cannot be loaded: {why}") from None
    core = None
    if meta.get("residual"):
        core = ResidualCore(base_for_env(meta["residual"], env), float(meta["residual_scale"]))
    expected = env.observation_space.shape[0] + (1 if core else 0)  # type: ignore[index]
    if model.observation_space.shape[0] != expected:
        raise AgentLoadError(
            f"{model_path}: the agent expects {model.observation_space.shape[0]} observation "
            f"entries, this env gives {expected}; build the env with the agent's env_kwargs"
        )
    return AgentController(model, meta, core)
