"""A trained agent as a :class:`~baselines.base.Controller` (for the leaderboard).

An agent is an SB3 ``.zip`` with an optional ``agent.json`` beside it. The project's
own agents (``telesurg train --export``) have both; a model trained with plain SB3 code
needs only the zip: its algorithm is read from the zip when ``agent.json`` does not
name it, and its ``ref_history`` from its observation size. See docs/leaderboard.md.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.residual import ResidualCore, base_for_env
from baselines.base import episode_starts

__all__ = [
    "AGENT_ENV_KEYS",
    "AgentController",
    "AgentFiles",
    "AgentLoadError",
    "algorithm_class",
    "infer_ref_history",
    "load_agent",
    "read_agent",
    "zip_algorithm",
]

#: The ``env_kwargs`` of an agent that the leaderboard applies: what shapes its
#: observation or its period. Everything else (reference, latencies, noise) is the
#: scenario's.
AGENT_ENV_KEYS = ("ref_history", "dt")

_SB3 = {"a2c": "A2C", "ddpg": "DDPG", "ppo": "PPO", "sac": "SAC", "td3": "TD3"}
_CONTRIB = {
    "ars": "ARS",
    "crossq": "CrossQ",
    "recurrentppo": "RecurrentPPO",
    "ppo_lstm": "RecurrentPPO",
    "tqc": "TQC",
    "trpo": "TRPO",
}
#: Observation entries of ``TeleSurg/LeadScrew-v0`` besides the reference history.
_LEAD_SCREW_FIXED_OBS = 4


class AgentLoadError(ValueError):
    """A trained agent that is missing, incomplete or corrupt."""


def algorithm_class(name: str) -> Any:
    """The SB3 (or sb3-contrib, when installed) class of algorithm ``name``."""
    key = str(name).lower()
    if key in _SB3:
        import stable_baselines3

        return getattr(stable_baselines3, _SB3[key])
    if key in _CONTRIB:
        try:
            import sb3_contrib
        except ImportError:
            raise AgentLoadError(f"algorithm {name!r} needs sb3-contrib (not installed)") from None
        return getattr(sb3_contrib, _CONTRIB[key])
    raise AgentLoadError(f"unknown algorithm {name!r}; known: {sorted({*_SB3, *_CONTRIB})}")


def zip_algorithm(model_path: Path) -> str:
    """The algorithm of an SB3 zip, from its saved data (policy class and keys).

    PPO and A2C share their policy class: ``clip_range`` tells them apart (either
    loads the same policy for ``predict``).
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    data, _, _ = load_from_zip_file(model_path, load_data=True, device="cpu")
    if data is None:
        raise ValueError("no saved data")
    module = getattr(data.get("policy_class"), "__module__", "")
    parts = module.split(".")
    if parts[0] == "sb3_contrib" and len(parts) > 1:
        return {"ppo_recurrent": "recurrentppo"}.get(parts[1], parts[1])
    if len(parts) > 1 and parts[1] in ("sac", "td3"):
        return parts[1]
    if "clip_range" in data:
        return "ppo"
    if "n_steps" in data:
        return "a2c"
    raise ValueError(f"cannot tell the algorithm from policy class {module or '?'}")


@dataclass(frozen=True)
class AgentFiles:
    """An agent's files and description, read without building the model."""

    model_path: Path
    meta_path: Path | None
    meta: dict[str, Any] = field(default_factory=dict)
    algo: str = "ppo"

    def env_overrides(self) -> dict[str, Any]:
        """The agent's env kwargs the leaderboard applies (:data:`AGENT_ENV_KEYS`)."""
        kwargs = self.meta.get("env_kwargs") or {}
        return {k: kwargs[k] for k in AGENT_ENV_KEYS if k in kwargs}


def read_agent(path: Path) -> AgentFiles:
    """Describe the agent at ``path``: a folder with ``model.zip`` or a ``.zip`` file.

    ``agent.json`` (beside the zip, optional) may give ``algo``, ``env_kwargs``,
    ``residual`` and ``residual_scale``. Without ``env_kwargs.ref_history`` it is taken
    from the model's observation size (``4 + ref_history`` on ``TeleSurg/LeadScrew-v0``).
    Raises :class:`AgentLoadError` naming the file on any problem.
    """
    path = Path(path)
    model_path = path / "model.zip" if path.is_dir() else path
    if not model_path.is_file():
        raise AgentLoadError(f"trained agent file missing: {model_path}")
    meta_path = model_path.parent / "agent.json"
    meta: dict[str, Any] = {}
    if meta_path.is_file():
        try:
            meta = json.loads(meta_path.read_text())
            if not isinstance(meta, dict):
                raise ValueError("not a JSON object")
            if meta.get("env_kwargs") is not None and not isinstance(meta["env_kwargs"], dict):
                raise ValueError("env_kwargs must be an object")
        except ValueError as err:
            raise AgentLoadError(f"{meta_path}: not a valid agent description ({err})") from None
    elif path.is_dir():
        raise AgentLoadError(f"trained agent file missing: {meta_path}")
    try:
        algo = str(meta["algo"]) if "algo" in meta else zip_algorithm(model_path)
    except Exception as err:  # zip/pickle errors all mean "corrupt"
        raise AgentLoadError(
            f"{model_path}: cannot be loaded: {_why_corrupt(model_path, err)}"
        ) from None
    algorithm_class(algo)  # a known algorithm, or AgentLoadError
    return AgentFiles(model_path, meta_path if meta_path.is_file() else None, meta, algo.lower())


def infer_ref_history(files: AgentFiles) -> dict[str, Any]:
    """:meth:`AgentFiles.env_overrides`, with ``ref_history`` read from the model's
    observation size when the description does not give it."""
    over = files.env_overrides()
    if "ref_history" in over:
        return over
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(files.model_path, load_data=True, device="cpu")
        n_obs = int(data["observation_space"].shape[0])
    except Exception as err:
        why = _why_corrupt(files.model_path, err)
        raise AgentLoadError(f"{files.model_path}: cannot be loaded: {why}") from None
    if files.meta.get("residual_taps"):
        raise AgentLoadError(
            f"{files.meta_path}: a residual agent with taps needs env_kwargs.ref_history"
        )
    n_hist = n_obs - _LEAD_SCREW_FIXED_OBS - (1 if files.meta.get("residual") else 0)
    if n_hist < 1:
        raise AgentLoadError(
            f"{files.model_path}: observes {n_obs} entries, not a TeleSurg/LeadScrew-v0 agent"
        )
    return {**over, "ref_history": n_hist}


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
            action, state = self.model.predict(
                obs, state=state, episode_start=episode_start, deterministic=deterministic
            )
            return np.asarray(action, np.float32), state
        start = episode_starts(episode_start, 1 if obs.ndim == 1 else obs.shape[0])
        aug, a_base = self.core.augment(obs, start)
        a_agent, state = self.model.predict(
            aug, state=state, episode_start=start, deterministic=deterministic
        )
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
    """Load the agent at ``agent_dir`` (see :func:`read_agent`) for use on ``env``.

    ``env`` supplies what the residual base controller needs (axis parameters, period,
    measured latencies). Raises :class:`AgentLoadError` naming the file on any problem.
    """
    files = read_agent(agent_dir)
    meta, model_path = files.meta, files.model_path
    try:
        model = algorithm_class(files.algo).load(model_path, device="cpu")
    except AgentLoadError:
        raise
    except Exception as err:  # zip/pickle/torch errors all mean "corrupt"
        why = _why_corrupt(model_path, err)
        raise AgentLoadError(f"{model_path}: cannot be loaded: {why}") from None
    core = None
    if meta.get("residual"):
        try:
            core = ResidualCore(
                base_for_env(meta["residual"], env),
                float(meta.get("residual_scale", 0.3)),
                taps=int(meta.get("residual_taps", 0)),
                correct=str(meta.get("residual_correct", "action")),
                ref_history=int(env.unwrapped.config.ref_history),  # type: ignore[attr-defined]
            )
        except (TypeError, ValueError) as err:
            raise AgentLoadError(f"{files.meta_path}: {err}") from None
    n_env = int(env.observation_space.shape[0])  # type: ignore[index]
    expected = core.observation_size(n_env) if core else n_env
    got = model.observation_space.shape
    if got is None or len(got) != 1 or got[0] != expected:
        raise AgentLoadError(
            f"{model_path}: the agent expects observation shape {got}, this env gives "
            f"({expected},); build the env with the agent's env_kwargs"
        )
    if model.action_space.shape != env.action_space.shape:
        raise AgentLoadError(
            f"{model_path}: the agent's actions have shape {model.action_space.shape}, "
            f"the env's {env.action_space.shape}"
        )
    return AgentController(model, meta, core)
