"""Validation of the envs' ``gym.make`` keyword arguments, before any state exists.

Every env builds one :class:`AxisConfig` from its keyword arguments; each argument is
checked here, with an error that names it and its allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from telesurg_env.channels import LinkParams, check_latency
from telesurg_env.effects import Effect, make_effect
from telesurg_env.params import AXIS_NAMES, AxisParams, IRCameraParams, paper_axis
from telesurg_env.references import make_reference
from telesurg_env.sensors import ENCODER_MODES

__all__ = ["AxisConfig", "check_unknown", "make_camera"]

REWARD_TARGETS = ("surgeon", "received")


def check_unknown(kwargs: dict[str, Any], allowed: Sequence[str], owner: str) -> None:
    """Raise ``TypeError`` naming unknown keyword arguments and listing the allowed."""
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise TypeError(
            f"{owner} got unknown keyword argument(s) {unknown}; allowed: {sorted(allowed)}"
        )


def _number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(
            f"{name} must be a number in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}"
        )
    ok = math.isfinite(value) and (lo < value if lo_open else lo <= value) and value <= hi
    if not ok:
        raise ValueError(f"{name} must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    return float(value)


def _prob(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a probability in [0, 1), got {value!r}")
    if not 0 <= value < 1:
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return float(value)


def make_camera(
    spec: str | IRCameraParams | dict[str, Any] | None, axis: str, noise: bool
) -> IRCameraParams | None:
    """The IR camera of ``axis``: ``"paper"``, ``"ideal"`` (no camera: the true motion
    sampled at the control instants), an :class:`IRCameraParams` or a dict of its
    fields. ``noise=False`` turns off Gaussian noise, dropouts and outliers (pixel
    quantisation and frame rate stay)."""
    if spec is None or spec == "ideal":
        return None
    if spec == "paper":
        cam = IRCameraParams.for_axis(axis)
    elif isinstance(spec, IRCameraParams):
        cam = spec
    elif isinstance(spec, dict):
        allowed = [f.name for f in fields(IRCameraParams)]
        check_unknown(spec, allowed, "ir_camera")
        base = IRCameraParams.for_axis(axis)
        cam = IRCameraParams(**{**{f: getattr(base, f) for f in allowed}, **spec})
    else:
        raise ValueError(
            f"ir_camera must be 'paper', 'ideal', an IRCameraParams or a dict, got {spec!r}"
        )
    if not noise:
        cam = IRCameraParams(
            resolution_mm_per_px=cam.resolution_mm_per_px,
            width_px=cam.width_px,
            height_px=cam.height_px,
            frame_rate_hz=cam.frame_rate_hz,
            noise_px=0.0,
            dropout_prob=0.0,
            outlier_prob=0.0,
        )
    return cam


#: The longest reference history an observation may carry: 600 periods (6 s at the
#: default dt), the window of the ridge predictor (baselines.ridge), so a learned
#: policy can see as much of the past as the strongest linear predictor uses.
MAX_REF_HISTORY = 600


@dataclass(frozen=True)
class AxisConfig:
    """Validated settings shared by the single-axis, batched and 4-DOF envs.

    See :class:`telesurg_env.envs.lead_screw.LeadScrewEnv` for the meaning of each.
    """

    axis: str = "z"
    params: AxisParams | None = None
    dt: float = 0.01
    reference: Any = "surgeon"
    command_latency_s: float = 0.0
    command_jitter_s: float = 0.0
    command_loss_prob: float = 0.0
    actuation_latency_s: float = 0.0
    sensor_latency_s: float = 0.0
    loop_jitter_s: float = 0.0
    loop_loss_prob: float = 0.0
    ir_camera: Any = "paper"
    ir_noise: bool = True
    encoder: str = "single_channel"
    effects: Sequence[Any] = ()
    auto_home: bool = False
    reward_target: str = "surgeon"
    error_scale_m: float = 0.01
    power_penalty: float = 0.01
    power_scale_w: float = 100.0
    ref_history: int = 4
    episode_s: float = 10.0
    substep_s: float = 2.5e-4

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.axis not in AXIS_NAMES:
            raise ValueError(f"axis must be one of {AXIS_NAMES}, got {self.axis!r}")
        if self.params is not None and not isinstance(self.params, AxisParams):
            raise TypeError(
                f"params must be an AxisParams or None, got {type(self.params).__name__}"
            )
        set_(self, "dt", _number("dt", self.dt, 0.0, 1.0, lo_open=True))
        p = self.axis_params
        ref = make_reference(self.reference).for_travel(p.travel_min_m, p.travel_max_m)
        set_(self, "reference", ref)
        for name in (
            "command_latency_s",
            "command_jitter_s",
            "actuation_latency_s",
            "sensor_latency_s",
            "loop_jitter_s",
        ):
            set_(self, name, check_latency(name, getattr(self, name)))
        for name in ("command_loss_prob", "loop_loss_prob"):
            set_(self, name, _prob(name, getattr(self, name)))
        if not isinstance(self.ir_noise, (bool, int)):
            raise TypeError(f"ir_noise must be a bool, got {self.ir_noise!r}")
        make_camera(self.ir_camera, self.axis, bool(self.ir_noise))
        if self.encoder not in ENCODER_MODES:
            raise ValueError(f"encoder must be one of {ENCODER_MODES}, got {self.encoder!r}")
        if isinstance(self.effects, (str, dict, Effect)):
            raise TypeError("effects must be a list of effects (names, dicts or Effect objects)")
        set_(self, "effects", tuple(make_effect(e) for e in self.effects))
        if self.reward_target not in REWARD_TARGETS:
            raise ValueError(
                f"reward_target must be one of {REWARD_TARGETS}, got {self.reward_target!r}"
            )
        set_(
            self, "error_scale_m", _number("error_scale_m", self.error_scale_m, 0, 10, lo_open=True)
        )
        set_(self, "power_penalty", _number("power_penalty", self.power_penalty, 0, 1e3))
        set_(
            self,
            "power_scale_w",
            _number("power_scale_w", self.power_scale_w, 0, 1e5, lo_open=True),
        )
        hi = MAX_REF_HISTORY
        if isinstance(self.ref_history, bool) or not isinstance(self.ref_history, int):
            raise TypeError(f"ref_history must be an int in [0, {hi}], got {self.ref_history!r}")
        if not 0 <= self.ref_history <= hi:
            raise ValueError(f"ref_history must be in [0, {hi}], got {self.ref_history!r}")
        set_(self, "episode_s", _number("episode_s", self.episode_s, 0, 1e5, lo_open=True))
        set_(self, "substep_s", _number("substep_s", self.substep_s, 0, 1e-2, lo_open=True))

    @property
    def axis_params(self) -> AxisParams:
        """The plant parameters: ``params`` if given, else the paper's for ``axis``."""
        return self.params if self.params is not None else paper_axis(self.axis)

    @property
    def camera(self) -> IRCameraParams | None:
        """The IR camera, or None for ideal sensing."""
        return make_camera(self.ir_camera, self.axis, bool(self.ir_noise))

    @property
    def command_link(self) -> LinkParams:
        """Surgeon -> arm link."""
        return LinkParams(self.command_latency_s, self.command_jitter_s, self.command_loss_prob)

    @property
    def actuation_link(self) -> LinkParams:
        """Controller -> armature link."""
        return LinkParams(self.actuation_latency_s, self.loop_jitter_s, self.loop_loss_prob)

    @property
    def sensor_link(self) -> LinkParams:
        """Encoder -> controller link."""
        return LinkParams(self.sensor_latency_s, self.loop_jitter_s, self.loop_loss_prob)


AXIS_CONFIG_KEYS: tuple[str, ...] = tuple(f.name for f in fields(AxisConfig))
