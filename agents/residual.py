"""The residual policy: a classic controller's action plus a learned correction.

``action = clip(a_base + scale * a_agent, -1, 1)``. The agent observes the env's
observation with the base controller's action appended (it sees what the base is about
to do). With a zero correction it *is* the base controller, so training starts at the
base controller's performance (the actor's last layer is initialised to zero).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from baselines.base import Controller
from baselines.registry import make_controller
from baselines.reversal import ReversalBrake

__all__ = ["ResidualCore", "ResidualWrapper", "base_for_env"]


def base_for_env(name: str, env: gym.Env) -> Controller:
    """Build base controller ``name`` with what the arm side of ``env`` knows."""
    u = env.unwrapped
    cfg = u.config  # type: ignore[attr-defined]
    return make_controller(
        name,
        u.params,  # type: ignore[attr-defined]
        dt=u.dt,  # type: ignore[attr-defined]
        command_latency_s=cfg.command_latency_s,
        loop_latency_s=cfg.actuation_latency_s + cfg.sensor_latency_s,
    )


class ResidualCore:
    """Shared by the training wrapper and the deployed agent: one base call per step.

    With ``brake=True`` the combined action goes through the same one-period 0 V
    brake before every reversal (:class:`~baselines.reversal.ReversalBrake`) as
    :class:`~baselines.reversal.BrakeBeforeReversal`, so a learned correction cannot
    make the paper's single-channel encoder miscount.
    """

    def __init__(self, base: Controller, scale: float, *, brake: bool = True) -> None:
        if not 0 < scale <= 2:
            raise ValueError(f"residual_scale must be in (0, 2], got {scale!r}")
        self.base = base
        self.scale = float(scale)
        self.brake = ReversalBrake() if brake else None
        self._starts: np.ndarray | None = None

    def augment(self, obs: np.ndarray, episode_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base action for ``obs`` and the agent's observation (obs + base action)."""
        a_base, _ = self.base.predict(obs, episode_start=episode_start, deterministic=True)
        a_base = np.asarray(a_base, dtype=np.float32)
        self._starts = np.asarray(episode_start, dtype=bool)  # for the brake, in combine
        return np.concatenate([obs, a_base.reshape(*obs.shape[:-1], -1)], axis=-1), a_base

    def combine(self, a_base: np.ndarray, a_agent: np.ndarray) -> np.ndarray:
        """The action sent to the arm."""
        a = np.clip(a_base + self.scale * np.asarray(a_agent, np.float32), -1.0, 1.0)
        a = a.astype(np.float32).reshape(np.shape(a_base))
        if self.brake is not None:
            a = self.brake(a, self._starts)
            self._starts = None
        return a


class ResidualWrapper(gym.Wrapper):
    """Train a correction on top of base controller ``base`` (a registry name)."""

    def __init__(self, env: gym.Env, base: str, scale: float = 0.3) -> None:
        super().__init__(env)
        self.core = ResidualCore(base_for_env(base, env), scale)
        low = np.append(env.observation_space.low, -1.0).astype(np.float32)  # type: ignore[attr-defined]
        high = np.append(env.observation_space.high, 1.0).astype(np.float32)  # type: ignore[attr-defined]
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._a_base = np.zeros(1, np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        aug, self._a_base = self.core.augment(obs, np.array([True]))
        return aug, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        total = self.core.combine(self._a_base, action)
        obs, reward, terminated, truncated, info = self.env.step(total)
        info["base_action"] = self._a_base
        aug, self._a_base = self.core.augment(obs, np.array([False]))
        return aug, reward, terminated, truncated, info
