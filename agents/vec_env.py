"""Stable-Baselines3 on the batched env: a :class:`~stable_baselines3.common.vec_env.VecEnv`
over :class:`~telesurg_env.envs.vector.LeadScrewVectorEnv`.

SB3 trains on ``VecEnv`` objects; its ``DummyVecEnv`` steps N single envs one by one in
Python. :class:`TeleSurgVecEnv` hands SB3 the batched env instead (all copies in one
compiled call), with SB3's semantics: a copy whose episode ends is reset in the same
step, its last observation in ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` set when the time limit (not an end stop) ended it;
``reset()`` returns the observations only, the reset infos in ``reset_infos``; seeds
set by :meth:`seed` apply at the next ``reset()``.

Examples
--------
>>> from stable_baselines3 import PPO
>>> from agents.vec_env import TeleSurgVecEnv
>>> venv = TeleSurgVecEnv(8, max_episode_steps=200, reference="sine")
>>> model = PPO("MlpPolicy", venv, n_steps=64, verbose=0)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from telesurg_env.envs.vector import INFO_KEYS, LeadScrewVectorEnv

__all__ = ["TeleSurgVecEnv"]


class TeleSurgVecEnv(VecEnv):
    """SB3's ``VecEnv`` interface to N copies of ``TeleSurg/LeadScrew-v0`` stepped together.

    Parameters
    ----------
    num_envs : int
        Number of copies (>= 1).
    max_episode_steps : int
        Truncation horizon (default the registered 1000).
    info_keys : sequence of str, optional
        The batched env's ``info`` entries copied into each copy's info dict (default
        all of them; fewer make each step cheaper for large ``num_envs``).
    **env_kwargs
        The single env's keyword arguments (:class:`~telesurg_env.envs.lead_screw.LeadScrewEnv`).

    Attributes
    ----------
    venv : LeadScrewVectorEnv
        The batched env, in Gymnasium's same-step autoreset mode.
    """

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: int = 1000,
        info_keys: Sequence[str] | None = None,
        **env_kwargs: Any,
    ) -> None:
        keys = INFO_KEYS if info_keys is None else tuple(info_keys)
        unknown = sorted(set(keys) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"info_keys must be among {list(INFO_KEYS)}, got unknown {unknown}")
        self.venv = LeadScrewVectorEnv(
            num_envs,
            max_episode_steps=max_episode_steps,
            autoreset_mode=AutoresetMode.SAME_STEP,
            **env_kwargs,
        )
        self.render_mode = None
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self.info_keys = keys
        self._actions: np.ndarray | None = None
        self._started = False

    # ------------------------------------------------------------------ infos
    def _infos(self, info: dict[str, Any]) -> list[dict[str, Any]]:
        """One dict per copy, from the batched env's arrays."""
        keys = self.info_keys
        if not keys:
            return [{} for _ in range(self.num_envs)]
        columns = [info[k].tolist() for k in keys]
        return [dict(zip(keys, row, strict=True)) for row in zip(*columns, strict=True)]

    # ------------------------------------------------------------- the VecEnv
    def reset(self) -> np.ndarray:
        """Reset every copy (with the seeds given to :meth:`seed`, if any)."""
        seeds = self._seeds
        seed = None if all(s is None for s in seeds) else list(seeds)
        obs, info = self.venv.reset(seed=seed)
        self.reset_infos = self._infos(info)
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait` (the step itself is synchronous)."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy; ended copies restart at once (SB3's autoreset)."""
        if self._actions is None:
            raise RuntimeError("call step_async() before step_wait()")
        if not self._started:
            raise RuntimeError("call reset() before stepping")
        if self._actions.size != self.num_envs:
            shape = self._actions.shape
            self._actions = None
            raise ValueError(
                f"actions must hold one action per copy, shape ({self.num_envs}, 1) or "
                f"({self.num_envs},), got shape {shape}"
            )
        actions = self._actions.reshape(self.num_envs, -1)
        self._actions = None
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        dones = terminated | truncated
        infos = self._infos(info)
        if dones.any():
            final_info = info["final_info"]
            for b in np.flatnonzero(dones):
                i = int(b)
                infos[i] = {k: final_info[k][i].item() for k in self.info_keys}
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                self.reset_infos[i] = {k: info[k][i].item() for k in self.info_keys}
        return obs, rewards.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next :meth:`reset`: copy ``i`` gets ``seed + i`` (SB3's rule)."""
        return super().seed(seed)

    def close(self) -> None:
        """Close the batched env."""
        self.venv.close()

    # --------------------------------------------------- attributes and methods
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The batched env's attribute (shared by all copies), once per index."""
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the batched env: the copies share their attributes, so
        only for all of them at once."""
        if sorted(self._indices(indices)) != list(range(self.num_envs)):
            raise ValueError(
                "set_attr: the copies share the batched env's attributes; indices must be "
                "None (all copies)"
            )
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call a method of the batched env once; its result is returned per index."""
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """The copies are not Gymnasium envs and carry no wrappers."""
        return [False for _ in self._indices(indices)]
