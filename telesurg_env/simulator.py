"""Lead-screw axes with their control-loop links and encoder, stepped per control period.

:class:`AxisSimulator` is the one stepping engine behind every env: on the scalar
back-end it runs one axis on Python floats (the single-axis env), on the array
back-end it runs N axes at once (the batched env: N copies; the 4-DOF env: x, y, z
with their own parameters). The physics is :mod:`telesurg_env.plant`; this module adds
what happens around it in one control period:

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
from functools import cached_property
from typing import Any

import numpy as np

from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived, piecewise_schedule
from telesurg_env.effects import Effect, combined_friction
from telesurg_env.ops import ARRAY, SCALAR
from telesurg_env.params import AxisParams
from telesurg_env.plant import (
    PlantConstants,
    drive,
    free_segment,
    friction_substep,
    segment_energy,
    turning_position,
)
from telesurg_env.sensors import ENCODER_MODES
from telesurg_env.streams import Streams

__all__ = ["AxisSimulator", "Replay", "StepResult"]

#: Tolerance, as a fraction of a period, when mapping a time to a control step.
_TIME_TOL = 1e-9

StepResult = tuple[Any, Any, Any, Any, Any, Any, Any, Any]
"""``(x, v, electrical_j, copper_j, friction_j, peak_power_w, current_a, hit_stop)``."""


@dataclass(frozen=True)
class Replay:
    """The motion of one axis driven by a recorded input (:meth:`AxisSimulator.replay`).

    ``x`` and ``v`` are the true position and velocity at each sample time (``n + 1``
    of them, the first the start). The other arrays hold one entry per constant-input
    piece or friction substep the integrator took, in time order: ``sample`` is the
    period it belongs to, ``h_s`` its duration, ``speed_m_s`` the speed at its start,
    ``moving`` the direction times the fraction of it spent moving (for a model without
    friction, the sign of the velocity), ``x_m`` the position at its start,
    ``drive_v`` the armature's terminal voltage (after the deadzone; in a current
    limit's constant-current mode, the back-EMF plus the limit's drop) and ``driven``
    1 where the command was outside the deadzone.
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
        One axis (scalar back-end) or one entry per simulated axis (array back-end).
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
        self.ops = ARRAY if self.batched else SCALAR
        if self.batched:
            self.params = tuple(params)  # type: ignore[arg-type]
            self.c = PlantConstants.stack(self.params)
            self.n = len(self.params)
        else:
            self.params = (params,)  # type: ignore[assignment]
            self.c = PlantConstants.of(params)  # type: ignore[arg-type]
            self.n = 1
        self.dt = float(dt)
        self.effects = tuple(effects)
        self.friction = combined_friction(self.effects)
        limits = [e.current_limit_a for e in self.effects if e.current_limit_a is not None]
        self.current_limit_a = min(limits) if limits else None
        if self.current_limit_a is not None and not np.all(
            np.asarray(self.c.k1_v_s_m) > np.asarray(self.c.back_emf_v_s_m)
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
        self.coast_when_off = any(e.open_circuit_when_off for e in self.effects)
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
        self.auto_home = bool(auto_home)
        homes = [p.home_switch_m for p in self.params]
        self._home_m: Any = np.array(homes) if self.batched else homes[0]
        self._bidx = np.arange(self.n)
        self.horizon = 0
        #: Per-piece / per-substep record of the motion, filled by :meth:`replay` only.
        self._probe: list[tuple[float, float, float, float, float, float]] | None = None
        # Array back-end with deterministic links: every copy sees the same split of
        # each period, so commands and readings live in ring buffers indexed by a
        # global step counter (slices, no per-copy gathers) and no table is drawn.
        self._ring = self.batched and self.actuation.is_fixed and self.sensor.is_fixed
        if self._ring:
            tol = _TIME_TOL
            lag = math.floor(self.actuation.latency_s / self.dt + tol)
            frac = self.actuation.latency_s - lag * self.dt
            if frac <= tol * self.dt:
                pieces = [(self.dt, lag)]
            else:
                pieces = [(frac, lag + 1), (self.dt - frac, lag)]
            tau = self.c.tau_s
            self._ring_pieces = [(h, q, np.exp(-h / tau)) for h, q in pieces]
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
        ``.fresh()``), one dict (scalar back-end) or one per axis (array back-end);
        only the links' jitter and loss draw from them.
        """
        self.horizon = int(n_steps)
        if not self.batched:
            dur, src, sens = self._draw_links(n_steps, rngs)  # type: ignore[arg-type]
            self._dur = dur.tolist()
            self._src = src.tolist()
            self._sens = sens.tolist()
            self._cmd = [0.0] * (n_steps + 1)
            self._enc_hist = [0.0] * (n_steps + 1)
            x0 = float(x0_m)
            self.x, self.v = x0, 0.0
            self.k = 0
            self.direction = 1.0
            self.count = math.floor(x0 / self.c.encoder_resolution_m + 0.5)
            self._enc_hist[0] = self.count * self.c.encoder_resolution_m
            return
        rng_list = list(rngs)  # type: ignore[arg-type]
        if len(rng_list) != self.n:
            raise ValueError(f"need {self.n} generators, got {len(rng_list)}")
        self.allocate(n_steps)
        x0 = np.broadcast_to(np.asarray(x0_m, dtype=np.float64), (self.n,))
        for b in range(self.n):
            self.reset_one(b, rng_list[b], float(x0[b]))

    def extend(self, n_steps: int, rngs: dict[str, np.random.Generator]) -> None:
        """Scalar back-end: lengthen the running episode to ``n_steps`` periods.

        ``rngs`` must be the episode's streams replayed from their start: the schedules
        are redrawn for the longer horizon and their first part is unchanged.
        """
        if self.batched:
            raise RuntimeError("extend() is for the scalar back-end")
        old = self.horizon
        dur, src, sens = self._draw_links(n_steps, rngs)
        self._dur = dur.tolist()
        self._src = src.tolist()
        self._sens = sens.tolist()
        self._cmd.extend([0.0] * (n_steps - old))
        self._enc_hist.extend([0.0] * (n_steps - old))
        self.horizon = int(n_steps)

    def allocate(self, n_steps: int) -> None:
        """Allocate the array back-end's episode buffers (no random draws)."""
        self.horizon = int(n_steps)
        if self._ring:
            self._cmd_ring = np.zeros((self._ring_len, self.n))
            self._enc_ring = np.zeros((self._ring_len, self.n))
        self._dur = np.zeros((self.n, n_steps, 1))
        self._src = np.full((self.n, n_steps, 1), -1, dtype=np.int64)
        self._sens = np.zeros((self.n, n_steps + 1), dtype=np.int64)
        self._cmd = np.zeros((self.n, n_steps + 1))
        self._enc_hist = np.zeros((self.n, n_steps + 1))
        self.x = np.zeros(self.n)
        self.v = np.zeros(self.n)
        self.k = np.zeros(self.n, dtype=np.int64)
        self.direction = np.ones(self.n)
        self.count = np.zeros(self.n)

    def reset_one(self, b: int, rngs: dict[str, np.random.Generator], x0_m: float = 0.0) -> None:
        """Restart axis ``b`` of the array back-end (autoreset of one batched env)."""
        n_steps = self.horizon
        res = self.c.encoder_resolution_m[b]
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
            pad = np.repeat(self._src[:, :, :1], extra, axis=2)
            self._src = np.concatenate([self._src, pad], axis=2)
        self._dur[b] = 0.0
        self._dur[b, :, : dur.shape[1]] = dur
        self._src[b] = src[:, :1]
        self._src[b, :, : src.shape[1]] = src
        self._sens[b] = sens
        self._cmd[b] = 0.0
        self._enc_hist[b] = 0.0
        self._enc_hist[b, 0] = self.count[b] * res

    # ------------------------------------------------------------------- step
    def advance(self, v_cmd: Any) -> StepResult:
        """Apply the saturated command voltage(s) issued now; integrate one period.

        Returns :data:`StepResult` at the end of the period. Energies are over the
        period; ``peak_power_w`` is the largest ``|V_m I|`` inside it (exact: it is
        monotonic on each constant-voltage piece).
        """
        ops, c = self.ops, self.c
        k = self.k
        pieces = self._pieces(v_cmd)
        x, v = self.x, self.v
        x_start = x
        direction = self.direction
        ticks = 0.0
        e_el = e_cu = e_fr = 0.0
        peak = 0.0
        v_m = 0.0
        res = c.encoder_resolution_m
        single = self.single_channel
        for h, volts, decay in pieces:
            x, v, seg, direction = self._integrate(x, v, volts, h, decay, direction)
            e_el = e_el + seg[0]
            e_cu = e_cu + seg[1]
            e_fr = e_fr + seg[2]
            peak = ops.maximum(peak, seg[3])
            v_m = seg[4]
            ticks = ticks + seg[5]
        # End stops: the carriage stops dead at the travel limits.
        lo, hi = c.travel_min_m, c.travel_max_m
        hit = (x < lo) | (x > hi)
        x = ops.clip(x, lo, hi)
        v = ops.where(hit, 0.0, v)
        # v_m is the terminal voltage at the end of the period (after any current limit).
        current = (v_m - c.back_emf_v_s_m * v) * c.inv_resistance_s
        # Encoder.
        if single:
            count = self.count + ticks
        else:
            count = ops.floor(x / res + 0.5)
        if self.auto_home:
            sw = self._home_m
            crossed = (x_start - sw) * (x - sw) <= 0.0
            count = ops.where(crossed, ops.floor(x / res + 0.5), count)
        self.count = count
        self.direction = direction
        self.x, self.v = x, v
        k1 = k + 1
        if self._ring:
            self._g += 1
            self._enc_ring[self._g % self._ring_len] = count * res
        elif self.batched:
            self._enc_hist[self._bidx, k1] = count * res
        else:
            self._enc_hist[k1] = count * res
        self.k = k1
        return x, v, e_el, e_cu, e_fr, peak, current, hit

    def _pieces(self, v_cmd: Any) -> list[tuple[Any, Any, Any]]:
        """Record the command; the armature's constant-voltage pieces of this period,
        as ``(duration_s, volts, decay or None)``."""
        k = self.k
        if self._ring:
            g, n = self._g, self._ring_len
            ring = self._cmd_ring
            ring[g % n] = v_cmd
            return [(h, ring[(g - q) % n], decay) for h, q, decay in self._ring_pieces]
        if self.batched:
            bidx = self._bidx
            self._cmd[bidx, k] = v_cmd
            durs = self._dur[bidx, k].T
            srcs = self._src[bidx, k].T
            cmd = self._cmd
            return [
                (durs[p], np.where(srcs[p] >= 0, cmd[bidx, srcs[p]], 0.0), None)
                for p in range(len(durs))
            ]
        self._cmd[k] = v_cmd
        cmd = self._cmd
        return [
            (h, cmd[src] if src >= 0 else 0.0, None)
            for h, src in zip(self._dur[k], self._src[k], strict=True)
            if h > 0.0
        ]

    def _integrate(
        self, x: Any, v: Any, volts: Any, h: Any, decay: Any, direction: Any
    ) -> tuple[Any, Any, tuple[Any, Any, Any, Any, Any, Any], Any]:
        """Integrate one constant-command piece of length ``h``.

        Returns ``(x, v, (electrical_j, copper_j, friction_j, peak_w, terminal_v_end,
        encoder_ticks), direction)``; ``ticks`` are the single-channel encoder's counts.
        """
        ops, c = self.ops, self.c
        v_m, driven = drive(ops, c, volts)
        single = self.single_channel
        if single:
            direction = ops.where(volts != 0.0, ops.sign(volts), direction)
        if not self.batched and v == 0.0 and driven == 0.0:
            # At rest and not driven: the self-locking screw holds the carriage (no
            # drive, so no friction and no current either), exactly, whatever the
            # effects: nothing moves, no energy flows.
            if self._probe is not None:
                self._probe.append((h, 0.0, 0.0, x, 0.0, 0.0))
            return x, v, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), direction
        if self.use_substeps:
            x, v, seg = self._substeps(x, v, v_m, driven, h, direction if single else None)
            return x, v, seg, direction
        x0, v0 = x, v
        u = v_m - c.gravity_v * driven
        kbk = c.back_emf_v_s_m
        v_term = v_m
        if self.coast_when_off:
            # Open circuit inside the deadzone: no current, no back-EMF braking.
            k1 = ops.where(driven > 0.0, c.k1_v_s_m, c.k1_v_s_m - kbk)
            tau = c.tau_s * c.k1_v_s_m / k1
            x, v, v2 = free_segment(c, x0, v0, u, h, ops.exp(-h / tau), k1, tau)
            de_el, de_cu, de_fr = segment_energy(c, v_m, driven, x0, x, v0, v, v2, h)
            de_cu = de_cu * driven
            v_term = ops.where(driven > 0.0, v_m, kbk * v)
        else:
            if decay is None:
                decay = ops.exp(-h / c.tau_s)
            x, v, v2 = free_segment(c, x0, v0, u, h, decay)
            de_el, de_cu, de_fr = segment_energy(c, v_m, driven, x0, x, v0, v, v2, h)
        p_peak = (
            ops.maximum(abs(v_m * (v_m - kbk * v0)), abs(v_m * (v_m - kbk * v)))
            * c.inv_resistance_s
        )
        if self._probe is not None:
            self._probe.append((h, v0, ops.sign(v0) if v0 != 0.0 else ops.sign(v), x0, v_m, driven))
        dticks = 0.0
        if single:
            res = c.encoder_resolution_m
            xt = turning_position(ops, c, x0, v0, u, h, x)
            n_edges = abs(ops.floor(xt / res + 0.5) - ops.floor(x0 / res + 0.5)) + abs(
                ops.floor(x / res + 0.5) - ops.floor(xt / res + 0.5)
            )
            dticks = direction * n_edges
        return x, v, (de_el, de_cu, de_fr, p_peak, v_term, dticks), direction

    def _substeps(
        self, x: Any, v: Any, v_m: Any, driven: Any, h: Any, direction: Any
    ) -> tuple[Any, Any, tuple[Any, Any, Any, Any, Any, Any]]:
        """State-dependent effects: substeps of at most ``substep_s``, each exact for
        the friction (and the current-limit mode) held at its start."""
        ops, c = self.ops, self.c
        if self.batched:
            # Each copy takes the substeps its own single env would take.
            n_sub = np.maximum(1, np.ceil(h / self.substep_s - 1e-9))
            n_max = int(np.max(n_sub))
        else:
            n_sub = max(1, math.ceil(h / self.substep_s - 1e-9))
            n_max = n_sub
        hs_full = h / n_sub
        tau, k1 = c.tau_s, c.k1_v_s_m
        decay_free = ops.exp(-hs_full / tau)
        res = c.encoder_resolution_m
        kbk = c.back_emf_v_s_m
        friction = self.friction
        i_lim = self.current_limit_a
        if i_lim is not None:
            span = i_lim / c.inv_resistance_s  # R_a * I_max
            k1_lim = k1 - kbk  # velocity coefficient at constant current
            tau_lim = c.tau_s * k1 / k1_lim
        e_el = e_cu = e_fr = 0.0
        peak = 0.0
        ticks = 0.0
        v_term = v_m
        for i in range(n_max):
            if self.batched and n_max > 1:
                hs = np.where(i < n_sub, hs_full, 0.0)
                decay = np.where(i < n_sub, decay_free, 1.0)
            else:
                hs, decay = hs_full, decay_free
            x0, v0 = x, v
            if self.coast_when_off:
                k1_off = ops.where(driven > 0.0, k1, k1 - kbk)
                tau_off = tau * k1 / k1_off
                decay = ops.where(driven > 0.0, decay, ops.exp(-hs / tau_off))
            else:
                k1_off, tau_off = k1, tau
            if i_lim is None:
                drive_v, k1_i, tau_i, active = v_m - c.gravity_v * driven, k1_off, tau_off, False
            else:
                over = v_m - kbk * v0
                active = abs(over) > span
                if self.coast_when_off:
                    active = active & (driven > 0.0)  # an open motor draws no current
                sgn = ops.sign(over)
                drive_v = ops.where(active, sgn * span, v_m) - c.gravity_v * driven
                k1_i = ops.where(active, k1_lim, k1_off)
                tau_i = ops.where(active, tau_lim, tau_off)
                decay = ops.where(active, ops.exp(-hs / tau_lim), decay)
            if friction is None:
                x, v, v2 = free_segment(c, x0, v0, drive_v, hs, decay, k1_i, tau_i)
                work = 0.0
                xt = x
                if direction is not None and i_lim is None:
                    # (With a current limit the substeps are short enough that a turn
                    # inside one, at near-zero speed, moves the carriage far below a count.)
                    xt = turning_position(ops, c, x0, v0, drive_v, hs, x)
            else:
                x, v, v2, work, moving = friction_substep(
                    ops, c, x0, v0, drive_v, hs, decay, friction, k1_i, tau_i
                )
                xt = x
            de_el, de_cu, de_fr = segment_energy(c, v_m, driven, x0, x, v0, v, v2, hs, work)
            p_peak = (
                ops.maximum(abs(v_m * (v_m - kbk * v0)), abs(v_m * (v_m - kbk * v)))
                * c.inv_resistance_s
            )
            v_term = v_m
            if i_lim is not None:
                # Constant current sgn * I_max: V = (K_b/K) v + sgn R_a I_max.
                dx = x - x0
                lim_el = sgn * i_lim * kbk * dx + i_lim * span * hs
                lim_cu = i_lim * span * hs
                de_el = ops.where(active, lim_el, de_el)
                de_cu = ops.where(active, lim_cu, de_cu)
                lim_peak = i_lim * ops.maximum(
                    abs(kbk * v0 + sgn * span), abs(kbk * v + sgn * span)
                )
                p_peak = ops.where(active, lim_peak, p_peak)
                v_term = ops.where(active, kbk * v + sgn * span, v_m)
            if self.coast_when_off:
                de_cu = ops.where(driven > 0.0, de_cu, 0.0)
                v_term = ops.where(driven > 0.0, v_term, kbk * v)
            e_el, e_cu, e_fr = e_el + de_el, e_cu + de_cu, e_fr + de_fr
            peak = ops.maximum(peak, p_peak)
            if self._probe is not None:
                if friction is None:
                    moving = ops.sign(v0) if v0 != 0.0 else ops.sign(v)
                # The terminal voltage (in the limited mode it follows the back-EMF,
                # at the substep's mean speed): K2 v' + K1 v = V - K3g holds in both.
                vm_eff = (
                    v_m
                    if i_lim is None
                    else ops.where(active, kbk * 0.5 * (v0 + v) + sgn * span, v_m)
                )
                self._probe.append((hs, v0, moving, x0, vm_eff, driven))
            if direction is not None:
                n_edges = abs(ops.floor(xt / res + 0.5) - ops.floor(x0 / res + 0.5)) + abs(
                    ops.floor(x / res + 0.5) - ops.floor(xt / res + 0.5)
                )
                ticks = ticks + direction * n_edges
        return x, v, (e_el, e_cu, e_fr, peak, v_term, ticks)

    def replay(
        self,
        u_v: np.ndarray,
        *,
        x0_m: float = 0.0,
        x_meas_m: np.ndarray | None = None,
        anchors: np.ndarray | None = None,
    ) -> Replay:
        """Scalar back-end: drive the axis with a recorded input, one sample per period.

        ``u_v[k]`` is the command issued at ``t_k`` (saturated to the supply here); the
        links and effects act as in every env step (this is :meth:`advance`, the env's
        own code path). At the sample indices ``anchors`` the position is set to the
        measured ``x_meas_m`` (the velocity carries on): the identification compares
        the travel over windows that start where the record says the carriage is.
        Starts at rest at ``x0_m``. Returns a :class:`Replay`.
        """
        if self.batched:
            raise RuntimeError("replay() is for the scalar back-end")
        u = np.clip(np.asarray(u_v, dtype=np.float64), -self.c.supply_v, self.c.supply_v)
        n = int(u.size)
        self.reset(n, Streams(np.random.default_rng(0)).fresh(), x0_m)
        at = np.zeros(n, dtype=bool)
        if anchors is not None:
            if x_meas_m is None:
                raise ValueError("anchors need x_meas_m")
            at[np.asarray(anchors, dtype=np.int64)[np.asarray(anchors) < n]] = True
        xm = [] if x_meas_m is None else np.asarray(x_meas_m, dtype=np.float64).tolist()
        xs = np.empty(n + 1)
        vs = np.empty(n + 1)
        starts = np.empty(n + 1, dtype=np.int64)
        self._probe = probe = []
        try:
            for k, (uk, ak) in enumerate(zip(u.tolist(), at.tolist(), strict=True)):
                xs[k], vs[k] = self.x, self.v  # where the model arrives at t_k
                if ak:
                    self.x = xm[k]
                starts[k] = len(probe)
                self.advance(uk)
        finally:
            self._probe = None
        xs[n], vs[n] = self.x, self.v
        starts[n] = len(probe)
        arr = np.array(probe, dtype=np.float64).reshape(-1, 6)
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
        )

    def encoder_reading(self) -> Any:
        """The reading the controller sees now (newest arrived through the sensor link)."""
        if self._ring:
            return self._enc_ring[(self._g - self._sensor_lag) % self._ring_len]
        if self.batched:
            return self._enc_hist[self._bidx, self._sens[self._bidx, self.k]]
        return self._enc_hist[self._sens[self.k]]

    def home(self, volts: float, max_time_s: float = 30.0) -> float:
        """Scalar back-end: the paper's calibration run ([1]: "calibrated to remove any
        cumulative error").

        Drives the carriage at ``volts`` towards the home switch with the motor
        driver's local loop (no links; the same plant and effects as every step), in
        1 ms pieces, until the switch trips. There the count is set to the switch's
        position and the motor is braked at 0 V; the encoder counts the braking travel
        (about tau * v, a few counts) as usual. Returns the run's duration (s); the
        episode's clock does not move.
        """
        if self.batched:
            raise RuntimeError("home() is for the scalar back-end")
        c, p = self.c, self.params[0]
        sw = p.home_switch_m
        if not c.deadzone_v <= abs(volts) <= c.supply_v:
            raise ValueError(
                f"homing voltage must be in [{c.deadzone_v}, {c.supply_v}] V (beyond the "
                f"deadzone, within the supply), got {volts}"
            )
        towards = 1.0 if self.x < sw else -1.0
        volts = towards * abs(volts)
        h = 1e-3
        res = c.encoder_resolution_m
        t = 0.0
        x, v, direction = self.x, self.v, self.direction
        while (x - sw) * towards < 0.0:
            if t > max_time_s:
                raise RuntimeError(f"home switch not reached within {max_time_s} s")
            x, v, _, direction = self._integrate(x, v, volts, h, None, direction)
            t += h
        count = math.floor(sw / res + 0.5)
        x_trip = x
        for _ in range(100):  # brake for 0.1 s (> 20 tau): at rest, self-locked
            x, v, seg, direction = self._integrate(x, v, 0.0, h, None, direction)
            count += seg[5]
            t += h
        if not self.single_channel:
            count += math.floor(x / res + 0.5) - math.floor(x_trip / res + 0.5)
        # After 0.1 s of braking the speed is below exp(-20) of its start: at rest, and
        # the self-locking screw holds it there.
        self.x, self.v, self.direction = x, 0.0, direction
        self.count = count
        self._enc_hist[self.k] = self.count * res
        return t
