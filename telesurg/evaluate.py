"""One evaluation loop for every controller (classic or learned) on the TeleSurg envs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import telesurg_env  # noqa: F401  (registers the envs)
from baselines.base import Controller

__all__ = ["Trajectory", "rollout"]

_INFO_KEYS = (
    "true_position_m",
    "true_velocity_m_s",
    "surgeon_position_m",
    "received_reference_m",
    "voltage_v",
    "current_a",
    "power_w",
    "peak_power_w",
    "energy_j",
    "copper_loss_j",
)


@dataclass(frozen=True)
class Trajectory:
    """A single-axis rollout, one entry per control period (at its end)."""

    t_s: np.ndarray
    encoder_m: np.ndarray
    data: dict[str, np.ndarray]
    dt: float
    terminated: bool

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]


def rollout(
    controller: Controller,
    *,
    seed: int,
    duration_s: float,
    env_id: str = "TeleSurg/LeadScrew-v0",
    env: gym.Env | None = None,
    **env_kwargs: Any,
) -> Trajectory:
    """Run ``controller`` for ``duration_s`` on a fresh env (or ``env``), seeded ``seed``.

    The controller sees only observations (``predict`` with ``episode_start`` on the
    first step); the trajectory records the env's ``info`` (true state, electrical
    figures) for scoring.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    own = env is None
    if env is None:
        dt = float(env_kwargs.get("dt", 0.01))
        n = int(round(duration_s / dt))
        env = gym.make(env_id, max_episode_steps=n, **env_kwargs)
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    n = int(round(duration_s / dt))
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list[float]] = {k: [] for k in _INFO_KEYS}
    enc: list[float] = []
    t: list[float] = []
    start = np.array([True])
    terminated = False
    for _ in range(n):
        action, _ = controller.predict(obs, episode_start=start, deterministic=True)
        start = np.array([False])
        obs, _, terminated, truncated, info = env.step(action)
        for k in _INFO_KEYS:
            rows[k].append(info[k])
        enc.append(float(obs[0]) * 1e-3)
        t.append(info["time_s"])
        if terminated or truncated:
            break
    if own:
        env.close()
    data = {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}
    return Trajectory(np.asarray(t), np.asarray(enc), data, dt, bool(terminated))
