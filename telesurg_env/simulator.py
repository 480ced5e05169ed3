"""Lead-screw axes with their control-loop links and encoder, stepped per control period.

:class:`AxisSimulator` is the one stepping engine behind every env: one axis (the
single-axis env: :func:`telesurg_env.plant.step_one` per period) or N axes at once (the
batched env: N copies; the 4-DOF env: x, y, z with their own parameters:
:func:`telesurg_env.plant.step_many`), and a recorded input replayed through the same
period (:meth:`AxisSimulator.replay`: :func:`telesurg_env.plant.replay`). The physics
is :mod:`telesurg_env.plant`, compiled; this module holds the state and the links, and
turns parameters and effect plug-ins into the rows the compiled code reads. What
happens in one control period:

1. the command issued at ``t_k`` enters the actuation link (latency, jitter, loss in
   seconds, plus any :class:`~telesurg_env.effects.TransportDelay`); the armature sees
   a piecewise-constant voltage over ``[t_k, t_k + dt)``, whose pieces were drawn at
   reset (:func:`~telesurg_env.channels.piecewise_schedule`);
2. each piece is integrated exactly (nominal model) or in substeps (state-dependent
   effects), with end stops at the travel limits;
3. the encoder counts (quadrature or the paper's single-channel encoder), the home
   switch re-zeroes it when crossed (if enabled), and the reading enters the sensor
   link, so the controller sees the newest reading that has arrived.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, NamedTuple

import numpy as np

from telesurg_env import plant
from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived, piecewise_schedule
from telesurg_env.effects import Effect
from telesurg_env.params import AxisParams
from telesurg_env.sensors import ENCODER_MODES
from telesurg_env.streams import Streams

__all__ = ["AxisSimulator", "Replay", "StepResult"]

#: Tolerance, as a fraction of a period, when mapping a time to a control step.
_TIME_TOL = 1e-9


@lru_cache(maxsize=16)
def _fixed_schedule(n_steps: int, dt: float, latency_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The pieces of ``n_steps`` periods behind a fixed latency (no jitter, no loss):
    the same for every replay of a recording with that latency, so drawn once."""
    arrivals = draw_arrivals(np.arange(n_steps) * dt, LinkParams(latency_s))
    return piecewise_schedule(arrivals, dt, n_steps)


class StepResult(NamedTuple):
    """What one period did (floats for one axis, arrays for N)."""

    x: Any  # position at the period's end (m)
    v: Any  # velocity (m/s)
    electrical_j: Any  # electrical energy in over the period
    copper_j: Any  # copper loss
    friction_j: Any  # friction loss
    peak_power_w: Any  # largest |V_m I| inside the period
    current_a: Any  # armature current at the period's end
    hit_stop: Any  # the carriage ran into an end stop


@dataclass(frozen=True)
class Replay:
    """The motion of one axis driven by a recorded input (:meth:`AxisSimulator.replay`).

    ``x`` and ``v`` are the true position and velocity at each sample time (``n + 1``
    of them, the first the start). The other arrays hold one entry per constant-input
    piece or friction substep the integrator took, in time order: ``sample`` is the
    period it belongs to, ``h_s`` its duration, ``speed_m_s`` the speed at which its
    friction was held (mid-substep: see :func:`~telesurg_env.plant._substeps`),
    ``moving`` the direction times the fraction of it spent moving (for a model without
    friction, the sign of the velocity), ``x_m`` the position of its friction,
    ``drive_v`` the armature's terminal voltage (after the deadzone; in a current
    limit's constant-current mode, the back-EMF plus the limit's drop), ``driven``
    1 where the command was outside the deadzone, and ``weight`` the share of ``K3 g``
    that acted (time-weighted: 1 while the motor raises the load, ``gamma_b / gamma``
    while the load back-drives the screw, 0 at rest), ``back_v`` the mean of
    ``(K2 - K2_b) a + (K1 - K1_b) v`` over the back-driven time (the voltage by which
    the raising mode's equation misses the back-driven one: zero while raising).
    """

    x: np.ndarray
    v: np.ndarray
    sample: np.ndarray
    h_s: np.ndarray
    speed_m_s: np.ndarray
    moving: np.ndarray
    x_m: np.ndarray
    drive_v: np.ndarray
    driven: np.ndarray
    weight: np.ndarray
    back_v: np.ndarray

    @cached_property
    def _period_s(self) -> np.ndarray:
        """Length of each period (the sum of its pieces), computed once."""
        return np.bincount(self.sample, weights=self.h_s, minlength=self.x.size - 1)

    def per_sample(self, values: np.ndarray) -> np.ndarray:
        """Time-weighted mean over each period of a per-piece quantity."""
        n = self.x.size - 1
        return np.bincount(self.sample, weights=self.h_s * values, minlength=n) / self._period_s


class AxisSimulator:
    """One axis (floats) or N axes (arrays) of the lead-screw plant, with links.

    Parameters
    ----------
    params : AxisParams or sequence of AxisParams
        One axis (floats) or one entry per simulated axis (arrays).
    dt : float
        Control period (s).
    effects : sequence of Effect
        Plug-in effects (the same for all axes).
    encoder : {"quadrature", "single_channel"}
        Encoder mode; an :class:`~telesurg_env.effects.EncoderDirectionError` effect
        also selects ``"single_channel"``.
    actuation, sensor : LinkParams, optional
        Control-loop links: controller -> armature, encoder -> controller (ideal).
    substep_s : float
        Largest substep for state-dependent effects (default 0.25 ms, i.e. < tau/10).
    auto_home : bool
        Re-zero the encoder whenever the carriage crosses its home switch.
    """

    def __init__(
        self,
        params: AxisParams | Sequence[AxisParams],
        *,
        dt: float,
        effects: Sequence[Effect] = (),
        encoder: str = "quadrature",
        actuation: LinkParams | None = None,
        sensor: LinkParams | None = None,
        substep_s: float = 2.5e-4,
        auto_home: bool = False,
    ) -> None:
        if encoder not in ENCODER_MODES:
            raise ValueError(f"encoder must be one of {ENCODER_MODES}, got {encoder!r}")
        self.batched = not isinstance(params, AxisParams)
        if self.batched:
            self.params = tuple(params)  # type: ignore[arg-type]
        else:
            self.params = (params,)  # type: ignore[assignment]
        self.n = len(self.params)
        rows = np.array([plant.constants(p) for p in self.params])
        #: The axes' constants (:func:`telesurg_env.plant.constants`): one row per axis.
        self._c_rows = rows
        self._c = rows[0]
        self.supply_v: Any = (
            rows[:, plant.C_SUPPLY] if self.batched else float(rows[0, plant.C_SUPPLY])
        )
        self.resolution_m: Any = (
            rows[:, plant.C_RESOLUTION] if self.batched else float(rows[0, plant.C_RESOLUTION])
        )
        self.dt = float(dt)
        self.effects = tuple(effects)
        limits = [e.current_limit_a for e in self.effects if e.current_limit_a is not None]
        self.current_limit_a = min(limits) if limits else None
        if self.current_limit_a is not None and not np.all(
            rows[:, plant.C_K1] > rows[:, plant.C_KBK]
        ):
            # At constant current the speed is damped by D alone: K1 - K_b/K.
            raise ValueError(
                "a current limit needs viscous_friction_n_s_m > 0 (at constant current "
                "only the viscous friction damps the speed)"
            )
        self.use_substeps = any(e.needs_substeps for e in self.effects)
        self.substep_s = float(substep_s)
        self.single_channel = encoder == "single_channel" or any(
            e.single_channel_encoder for e in self.effects
        )
        drivers = {e.driver_mode for e in self.effects if e.driver_mode}
        if len(drivers) > 1:
            names = [e.name for e in self.effects if e.driver_mode]
            raise ValueError(f"effects: one driver per axis, got {names}")
        self.driver_mode = drivers.pop() if drivers else 0
        chatter = [e for e in self.effects if e.chatter_rate_hz > 0]
        if chatter and self.batched:
            raise ValueError(
                "effect 'encoder_chatter' is supported only by the single-axis simulator "
                "(TeleSurg/LeadScrew-v0 and TeleSurg/Arm4DOF-v0), not by the batched env"
            )
        # Encoder-edge chatter (EncoderChatter): bounces per period while the carriage
        # rests with the PWM on, each two counts in the command's direction; only the
        # single-channel encoder sees them (quadrature counts a bounce +1 -1).
        self._chatter_per_period = sum(e.chatter_rate_hz for e in chatter) * float(dt)
        self._chatter_still_m_s = min((e.still_speed_m_s for e in chatter), default=0.0)
        self._chatter_on = bool(chatter) and self.single_channel
        self._chatter_rng: np.random.Generator | None = None
        self.auto_home = bool(auto_home)
        #: The effects and modes (:func:`telesurg_env.plant.effect_terms`).
        self._e = plant.effect_terms(
            [t for t in (fx.kernel_terms() for fx in self.effects) if t],
            substep_s=self.substep_s,
            substeps=self.use_substeps,
            single_channel=self.single_channel,
            coast=self.driver_mode,
            auto_home=self.auto_home,
            current_limit_a=self.current_limit_a,
        )
        delay = sum(e.input_delay_s for e in self.effects)
        actuation = actuation if actuation is not None else LinkParams()
        sensor = sensor if sensor is not None else LinkParams()
        if actuation.latency_s + delay > 10.0:
            raise ValueError(
                "actuation latency + transport_delay must be <= 10 s, got "
                f"{actuation.latency_s} + {delay} s"
            )
        self.actuation = LinkParams(
            actuation.latency_s + delay, actuation.jitter_s, actuation.loss_prob
        )
        self.sensor = sensor
        self.horizon = 0
        self._bidx = np.arange(self.n)
        # Arrays with deterministic links: every copy sees the same split of each
        # period, so commands and readings live in ring buffers indexed by a global step
        # counter and no table is drawn.
        self._ring = self.batched and self.actuation.is_fixed and self.sensor.is_fixed
        if self._ring:
            tol = _TIME_TOL
            lag = math.floor(self.actuation.latency_s / self.dt + tol)
            frac = self.actuation.latency_s - lag * self.dt
            if frac <= tol * self.dt:
                pieces = [(self.dt, lag)]
            else:
                pieces = [(frac, lag + 1), (self.dt - frac, lag)]
            self._ring_h = np.array([h for h, _ in pieces])
            self._ring_lag = np.array([q for _, q in pieces], dtype=np.int64)
            self._sensor_lag = max(0, math.ceil(self.sensor.latency_s / self.dt - tol))
            self._ring_len = lag + self._sensor_lag + 3
            self._g = 0

    # ------------------------------------------------------------------ reset
    def _draw_links(
        self, n_steps: int, rngs: dict[str, np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        dt = self.dt
        sends = np.arange(n_steps) * dt
        samples = np.arange(n_steps + 1) * dt
        act = draw_arrivals(sends, self.actuation, rngs["actuation_jitter"], rngs["actuation_loss"])
        sen = draw_arrivals(samples, self.sensor, rngs["sensor_jitter"], rngs["sensor_loss"])
        durations, sources = piecewise_schedule(act, dt, n_steps)
        sens_src = newest_arrived(sen, samples, _TIME_TOL * dt)
        return durations, sources, np.maximum(sens_src, 0)

    def reset(
        self,
        n_steps: int,
        rngs: dict[str, np.random.Generator] | Sequence[dict[str, np.random.Generator]],
        x0_m: Any = 0.0,
    ) -> None:
        """Start an episode of ``n_steps`` periods at rest at ``x0_m``, encoder homed.

        ``rngs``: the episode's random streams (:class:`~telesurg_env.streams.Streams`
        ``.fresh()``), one dict (one axis) or one per axis (N axes); only the links'
        jitter and loss draw from them.
        """
        self.horizon = int(n_steps)
        if not self.batched:
            dur, src, sens = self._draw_links(n_steps, rngs)  # type: ignore[arg-type]
            self._dur, self._src = dur, src
            self._sens = sens.tolist()
            self._cmd = np.zeros(n_steps + 1)
            self._enc_hist = np.zeros(n_steps + 1)
            x0 = float(x0_m)
            self.x, self.v = x0, 0.0
            self.k = 0
            self.direction = 1.0
            self.count = float(math.floor(x0 / self.resolution_m + 0.5))
            self._enc_hist[0] = self.count * self.resolution_m
            if self._chatter_on:
                self._chatter_rng = rngs["encoder_chatter"]  # type: ignore[index]
            return
        rng_list = list(rngs)  # type: ignore[arg-type]
        if len(rng_list) != self.n:
            raise ValueError(f"need {self.n} generators, got {len(rng_list)}")
        self.allocate(n_steps)
        x0 = np.broadcast_to(np.asarray(x0_m, dtype=np.float64), (self.n,))
        for b in range(self.n):
            self.reset_one(b, rng_list[b], float(x0[b]))

    def extend(self, n_steps: int, rngs: dict[str, np.random.Generator]) -> None:
        """One axis: lengthen the running episode to ``n_steps`` periods.

        ``rngs`` must be the episode's streams replayed from their start: the schedules
        are redrawn for the longer horizon and their first part is unchanged.
        """
        if self.batched:
            raise RuntimeError("extend() is for one axis")
        old = self.horizon
        dur, src, sens = self._draw_links(n_steps, rngs)
        self._dur, self._src = dur, src
        self._sens = sens.tolist()
        self._cmd = np.concatenate([self._cmd, np.zeros(n_steps - old)])
        self._enc_hist = np.concatenate([self._enc_hist, np.zeros(n_steps - old)])
        self.horizon = int(n_steps)

    def allocate(self, n_steps: int) -> None:
        """Allocate the N axes' episode buffers (no random draws)."""
        self.horizon = int(n_steps)
        if self._ring:
            self._cmd_ring = np.zeros((self._ring_len, self.n))
            self._enc_ring = np.zeros((self._ring_len, self.n))
        self._dur = np.zeros((self.n, n_steps, 1))
        self._src = np.full((self.n, n_steps, 1), -1, dtype=np.int64)
        self._sens = np.zeros((self.n, n_steps + 1), dtype=np.int64)
        self._cmd = np.zeros((self.n, n_steps + 1))
        self._enc_hist = np.zeros((self.n, n_steps + 1))
        self._out = np.zeros((self.n, 8))
        self.x = np.zeros(self.n)
        self.v = np.zeros(self.n)
        self.k = np.zeros(self.n, dtype=np.int64)
        self.direction = np.ones(self.n)
        self.count = np.zeros(self.n)

    def reset_one(self, b: int, rngs: dict[str, np.random.Generator], x0_m: float = 0.0) -> None:
        """Restart axis ``b`` of N (autoreset of one batched env)."""
        n_steps = self.horizon
        res = self.resolution_m[b]
        self.x[b] = x0_m
        self.v[b] = 0.0
        self.k[b] = 0
        self.direction[b] = 1.0
        self.count[b] = math.floor(x0_m / res + 0.5)
        if self._ring:
            self._cmd_ring[:, b] = 0.0
            self._enc_ring[:, b] = self.count[b] * res
            return
        dur, src, sens = self._draw_links(n_steps, rngs)
        if dur.shape[1] > self._dur.shape[2]:
            extra = dur.shape[1] - self._dur.shape[2]
            self._dur = np.concatenate([self._dur, np.zeros((self.n, n_steps, extra))], axis=2)
            pad = np.full((self.n, n_steps, extra), -1, dtype=np.int64)
            self._src = np.concatenate([self._src, pad], axis=2)
        self._dur[b] = 0.0
        self._dur[b, :, : dur.shape[1]] = dur
        self._src[b] = -1
        self._src[b, :, : src.shape[1]] = src
        self._sens[b] = sens
        self._cmd[b] = 0.0
        self._enc_hist[b] = 0.0
        self._enc_hist[b, 0] = self.count[b] * res

    # ------------------------------------------------------------------- step
    def advance(self, v_cmd: Any) -> StepResult:
        """Apply the saturated command voltage(s) issued now; integrate one period
        (:func:`telesurg_env.plant.step_one` / ``step_many``)."""
        if not self.batched:
            x, v, direction, count, e_el, e_cu, e_fr, peak, current, hit, _ = plant.step_one(
                self._c,
                self._e,
                self.x,
                self.v,
                self.direction,
                self.count,
                self.k,
                float(v_cmd),
                self._dur,
                self._src,
                self._cmd,
                self._enc_hist,
            )
            self.x, self.v, self.direction, self.count = x, v, direction, count
            self.k += 1
            if self._chatter_on and v_cmd != 0.0 and abs(v) < self._chatter_still_m_s:
                self._chatter(direction)
            return StepResult(x, v, e_el, e_cu, e_fr, peak, current, hit > 0.0)
        volts = np.ascontiguousarray(
            np.broadcast_to(np.asarray(v_cmd, dtype=np.float64), (self.n,))
        )
        out = self._out
        if self._ring:
            plant.step_many_fixed(
                self._c_rows,
                self._e,
                self.x,
                self.v,
                self.direction,
                self.count,
                self._g,
                volts,
                self._ring_h,
                self._ring_lag,
                self._cmd_ring,
                self._enc_ring,
                out,
            )
            self._g += 1
            self.k += 1
        else:
            plant.step_many(
                self._c_rows,
                self._e,
                self.x,
                self.v,
                self.direction,
                self.count,
                self.k,
                volts,
                self._dur,
                self._src,
                self._cmd,
                self._enc_hist,
                out,
            )
        o = out.T.copy()
        return StepResult(o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] > 0.0)

    def _chatter(self, direction: float) -> None:
        """Add this period's chatter bounces to the single-channel count (one axis)."""
        assert self._chatter_rng is not None
        bounces = int(self._chatter_rng.poisson(self._chatter_per_period))
        if bounces:
            self.count += 2.0 * bounces * direction
            self._enc_hist[self.k] = self.count * self.resolution_m

    def replay(
        self,
        u_v: np.ndarray,
        *,
        x0_m: float = 0.0,
        x_meas_m: np.ndarray | None = None,
        anchors: np.ndarray | None = None,
    ) -> Replay:
        """One axis: drive it with a recorded input, one sample per period.

        ``u_v[k]`` is the command issued at ``t_k`` (saturated to the supply here); the
        links and effects act as in every env step (:func:`telesurg_env.plant.replay`
        runs the env's own period). At the sample indices ``anchors`` the position is
        set to the measured ``x_meas_m`` (the velocity carries on): the identification
        compares the travel over windows that start where the record says the carriage
        is. Starts at rest at ``x0_m``. Returns a :class:`Replay`.
        """
        if self.batched:
            raise RuntimeError("replay() is for one axis")
        if self._chatter_on:
            raise ValueError(
                "effect 'encoder_chatter' is random and encoder-side: replay() (the "
                "identification's deterministic motion) does not support it"
            )
        u = np.clip(np.asarray(u_v, dtype=np.float64), -self.supply_v, self.supply_v)
        n = int(u.size)
        if self.actuation.is_fixed:
            dur, src = _fixed_schedule(n, self.dt, self.actuation.latency_s)
        else:
            dur, src, _ = self._draw_links(n, Streams(np.random.default_rng(0)).fresh())
        at = np.zeros(n, dtype=bool)
        xm = np.zeros(n)
        if anchors is not None:
            if x_meas_m is None:
                raise ValueError("anchors need x_meas_m")
            idx = np.asarray(anchors, dtype=np.int64)
            at[idx[idx < n]] = True
            xm = np.asarray(x_meas_m, dtype=np.float64)[:n]
        per_period = dur.shape[1]
        if self.use_substeps:
            per_period += math.ceil(self.dt / self.substep_s) + 1
        xs, vs, starts, arr = plant.replay(
            self._c,
            self._e,
            float(x0_m),
            u,
            at,
            np.ascontiguousarray(xm),
            dur,
            src,
            n * per_period,
        )
        sample = np.repeat(np.arange(n), np.diff(starts))
        return Replay(
            x=xs,
            v=vs,
            sample=sample,
            h_s=arr[:, 0],
            speed_m_s=np.abs(arr[:, 1]),
            moving=arr[:, 2],
            x_m=arr[:, 3],
            drive_v=arr[:, 4],
            driven=arr[:, 5],
            weight=arr[:, 6],
            back_v=arr[:, 7],
        )

    def encoder_reading(self) -> Any:
        """The reading the controller sees now (newest arrived through the sensor link)."""
        if self._ring:
            return self._enc_ring[(self._g - self._sensor_lag) % self._ring_len]
        if self.batched:
            return self._enc_hist[self._bidx, self._sens[self._bidx, self.k]]
        return self._enc_hist[self._sens[self.k]]

    def home(self, volts: float, max_time_s: float = 30.0) -> float:
        """One axis: the paper's calibration run ([1]: "calibrated to remove any
        cumulative error").

        Drives the carriage at ``volts`` towards the home switch with the motor
        driver's local loop (no links; the same plant and effects as every step), in
        1 ms pieces, until the switch trips. There the count is set to the switch's
        position and the motor is braked at 0 V; the encoder counts the braking travel
        (about tau * v, a few counts) as usual. Returns the run's duration (s); the
        episode's clock does not move.
        """
        if self.batched:
            raise RuntimeError("home() is for one axis")
        p = self.params[0]
        sw = p.home_switch_m
        if not p.deadzone_v <= abs(volts) <= p.supply_v:
            raise ValueError(
                f"homing voltage must be in [{p.deadzone_v}, {p.supply_v}] V (beyond the "
                f"deadzone, within the supply), got {volts}"
            )
        towards = 1.0 if self.x < sw else -1.0
        volts = towards * abs(volts)
        h = 1e-3
        res = self.resolution_m
        c, e = self._c, self._e
        t = 0.0
        x, v, direction = self.x, self.v, self.direction
        while (x - sw) * towards < 0.0:
            if t > max_time_s:
                raise RuntimeError(f"home switch not reached within {max_time_s} s")
            x, v, _, direction = plant.piece(c, e, x, v, volts, h, direction)
            t += h
        count = float(math.floor(sw / res + 0.5))
        x_trip = x
        for _ in range(100):  # brake for 0.1 s (> 20 tau): at rest, self-locked
            x, v, ticks, direction = plant.piece(c, e, x, v, 0.0, h, direction)
            count += ticks
            t += h
        if not self.single_channel:
            count += math.floor(x / res + 0.5) - math.floor(x_trip / res + 0.5)
        # After 0.1 s of braking the speed is below exp(-20) of its start: at rest, and
        # the self-locking screw holds it there.
        self.x, self.v, self.direction = x, 0.0, direction
        self.count = count
        self._enc_hist[self.k] = self.count * res
        return t
