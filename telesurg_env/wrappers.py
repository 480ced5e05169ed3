"""Gymnasium wrappers of the TeleSurg envs.

* :class:`RandomPlant`: domain randomisation. Every episode simulates another plant,
  drawn from the env's own ``np_random``: mismatches of the viscous friction D, the
  carriage mass and the deadzone threshold, and (with some probability) one effect of
  the identification library with its parameters drawn by the effect's own sampler.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from telesurg_env.effects import EFFECTS, Effect

__all__ = ["PLANT_MISMATCH", "RANDOM_PLANT_EFFECTS", "RandomPlant"]

#: Relative mismatch range of D, mass and deadzone (the identification generator's
#: ±30 %, :attr:`telesurg.ident.generator.Nuisances.MISMATCH`).
PLANT_MISMATCH = 0.3
#: The effects an episode may draw: the identification library, but the encoder's
#: direction error (the env's encoder mode already decides the direction handling).
RANDOM_PLANT_EFFECTS: tuple[str, ...] = tuple(n for n in EFFECTS if n != "encoder_direction_error")


class RandomPlant(gym.Wrapper):
    """Draw a new plant at every ``reset``, from the wrapped env's ``np_random``.

    At ``reset(seed=s)`` the wrapped env is reset with ``s`` (which seeds its
    ``np_random``); the plant is then drawn from that generator, installed with
    :meth:`~telesurg_env.envs.lead_screw.LeadScrewEnv.set_plant`, and the env reset
    again without a seed (its generator continues), so the episode is a function of
    ``s`` alone. Without a seed the generator simply continues: every episode of a
    training run sees another plant.

    What is drawn, per episode: ``d``, ``m``, ``z`` uniform in
    ``[-mismatch, mismatch]`` and the plant's D, mass and deadzone scaled by ``1 + d``,
    ``1 + m``, ``1 + z``; then with probability ``effect_prob`` one effect of
    ``effects`` (uniformly), its parameters by its plug-in's ``sample`` with the
    motion's centre range ``center_range_m``. The env's ``params`` stay nominal (what
    a controller is designed on); ``info["plant"]`` and :attr:`plant_` say what was
    drawn.

    Parameters
    ----------
    env : gymnasium.Env
        A ``TeleSurg/LeadScrew-v0`` env (its ``unwrapped`` has ``set_plant``).
    mismatch : float
        Relative mismatch bound, in [0, 0.9] (default :data:`PLANT_MISMATCH`).
    effect_prob : float
        Probability of one library effect per episode, in [0, 1] (default 0.75).
    effects : sequence of str
        Effect names (default :data:`RANDOM_PLANT_EFFECTS`).
    center_range_m : (float, float)
        Where the surgeon's motion lies, for effects at a place on the travel
        (default ±50 mm).

    Examples
    --------
    >>> import gymnasium as gym, telesurg_env
    >>> env = RandomPlant(gym.make("TeleSurg/LeadScrew-v0"))
    >>> _, info = env.reset(seed=1)
    >>> sorted(info["plant"])
    ['deadzone_mismatch', 'effect', 'effect_params', 'mass_mismatch', 'viscous_mismatch']
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        mismatch: float = PLANT_MISMATCH,
        effect_prob: float = 0.75,
        effects: Sequence[str] = RANDOM_PLANT_EFFECTS,
        center_range_m: tuple[float, float] = (-0.05, 0.05),
    ) -> None:
        super().__init__(env)
        if not callable(getattr(env.unwrapped, "set_plant", None)):
            raise TypeError(
                f"env must be a TeleSurg/LeadScrew-v0 env (with set_plant), got "
                f"{type(env.unwrapped).__name__}"
            )
        if isinstance(mismatch, bool) or not 0 <= mismatch <= 0.9:
            raise ValueError(f"mismatch must be in [0, 0.9], got {mismatch!r}")
        if isinstance(effect_prob, bool) or not 0 <= effect_prob <= 1:
            raise ValueError(f"effect_prob must be in [0, 1], got {effect_prob!r}")
        unknown = [e for e in effects if e not in EFFECTS]
        if unknown:
            raise ValueError(f"effects must be among {sorted(EFFECTS)}, got {unknown}")
        lo, hi = center_range_m
        if not lo < hi:
            raise ValueError(f"center_range_m must be (low, high) with low < high, got {lo, hi}")
        self.mismatch = float(mismatch)
        self.effect_prob = float(effect_prob)
        self.effects = tuple(effects)
        self.center_range_m = (float(lo), float(hi))
        self.plant_: dict[str, Any] = {}

    def draw(self, rng: np.random.Generator) -> tuple[Any, list[Effect], dict[str, Any]]:
        """A plant from ``rng``: (params, effects, summary)."""
        base = self.env.unwrapped.params
        d, m, z = (float(rng.uniform(-self.mismatch, self.mismatch)) for _ in range(3))
        params = base.with_(
            viscous_friction_n_s_m=base.viscous_friction_n_s_m * (1 + d),
            carriage_mass_kg=base.carriage_mass_kg * (1 + m),
            deadzone_v=base.deadzone_v * (1 + z),
        )
        effects: list[Effect] = []
        if self.effects and rng.random() < self.effect_prob:
            name = self.effects[int(rng.integers(len(self.effects)))]
            effects.append(EFFECTS[name].sample(rng, self.center_range_m))
        summary = {
            "viscous_mismatch": d,
            "mass_mismatch": m,
            "deadzone_mismatch": z,
            "effect": effects[0].name if effects else None,
            "effect_params": effects[0].params if effects else {},
        }
        return params, effects, summary

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset with a newly drawn plant (see the class docstring)."""
        u = self.env.unwrapped
        if seed is not None or not hasattr(u, "_np_random") or u._np_random is None:
            self.env.reset(seed=seed, options=options)
        params, effects, summary = self.draw(u.np_random)
        base_effects = list(u.config.effects)
        u.set_plant(params, [*base_effects, *effects])
        self.plant_ = summary
        obs, info = self.env.reset(options=options)
        info["plant"] = summary
        return obs, info
