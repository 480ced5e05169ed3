"""4-DOF env: the whole arm, x / y / z lead screws and the forearm-rotation stepper."""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from telesurg_env.command import command_trace
from telesurg_env.config import AXIS_CONFIG_KEYS, AxisConfig, check_unknown
from telesurg_env.observation import (
    ENCODER,
    ERROR,
    M_PER_MM,
    MM_PER_M,
    POSITION_BOUND_MM,
    REFERENCE,
    ObservationLayout,
)
from telesurg_env.params import AXIS_NAMES, ArmParams, IRCameraParams, StepperParams
from telesurg_env.references import Reference, make_reference
from telesurg_env.rendering import FramePresenter, HumanWindow, draw_bands
from telesurg_env.simulator import AxisSimulator
from telesurg_env.streams import Streams

__all__ = ["THETA_RAD_PER_M", "Arm4DOFEnv", "theta_camera"]

#: The theta reference is a surgeon-like motion (:mod:`telesurg_env.references`) read
#: as 10 rad per metre: 0.04 m RMS -> 0.4 rad (23 deg) RMS, 0.2 m/s -> 115 deg/s.
THETA_RAD_PER_M = 10.0

#: Spacing of the two hand LEDs that give theta (not stated in [1]; a hand's width).
LED_SPACING_M = 0.06

#: Scale of the theta tracking error in the reward (deg).
THETA_ERROR_SCALE_DEG = 10.0

_ARM_KEYS = (
    *(k for k in AXIS_CONFIG_KEYS if k not in ("axis", "params")),
    "arm",
    "theta_reference",
    "missed_step_prob",
)


def theta_camera(camera: IRCameraParams | None) -> IRCameraParams | None:
    """Camera for theta in milliradians: one pixel across the LED spacing."""
    if camera is None:
        return None
    mrad_per_px = 1e3 * math.atan(camera.resolution_m / LED_SPACING_M)
    return IRCameraParams(
        resolution_mm_per_px=mrad_per_px,
        frame_rate_hz=camera.frame_rate_hz,
        noise_px=camera.noise_px,
        dropout_prob=camera.dropout_prob,
        outlier_prob=camera.outlier_prob,
    )


class Arm4DOFEnv(FramePresenter, gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The whole telesurgery arm of Dinger et al. (2012): three lead-screw axes x, y, z
    (each the plant of `TeleSurg/LeadScrew-v0` with its own paper parameters: x pitch
    1.5 mm, deadzone 3 V; y with its faster motor, D = 575.6 N.s/m, deadzone 3.4 V;
    z vertical with gravity, deadzone 5 V) and the forearm rotation theta, an
    open-loop geared stepper (1.5 deg/step, at most 125 steps/s, optional missed
    steps). Each axis follows its own component of the surgeon's motion through its
    own IR camera and the shared links.

    ## Action Space

    `Box(-1, 1, (4,), float32)`: x, y, z armature voltages as fractions of 13.8 V, and
    theta's step rate as a fraction of 125 steps/s (signed). Clipped to [-1, 1].

    ## Observation Space

    `Box(low, high, (4 * (4 + H),), float32)`: the single-axis block of
    `TeleSurg/LeadScrew-v0` (encoder, received reference, their difference, H past
    received references, previous action) for x, y, z in mm, then theta's block in
    degrees, where theta's "encoder" is the commanded step count x 1.5 deg (open loop:
    the arm knows no better).

    ## Rewards

    Sum over x, y, z of the single-axis tracking term, plus `-(e_theta / 10 deg)^2`,
    minus the power penalty on the total electrical power of the three motors.

    ## Starting State

    All carriages at rest at the centre of travel, theta at 0, encoders homed.

    ## Episode End

    Termination when any carriage hits an end stop; truncation by the registered time
    limit (1000 steps).

    ## Arguments

    ```python
    env = gym.make("TeleSurg/Arm4DOF-v0", command_latency_s=0.1, missed_step_prob=0.01)
    ```

    The single-axis keyword arguments (except `axis` and `params`), applied to every
    axis, plus `arm` (an `ArmParams`), `theta_reference` (a reference spec, in metres
    read as 10 rad/m; default surgeon-like) and `missed_step_prob`.

    ## Version History

    * v0: initial release.
    """

    # render_fps: one frame per control period (1 / dt), set per instance in __init__.
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(
        self,
        render_mode: str | None = None,
        arm: ArmParams | None = None,
        theta_reference: Any = "surgeon",
        missed_step_prob: float | None = None,
        **kwargs: Any,
    ) -> None:
        for bad in ("axis", "params"):
            if bad in kwargs:
                raise TypeError(
                    f"TeleSurg/Arm4DOF-v0 has no '{bad}' argument; use arm=ArmParams(...)"
                )
        check_unknown(kwargs, _ARM_KEYS, "TeleSurg/Arm4DOF-v0")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if arm is not None and not isinstance(arm, ArmParams):
            raise TypeError(f"arm must be an ArmParams, got {type(arm).__name__}")
        self.arm = arm if arm is not None else ArmParams()
        if missed_step_prob is not None:
            self.arm = ArmParams(
                self.arm.x,
                self.arm.y,
                self.arm.z,
                StepperParams(
                    self.arm.theta.step_deg,
                    self.arm.theta.step_rate_hz,
                    missed_step_prob,
                    self.arm.theta.travel_deg,
                ),
            )
        self.configs = tuple(
            AxisConfig(axis=name, params=p, **kwargs)
            for name, p in zip(AXIS_NAMES, self.arm.axes, strict=True)
        )
        cfg = self.configs[0]
        self.config = cfg
        self.theta_reference: Reference = make_reference(theta_reference)
        self.render_mode = render_mode
        self.dt = cfg.dt
        # One frame per period: a video of 2 s of simulation lasts 2 s.
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / cfg.dt}
        self.sims = tuple(
            AxisSimulator(
                c.axis_params,
                dt=c.dt,
                effects=c.effects,
                encoder=c.encoder,
                actuation=c.actuation_link,
                sensor=c.sensor_link,
                substep_s=c.substep_s,
                auto_home=c.auto_home,
            )
            for c in self.configs
        )
        self._cameras = tuple(c.camera for c in self.configs)
        self._theta_camera = theta_camera(self._cameras[0])
        self._hist = cfg.ref_history
        self.layout = ObservationLayout(self._hist)
        low1, high1 = self.layout.bounds()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.observation_space = spaces.Box(np.tile(low1, 4), np.tile(high1, 4), dtype=np.float32)
        self._inv_err2 = 1.0 / cfg.error_scale_m**2
        self._power_w = cfg.power_penalty / cfg.power_scale_w
        self._use_surgeon = cfg.reward_target == "surgeon"
        st = self.arm.theta
        self._steps_per_period = st.step_rate_hz * self.dt
        self._step_rad = math.radians(st.step_deg)
        self._theta_lim = math.radians(st.travel_deg)
        self._window: HumanWindow | None = None
        self._horizon = 0
        self._k = 0

    # ------------------------------------------------------------------ reset
    def _draw(self, n: int) -> None:
        traces = []
        for i in range(4):
            rngs = self._streams[i].fresh()
            if i < 3:
                tr = command_trace(
                    self.configs[i].reference,
                    n_steps=n,
                    dt=self.dt,
                    camera=self._cameras[i],
                    link=self.config.command_link,
                    rngs=rngs,
                )
                if self._horizon:
                    self.sims[i].extend(n, rngs)
                else:
                    self.sims[i].reset(n, rngs, 0.0)
            else:
                tr = command_trace(
                    _Scaled(self.theta_reference, THETA_RAD_PER_M),
                    n_steps=n,
                    dt=self.dt,
                    camera=self._theta_camera,
                    link=self.config.command_link,
                    rngs=rngs,
                )
            traces.append(tr)
        self._surgeon = np.stack([t.surgeon_m for t in traces])
        rec = np.stack([t.received_m for t in traces])
        # Bounded like the observation space (x, y, z in mm; theta in degrees).
        rec[:3] = np.clip(rec[:3], -POSITION_BOUND_MM * M_PER_MM, POSITION_BOUND_MM * M_PER_MM)
        rec[3] = np.clip(rec[3], -np.radians(POSITION_BOUND_MM), np.radians(POSITION_BOUND_MM))
        self._received = np.concatenate([np.repeat(rec[:, :1], self._hist, axis=1), rec], axis=1)
        self._horizon = n

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if options:
            raise ValueError(f"Arm4DOFEnv.reset takes no options, got {options!r}")
        super().reset(seed=seed)
        self._streams = [Streams(g) for g in self.np_random.spawn(4)]
        self._stepper_rng = self.np_random.spawn(1)[0]
        self._horizon = 0
        self._draw(max(1, int(round(self.config.episode_s / self.dt))))
        self._k = 0
        self._last_action = np.zeros(4)
        self._theta = 0.0
        self._theta_cmd = 0.0
        self._phase = 0.0
        if self.render_mode == "human":
            self.render()
        return self._obs(), {"true_position_m": self._positions(), "theta_rad": 0.0, "time_s": 0.0}

    def _positions(self) -> np.ndarray:
        return np.array([s.x for s in self.sims])

    def _obs(self) -> np.ndarray:
        """Four blocks of :mod:`telesurg_env.observation`: x, y, z in mm, theta in degrees."""
        j = self._k + self._hist
        h = self._hist
        lay = self.layout
        obs = np.empty((4, lay.size), dtype=np.float32)
        for i in range(4):
            if i < 3:
                enc = self.sims[i].encoder_reading() * MM_PER_M
                rec = self._received[i] * MM_PER_M
            else:
                enc = math.degrees(self._theta_cmd)
                rec = np.degrees(self._received[i])
            enc = min(max(enc, -POSITION_BOUND_MM), POSITION_BOUND_MM)
            ref = rec[j]
            obs[i, ENCODER] = enc
            obs[i, REFERENCE] = ref
            obs[i, ERROR] = ref - enc
            obs[i, lay.history] = rec[j - h : j][::-1]
            obs[i, lay.previous_action] = self._last_action[i]
        return obs.reshape(-1)

    # ------------------------------------------------------------------- step
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(
                f"action must have shape (4,) (x, y, z, theta in [-1, 1]), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite (in [-1, 1]), got {action!r}")
        if self._horizon == 0:
            raise RuntimeError("call reset() before step()")
        if self._k >= self._horizon:
            self._draw(2 * self._horizon)
        a = np.clip(a, -1.0, 1.0)
        out = [sim.advance(float(a[i]) * sim.params[0].supply_v) for i, sim in enumerate(self.sims)]
        # Theta: open-loop stepper; the accumulator issues whole steps at the commanded rate.
        st = self.arm.theta
        self._phase += float(a[3]) * self._steps_per_period
        n_steps = math.trunc(self._phase)
        self._phase -= n_steps
        if n_steps:
            taken = n_steps
            if st.missed_step_prob > 0:
                missed = self._stepper_rng.random(abs(n_steps)) < st.missed_step_prob
                taken = int(np.sign(n_steps)) * int(np.sum(~missed))
            lim = self._theta_lim
            self._theta_cmd = min(max(self._theta_cmd + n_steps * self._step_rad, -lim), lim)
            self._theta = min(max(self._theta + taken * self._step_rad, -lim), lim)
        self._k = k = self._k + 1
        self._last_action = a
        x = np.array([o.x for o in out])
        surgeon = self._surgeon[:3, k]
        received = self._received[:3, k + self._hist]
        err = surgeon - x
        e = err if self._use_surgeon else received - x
        e_el = np.array([o.electrical_j for o in out])
        power = e_el / self.dt
        theta_err_deg = math.degrees(self._surgeon[3, k] - self._theta)
        reward = (
            -float(np.sum(e * e)) * self._inv_err2
            - (theta_err_deg / THETA_ERROR_SCALE_DEG) ** 2
            - self._power_w * max(float(np.sum(power)), 0.0)
        )
        info = {
            "true_position_m": x,
            "true_velocity_m_s": np.array([o.v for o in out]),
            "true_error_m": err,
            "received_error_m": received - x,
            "surgeon_position_m": surgeon,
            "received_reference_m": received,
            "voltage_v": a[:3] * np.array([s.params[0].supply_v for s in self.sims]),
            "current_a": np.array([o.current_a for o in out]),
            "power_w": power,
            "peak_power_w": np.array([o.peak_power_w for o in out]),
            "arm_power_w": float(np.sum(power)),
            "energy_j": e_el,
            "copper_loss_j": np.array([o.copper_j for o in out]),
            "friction_loss_j": np.array([o.friction_j for o in out]),
            "theta_rad": self._theta,
            "theta_commanded_rad": self._theta_cmd,
            "theta_error_rad": self._surgeon[3, k] - self._theta,
            "time_s": k * self.dt,
        }
        hit = any(bool(o.hit_stop) for o in out)
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, hit, False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to gym.make")
            return None
        k = self._k
        bands = []
        for i, sim in enumerate(self.sims):
            p = sim.params[0]
            bands.append(
                {
                    "lo": p.travel_min_m,
                    "hi": p.travel_max_m,
                    "home": p.home_switch_m,
                    "position": sim.x,
                    "surgeon": self._surgeon[i, k] if self._horizon else 0.0,
                    "received": self._received[i, k + self._hist] if self._horizon else 0.0,
                    "encoder": sim.encoder_reading() if self._horizon else 0.0,
                    "name": AXIS_NAMES[i],
                }
            )
        lim = self._theta_lim
        bands.append(
            {
                "lo": -lim,
                "hi": lim,
                "home": 0.0,
                "position": self._theta if self._horizon else 0.0,
                "surgeon": self._surgeon[3, k] if self._horizon else 0.0,
                "received": self._received[3, k + self._hist] if self._horizon else 0.0,
                "encoder": self._theta_cmd if self._horizon else 0.0,
                "name": "theta",
            }
        )
        return self._present(draw_bands(bands))


class _Scaled(Reference):
    """A reference multiplied by a constant (theta: metres read as radians x 10)."""

    kind = "scaled"

    def __init__(self, base: Reference, factor: float) -> None:
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "factor", factor)

    def realize(self, rng: np.random.Generator) -> Any:
        f = self.base.realize(rng)
        factor = self.factor
        return lambda t: factor * f(t)
