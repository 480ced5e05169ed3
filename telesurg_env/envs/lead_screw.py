"""Single-axis env: one lead-screw axis of the paper's telesurgery arm."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from telesurg_env.command import command_trace
from telesurg_env.config import AXIS_CONFIG_KEYS, AxisConfig, check_unknown
from telesurg_env.effects import make_effect
from telesurg_env.observation import (
    ENCODER,
    ERROR,
    M_PER_MM,
    MM_PER_M,
    POSITION_BOUND_MM,
    REFERENCE,
    ObservationLayout,
    observation_bounds,
)
from telesurg_env.params import AxisParams
from telesurg_env.references import make_reference
from telesurg_env.rendering import FramePresenter, HumanWindow, draw_bands
from telesurg_env.simulator import AxisSimulator
from telesurg_env.streams import Streams

# observation_bounds and POSITION_BOUND_MM are re-exported for older imports.
__all__ = ["POSITION_BOUND_MM", "LeadScrewEnv", "observation_bounds"]

_RESET_OPTIONS = ("reference",)


class LeadScrewEnv(FramePresenter, gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    One lead-screw axis of the low-cost telesurgery arm of Dinger, Dickens and
    Pantanowitz, "Robotic Arm for Remote Surgery" (2012): a brushed DC motor turns an
    8 mm steel lead screw that moves a carriage, which must follow the surgeon's
    forearm as tracked by a Wii-remote IR camera and sent over a network. The plant is
    the paper's model ``K2 xdd + K1 xd + K3 g = V_m`` with ``K1, K2, K3`` computed from
    its physical constants (:mod:`telesurg_env.params`), its static-friction deadzone
    on the armature voltage, end stops, and its single-channel optical encoder (or a
    quadrature one). Integration is exact for a voltage held over each control period
    (zero-order hold); optional friction / current-limit effects use substeps.

    The agent is the arm's controller: each period it reads the encoder and the
    reference received from the surgeon's side, and sets the armature voltage.

    ## Action Space

    `Box(-1.0, 1.0, (1,), float32)`: the armature voltage as a fraction of the 13.8 V
    supply. Values outside [-1, 1] are clipped; NaN or infinite values raise
    `ValueError`.

    | Num | Action            | Min | Max | Unit            |
    |-----|-------------------|-----|-----|-----------------|
    | 0   | armature voltage  | -1  | 1   | x 13.8 V        |

    ## Observation Space

    `Box(low, high, (4 + ref_history,), float32)`, what the arm's side really knows:

    | Num         | Observation                                       | Min   | Max  | Unit |
    |-------------|---------------------------------------------------|-------|------|------|
    | 0           | encoder reading (after the sensor link)           | -1000 | 1000 | mm   |
    | 1           | reference as received now                         | -1000 | 1000 | mm   |
    | 2           | received reference - encoder reading              | -2000 | 2000 | mm   |
    | 3 .. 2+H    | received reference 1 .. H control periods ago     | -1000 | 1000 | mm   |
    | 3+H         | previous action                                   | -1    | 1    | 1    |

    (H = `ref_history`, 0 to 600, default 4.) Positions are from the centre of travel.

    ## Rewards

    `r = -(e / error_scale_m)^2 - power_penalty * max(P, 0) / power_scale_w`, where
    `e` is the tracking error at the end of the step (the surgeon's true position minus
    the carriage's true position with `reward_target="surgeon"`, so latency counts;
    the received reference minus the carriage with `"received"`), and `P` the mean
    electrical power `V_m I` over the step. Defaults: 10 mm, 0.01, 100 W.

    ## Starting State

    The carriage at rest at the centre of travel (0 m), the encoder homed there; the
    reference starts at 0. The reference's random parts, the IR camera's noise, and the
    links' jitter and loss are drawn from the env's `np_random`.

    ## Episode End

    * Termination: the carriage hits an end stop (±0.2 m).
    * Truncation: the registered time limit (`max_episode_steps=1000`, i.e. 10 s at the
      default 10 ms period; pass `max_episode_steps` to `gym.make` for other lengths).
      The env itself never truncates: past its planned `episode_s` it extends the
      episode's random streams, leaving what already happened unchanged.

    ## Arguments

    ```python
    import gymnasium as gym
    import telesurg_env
    env = gym.make("TeleSurg/LeadScrew-v0", axis="z", reference="sine",
                   command_latency_s=0.25, encoder="single_channel")
    ```

    * `axis`: "x", "y" or "z" (default "z"); `params`: an `AxisParams` to override.
    * `dt`: control period in s (default 0.01; 0.001 works), as `env.unwrapped.dt`.
    * `reference`: "step", "ramp", "sine", "triangle", "surgeon" (default: minimum-jerk
      reaches with tremor, see `docs/references.md`), "surgeon_sines" (a sum of
      sinusoids), or a dict `{"kind": ..., **params}` / a `Reference` object.
    * `command_latency_s`, `command_jitter_s`, `command_loss_prob`: the surgeon -> arm
      link (0-10 s; the paper's requirement is < 0.5 s).
    * `actuation_latency_s`, `sensor_latency_s`, `loop_jitter_s`, `loop_loss_prob`: the
      control loop's links, for a controller that runs away from the arm.
    * `ir_camera`: "paper" (default), "ideal" or camera parameters; `ir_noise`: bool.
    * `encoder`: "single_channel" (the paper's, default) or "quadrature".
    * `effects`: list of effects (see `telesurg_env.effects.EFFECTS`).
    * `auto_home`: re-zero the encoder when the carriage crosses the home switch.
    * `reward_target`, `error_scale_m`, `power_penalty`, `power_scale_w`: the reward.
    * `ref_history` (0-600 samples), `episode_s`, `substep_s`, `render_mode`.

    Domain randomisation: `telesurg_env.wrappers.RandomPlant(env)` draws another plant
    (parameter mismatches, a library effect) at every reset, through `set_plant`.

    ## Version History

    * v0: initial release.
    """

    # render_fps: one frame per control period (1 / dt), set per instance in __init__.
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        check_unknown(kwargs, AXIS_CONFIG_KEYS, "TeleSurg/LeadScrew-v0")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.config = cfg = AxisConfig(**kwargs)
        self.render_mode = render_mode
        self.params = cfg.axis_params
        self.dt = cfg.dt
        # One frame per period: a video of 2 s of simulation lasts 2 s.
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / cfg.dt}
        self.set_plant()
        self._camera = cfg.camera
        self._reference = cfg.reference
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.layout = ObservationLayout(cfg.ref_history)
        low, high = self.layout.bounds()
        self._obs_size = self.layout.size
        self._past_slice = self.layout.history
        self._prev_index = self.layout.previous_action
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        # Constants copied once, so step reads like the equations.
        self._supply_v = self.params.supply_v
        self._inv_err2 = 1.0 / cfg.error_scale_m**2
        self._power_w = cfg.power_penalty / cfg.power_scale_w
        self._use_surgeon = cfg.reward_target == "surgeon"
        self._hist = cfg.ref_history
        self._window: HumanWindow | None = None
        self._k = 0
        self._horizon = 0

    def set_plant(
        self, params: AxisParams | None = None, effects: Sequence[Any] | None = None
    ) -> None:
        """Simulate another plant from the next ``reset`` on (domain randomisation:
        :class:`telesurg_env.wrappers.RandomPlant`).

        ``params`` (default: the config's) and ``effects`` (default: the config's) make
        the simulated axis; everything else (dt, encoder, loop links, substep) stays
        the config's. ``self.params`` stays the nominal axis, the one a controller is
        designed on; the plant in use is ``self.plant_params``.
        """
        cfg = self.config
        p = cfg.axis_params if params is None else params
        if not isinstance(p, AxisParams):
            raise TypeError(f"params must be an AxisParams or None, got {type(p).__name__}")
        eff = cfg.effects if effects is None else tuple(make_effect(e) for e in effects)
        self.plant_params = p
        self.plant_effects = tuple(eff)
        self.sim = AxisSimulator(
            p,
            dt=cfg.dt,
            effects=eff,
            encoder=cfg.encoder,
            actuation=cfg.actuation_link,
            sensor=cfg.sensor_link,
            substep_s=cfg.substep_s,
            auto_home=cfg.auto_home,
        )
        self._horizon = 0

    # ------------------------------------------------------------------ reset
    def _initial_steps(self) -> int:
        return max(1, int(round(self.config.episode_s / self.dt)))

    def _draw(self, n: int) -> None:
        """Draw the episode's command channel for ``n`` periods (replaying the streams)."""
        rngs = self._streams.fresh()
        trace = command_trace(
            self._episode_reference,
            n_steps=n,
            dt=self.dt,
            camera=self._camera,
            link=self.config.command_link,
            rngs=rngs,
        )
        self._surgeon = trace.surgeon_m.tolist()
        received = np.clip(trace.received_m * MM_PER_M, -POSITION_BOUND_MM, POSITION_BOUND_MM)
        self._received_mm = [float(received[0])] * self._hist + received.tolist()
        if self._horizon:
            self.sim.extend(n, rngs)
        else:
            self.sim.reset(n, rngs, 0.0)
        self._horizon = n

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``options`` may hold ``"reference"`` (a reference spec)
        to use for this episode only."""
        reference = self._reference
        if options is not None:
            if not isinstance(options, dict):
                raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
            check_unknown(options, _RESET_OPTIONS, "reset(options=...)")
            if "reference" in options:
                p = self.params
                reference = make_reference(options["reference"]).for_travel(
                    p.travel_min_m, p.travel_max_m
                )
        super().reset(seed=seed)
        self._episode_reference = reference
        self._streams = Streams(self.np_random)
        self._horizon = 0
        self._draw(self._initial_steps())
        self._k = 0
        self._last_action = 0.0
        self._last_volts = 0.0
        if self.render_mode == "human":
            self.render()
        return self._obs(), self._info_at_reset()

    def _obs(self) -> np.ndarray:
        """The observation block (:mod:`telesurg_env.observation`)."""
        enc_mm = self.sim.encoder_reading() * MM_PER_M
        bound = POSITION_BOUND_MM
        enc_mm = -bound if enc_mm < -bound else (bound if enc_mm > bound else enc_mm)
        j = self._k + self._hist
        rec = self._received_mm
        obs = np.empty(self._obs_size, dtype=np.float32)
        obs[ENCODER] = enc_mm
        obs[REFERENCE] = rec[j]
        obs[ERROR] = rec[j] - enc_mm
        obs[self._past_slice] = rec[j - self._hist : j][::-1]
        obs[self._prev_index] = self._last_action
        return obs

    def _info_at_reset(self) -> dict[str, Any]:
        """The step's ``info`` keys at the episode's start: at rest, nothing driven
        yet (no energy, current or power), time 0."""
        x = self.sim.x
        received = self._received_mm[self._hist] * M_PER_MM
        surgeon = self._surgeon[0]
        return {
            "true_position_m": x,
            "true_velocity_m_s": 0.0,
            "true_error_m": surgeon - x,
            "received_error_m": received - x,
            "surgeon_position_m": surgeon,
            "received_reference_m": received,
            "voltage_v": 0.0,
            "current_a": 0.0,
            "power_w": 0.0,
            "peak_power_w": 0.0,
            "energy_j": 0.0,
            "copper_loss_j": 0.0,
            "friction_loss_j": 0.0,
            "time_s": 0.0,
        }

    # ------------------------------------------------------------------- step
    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        try:
            kind = (
                action.dtype.kind
                if isinstance(action, np.ndarray)
                else np.asarray(action).dtype.kind
            )
            if kind not in "fiub" or len(action) != 1:
                raise ValueError
            a = float(action[0])
        except (TypeError, ValueError, IndexError):
            raise ValueError(
                f"action must have shape (1,) (armature voltage in [-1, 1]), got {action!r}"
            ) from None
        if not math.isfinite(a):
            raise ValueError(f"action must be finite (in [-1, 1]), got {action!r}")
        if self._k >= self._horizon:
            if self._horizon == 0:
                raise RuntimeError("call reset() before step()")
            self._draw(2 * self._horizon)  # longer than planned: extend, past unchanged
        a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)
        volts = a * self._supply_v
        x, v, e_el, e_cu, e_fr, peak, current, hit = self.sim.advance(volts)
        self._k = k = self._k + 1
        self._last_action = a
        self._last_volts = volts
        dt = self.dt
        surgeon = self._surgeon[k]
        received = self._received_mm[k + self._hist] * M_PER_MM
        err = surgeon - x
        e = err if self._use_surgeon else received - x
        power = e_el / dt
        reward = -e * e * self._inv_err2 - self._power_w * (power if power > 0.0 else 0.0)
        info = {
            "true_position_m": x,
            "true_velocity_m_s": v,
            "true_error_m": err,
            "received_error_m": received - x,
            "surgeon_position_m": surgeon,
            "received_reference_m": received,
            "voltage_v": volts,
            "current_a": current,
            "power_w": power,
            "peak_power_w": peak,
            "energy_j": e_el,
            "copper_loss_j": e_cu,
            "friction_loss_j": e_fr,
            "time_s": k * dt,
        }
        if self.render_mode == "human":
            self.render()
        return self._obs(), reward, bool(hit), False, info

    # ----------------------------------------------------------------- extras
    def home(self, voltage_v: float = 8.0) -> float:
        """Run the calibration (homing) routine: drive to the home switch, zero the
        encoder there. Removes the encoder's accumulated error, as [1] requires.

        The routine runs on the arm (no links) and the episode's clock does not move
        while it runs; the carriage is left at rest at the switch. Returns the
        routine's duration in seconds.
        """
        if self._horizon == 0:
            raise RuntimeError("call reset() before home()")
        return self.sim.home(voltage_v)

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to gym.make")
            return None
        p = self.params
        k = self._k
        band = {
            "lo": p.travel_min_m,
            "hi": p.travel_max_m,
            "home": p.home_switch_m,
            "position": self.sim.x,
            "surgeon": self._surgeon[k] if self._horizon else 0.0,
            "received": self._received_mm[k + self._hist] * M_PER_MM if self._horizon else 0.0,
            "encoder": self.sim.encoder_reading() if self._horizon else 0.0,
            "label_level": self._last_volts / p.supply_v if self._horizon else 0.0,
            "name": self.config.axis,
        }
        return self._present(draw_bands([band]))
