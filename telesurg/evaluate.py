"""One evaluation loop for every controller (classic or learned) on the TeleSurg envs.

An episode that ends at an end stop (the env's only termination) is shorter than the
intended duration. :meth:`Trajectory.held_error_m` scores it over the *full* intended
duration with the error held at its last value from the stop on (the carriage stays
jammed at the stop while the surgeon's hand goes on): a controller cannot lower its
score by crashing early. :attr:`Trajectory.hit_end_stop` flags such episodes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

import telesurg_env  # noqa: F401  (registers the envs)
from baselines.base import Controller
from telesurg_env.observation import ENCODER, M_PER_MM

__all__ = ["Trajectory", "episode_steps", "make_episode_env", "rollout"]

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
    """A single-axis rollout, one entry per control period (at its end).

    ``n_planned`` is the number of periods the rollout was asked for; it is larger
    than ``len(t_s)`` only when the episode terminated (end stop).
    """

    t_s: np.ndarray
    encoder_m: np.ndarray
    data: dict[str, np.ndarray]
    dt: float
    terminated: bool
    n_planned: int | None = None

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    @property
    def hit_end_stop(self) -> bool:
        """Whether the episode ended at an end stop before the intended duration."""
        return self.terminated

    def held_error_m(self, target: str = "surgeon_position_m") -> np.ndarray:
        """``target - true position`` over the intended duration (m).

        After an end stop the error is held at its last value up to ``n_planned``
        periods, so a crashed episode is scored as long as a complete one.
        """
        e = self.data[target] - self.data["true_position_m"]
        n = len(e) if self.n_planned is None else max(len(e), int(self.n_planned))
        if len(e) == 0 or n == len(e):
            return e
        return np.concatenate([e, np.full(n - len(e), e[-1])])


def episode_steps(duration_s: float, dt: float) -> int:
    """Control periods in ``duration_s`` at period ``dt`` (rounded to the nearest)."""
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    return max(1, int(round(duration_s / dt)))


def make_episode_env(
    env_id: str = "TeleSurg/LeadScrew-v0", *, duration_s: float, **env_kwargs: Any
) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` with a time limit of ``duration_s``.

    The limit is counted in the env's own control periods (``env.unwrapped.dt``, which
    ``env_kwargs`` may set), never in an assumed 10 ms.
    """
    env = gym.make(env_id, **env_kwargs)
    n = episode_steps(duration_s, float(env.unwrapped.dt))  # type: ignore[attr-defined]
    if env.spec is not None and env.spec.max_episode_steps == n:
        return env
    env.close()
    return gym.make(env_id, max_episode_steps=n, **env_kwargs)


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
    first step, and its own ``state`` handed back each step, as SB3's recurrent
    policies need); the trajectory records the env's ``info`` (true state, electrical
    figures) for scoring. An end stop ends the rollout early (``terminated``).
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    own = env is None
    if env is None:
        env = make_episode_env(env_id, duration_s=duration_s, **env_kwargs)
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    n = episode_steps(duration_s, dt)
    obs, _ = env.reset(seed=seed)
    rows: dict[str, list[float]] = {k: [] for k in _INFO_KEYS}
    enc: list[float] = []
    t: list[float] = []
    start = np.array([True])
    state: Any = None
    terminated = False
    for _ in range(n):
        action, state = controller.predict(
            obs, state=state, episode_start=start, deterministic=True
        )
        start = np.array([False])
        obs, _, terminated, truncated, info = env.step(action)
        for k in _INFO_KEYS:
            rows[k].append(info[k])
        enc.append(float(obs[ENCODER]) * M_PER_MM)
        t.append(info["time_s"])
        if terminated or truncated:
            break
    if own:
        env.close()
    data = {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}
    return Trajectory(np.asarray(t), np.asarray(enc), data, dt, bool(terminated), n)
