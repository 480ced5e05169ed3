"""The residual policy: a classic controller's action plus a learned correction.

``action = clip(a_base + scale * a_agent, -1, 1)``. The agent observes the env's
observation with the base controller's action appended (it sees what the base is about
to do). With a zero correction it *is* the base controller, so training starts at the
base controller's performance (the actor's last layer is initialised to zero).

With ``taps > 0`` the agent observes, instead of the raw observation, shift-invariant
features of it, scaled to order one (:meth:`ResidualCore.features`): the encoder
reading, the error, the previous and the base action, and the received reference
``r[k - lag] - r[k]`` at ``taps`` geometrically spaced lags over the env's whole
``ref_history`` (the tap layout of the ridge predictor, :func:`baselines.ridge.geometric_lags`).
A long history (e.g. 600 periods, 6 s) then costs ``taps`` inputs, not 600, and a
motion looks the same wherever in the travel it happens.

With ``correct="prediction"`` the correction is not a voltage but a position: up to
``scale x 10 mm`` added to the reference that the base's innermost tracking controller
sees, after the base's own predictor (for ``ridge_lqi_brake``: LQI tracks the ridge
prediction plus the correction). The base must hold a ridge predictor; the agent then
observes the ridge's own prediction ``x_hat - r`` in place of the base action (it
acts before the base runs), and needs ``taps`` and a ``ref_history`` of at least the
predictor's longest lag.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from baselines.base import Controller, as_batch
from baselines.registry import make_controller
from baselines.reversal import ReversalBrake
from baselines.ridge import RidgePredictiveController, geometric_lags
from telesurg_env.observation import ENCODER, ERROR, HISTORY_START, REFERENCE

__all__ = [
    "CORRECTIONS",
    "FEATURE_SCALE_MM",
    "MAX_TAPS",
    "ReferenceOffset",
    "ResidualCore",
    "ResidualWrapper",
    "base_for_env",
    "history_lags",
]

#: What a residual corrects: the base's voltage, or the position its tracking
#: controller is asked to reach.
CORRECTIONS = ("action", "prediction")

#: Positions in the feature observation are in units of this many mm (order one).
FEATURE_SCALE_MM = 10.0
#: The encoder reading is in units of this many mm (the travel is about +-150 mm).
ENCODER_SCALE_MM = 100.0
#: Most history taps a feature observation may have.
MAX_TAPS = 200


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


def history_lags(ref_history: int, taps: int) -> np.ndarray:
    """The feature observation's lags (periods, 1 .. ``ref_history``, no duplicates)."""
    if isinstance(taps, bool) or not isinstance(taps, int) or not 2 <= taps <= MAX_TAPS:
        raise ValueError(f"residual taps must be an int in [2, {MAX_TAPS}], got {taps!r}")
    if ref_history < 2:
        raise ValueError(f"residual taps need ref_history >= 2, got {ref_history!r}")
    return np.asarray(geometric_lags(float(ref_history), taps, 1.0), dtype=np.int64)


class ReferenceOffset:
    """Controller ``inner`` asked to track its reference plus ``offset_mm``.

    Adds ``offset_mm`` (one value per env, set before each call) to the reference and
    the error entries of the observation ``inner`` sees, as the predictors do with
    their prediction (:class:`~baselines.ridge.RidgePredictiveController`).
    """

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.offset_mm: np.ndarray = np.zeros(1)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """``inner``'s action for the observation with the offset reference."""
        obs, single = as_batch(observation, copy=True)
        off = np.broadcast_to(np.asarray(self.offset_mm, np.float64).reshape(-1), obs.shape[:1])
        obs[:, REFERENCE] += off
        obs[:, ERROR] += off
        return self.inner.predict(obs[0] if single else obs, state, episode_start, deterministic)


def _offset_innermost(base: Controller) -> tuple[Controller, ReferenceOffset]:
    """``base`` with its innermost controller (the end of its ``inner`` chain) behind a
    :class:`ReferenceOffset`; returns the new base and the offset."""
    holder: Any = None
    ctrl: Any = base
    while hasattr(ctrl, "inner"):
        holder, ctrl = ctrl, ctrl.inner
    offset = ReferenceOffset(ctrl)
    if holder is None:
        return offset, offset
    holder.inner = offset
    return base, offset


def _ridge_of(base: Controller) -> RidgePredictiveController | None:
    """The ridge-predictive stage of ``base``'s ``inner`` chain, if any."""
    ctrl: Any = base
    while ctrl is not None:
        if isinstance(ctrl, RidgePredictiveController):
            return ctrl
        ctrl = getattr(ctrl, "inner", None)
    return None


class ResidualCore:
    """Shared by the training wrapper and the deployed agent: one base call per step.

    With ``brake=True`` the combined action goes through the same one-period 0 V
    brake before every reversal (:class:`~baselines.reversal.ReversalBrake`) as
    :class:`~baselines.reversal.BrakeBeforeReversal`, so a learned correction cannot
    make the paper's single-channel encoder miscount.

    Parameters
    ----------
    base : Controller
        The classic controller the correction is added to.
    scale : float
        Correction at full action, as a fraction of the supply, in (0, 2].
    brake : bool
        Brake the combined action before reversals (default True).
    taps : int
        0 (default): the agent observes the env's observation plus the base action.
        2 .. :data:`MAX_TAPS`: it observes :meth:`features` at that many history lags.
    ref_history : int
        The env's ``ref_history`` (needed with ``taps``).
    correct : str
        ``"action"`` (default): ``scale`` is a fraction of the supply added to the base's
        action. ``"prediction"``: ``scale x 10 mm`` added to the reference of the base's
        innermost controller (see the module's doc).
    """

    def __init__(
        self,
        base: Controller,
        scale: float,
        *,
        brake: bool = True,
        taps: int = 0,
        ref_history: int = 0,
        correct: str = "action",
    ) -> None:
        if not 0 < scale <= 2:
            raise ValueError(f"residual_scale must be in (0, 2], got {scale!r}")
        if correct not in CORRECTIONS:
            raise ValueError(f"residual correct must be one of {CORRECTIONS}, got {correct!r}")
        self.lags = history_lags(int(ref_history), taps) if taps != 0 else None
        self.taps = int(taps)
        self.ref_history = int(ref_history)
        self.correct = correct
        self.offset: ReferenceOffset | None = None
        self._ridge_lags = self._ridge_coef = None
        if correct == "prediction":
            ridge = _ridge_of(base)
            if ridge is None or self.lags is None:
                raise ValueError(
                    "residual correct='prediction' needs a base with a ridge predictor "
                    "(ridge_lqi_brake, ridge_pi_ff_brake) and taps >= 2"
                )
            if ridge.predictor.max_lag > self.ref_history:
                raise ValueError(
                    f"residual correct='prediction' needs ref_history >= the ridge "
                    f"predictor's longest lag {ridge.predictor.max_lag}, got {self.ref_history}"
                )
            self._ridge_lags = np.asarray(ridge.predictor.lags, dtype=np.int64)
            self._ridge_coef = np.asarray(ridge.predictor.coef_, dtype=np.float64)
            base, self.offset = _offset_innermost(base)
        self.base = base
        self.scale = float(scale)
        self.brake = ReversalBrake() if brake else None
        self._starts: np.ndarray | None = None
        self._obs: np.ndarray | None = None

    def observation_size(self, env_obs_size: int) -> int:
        """Length of the agent's observation for an env observation of that length."""
        if self.lags is None:
            return env_obs_size + 1
        return 4 + self.lags.size

    def ridge_offset_mm(self, obs: np.ndarray) -> np.ndarray:
        """The base's ridge prediction of ``x - r`` (mm), from the observed history."""
        assert self._ridge_lags is not None and self._ridge_coef is not None
        r = obs[..., REFERENCE : REFERENCE + 1].astype(np.float64)
        hist = obs[..., HISTORY_START + self._ridge_lags - 1].astype(np.float64)
        return (hist - r) @ self._ridge_coef

    def features(self, obs: np.ndarray, a_base: np.ndarray | None) -> np.ndarray:
        """The feature observation: encoder / 100 mm, error / 10 mm, previous action,
        the base action (with ``correct="prediction"``: the ridge's ``x_hat - r`` / 10 mm),
        then ``(r[k - lag] - r[k]) / 10 mm`` for each lag."""
        assert self.lags is not None
        h = self.ref_history
        hist = obs[..., HISTORY_START + self.lags - 1]
        diffs = (hist - obs[..., REFERENCE : REFERENCE + 1]) / FEATURE_SCALE_MM
        fourth = (
            self.ridge_offset_mm(obs) / FEATURE_SCALE_MM
            if a_base is None
            else a_base.reshape(obs.shape[:-1])
        )
        head = np.stack(
            [
                obs[..., ENCODER] / ENCODER_SCALE_MM,
                obs[..., ERROR] / FEATURE_SCALE_MM,
                obs[..., HISTORY_START + h],
                fourth,
            ],
            axis=-1,
        )
        return np.concatenate([head, diffs], axis=-1).astype(np.float32)

    def augment(
        self, obs: np.ndarray, episode_start: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The agent's observation for ``obs``, and the base action (``None`` with
        ``correct="prediction"``: there the base runs in :meth:`combine`, after the
        agent, once per period)."""
        self._starts = np.asarray(episode_start, dtype=bool)  # for the brake, in combine
        if self.offset is not None:
            self._obs = np.asarray(obs, np.float32)
            return self.features(self._obs, None), None
        a_base, _ = self.base.predict(obs, episode_start=episode_start, deterministic=True)
        a_base = np.asarray(a_base, dtype=np.float32)
        if self.lags is not None:
            return self.features(np.asarray(obs, np.float32), a_base), a_base
        return np.concatenate([obs, a_base.reshape(*obs.shape[:-1], -1)], axis=-1), a_base

    def combine(self, a_base: np.ndarray | None, a_agent: np.ndarray) -> np.ndarray:
        """The action sent to the arm (``a_base`` as :meth:`augment` returned it)."""
        if self.offset is not None:
            assert self._obs is not None, "augment() comes before combine()"
            self.offset.offset_mm = (
                self.scale * FEATURE_SCALE_MM * np.asarray(a_agent, np.float64).reshape(-1)
            )
            base_action, _ = self.base.predict(
                self._obs, episode_start=self._starts, deterministic=True
            )
            a = np.clip(np.asarray(base_action, np.float32), -1.0, 1.0).astype(np.float32)
        else:
            assert a_base is not None
            a = np.clip(a_base + self.scale * np.asarray(a_agent, np.float32), -1.0, 1.0)
            a = a.astype(np.float32).reshape(np.shape(a_base))
        if self.brake is not None:
            a = self.brake(a, self._starts)
            self._starts = None
        return a


class ResidualWrapper(gym.Wrapper):
    """Train a correction on top of base controller ``base`` (a registry name);
    ``taps`` as in :class:`ResidualCore` (the env's ``ref_history`` is read from it)."""

    def __init__(
        self,
        env: gym.Env,
        base: str,
        scale: float = 0.3,
        taps: int = 0,
        correct: str = "action",
    ) -> None:
        super().__init__(env)
        ref_history = int(env.unwrapped.config.ref_history)  # type: ignore[attr-defined]
        self.core = ResidualCore(
            base_for_env(base, env), scale, taps=taps, ref_history=ref_history, correct=correct
        )
        if taps:
            n = self.core.observation_size(int(env.observation_space.shape[0]))  # type: ignore[index]
            self.observation_space = spaces.Box(-np.inf, np.inf, (n,), dtype=np.float32)
        else:
            low = np.append(env.observation_space.low, -1.0).astype(np.float32)  # type: ignore[attr-defined]
            high = np.append(env.observation_space.high, 1.0).astype(np.float32)  # type: ignore[attr-defined]
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._a_base: np.ndarray | None = np.zeros(1, np.float32)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        aug, self._a_base = self.core.augment(obs, np.array([True]))
        return aug, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, Any, bool, bool, dict[str, Any]]:
        total = self.core.combine(self._a_base, action)
        obs, reward, terminated, truncated, info = self.env.step(total)
        info["base_action"] = self._a_base if self._a_base is not None else total
        aug, self._a_base = self.core.augment(obs, np.array([False]))
        return aug, reward, terminated, truncated, info
