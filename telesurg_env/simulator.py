"""Lead-screw axes with their control-loop links and encoder, stepped per control period.

Two stepping engines over the one compiled kernel (:mod:`telesurg_env.plant`):
:class:`AxisSimulator`, one axis in floats (the single-axis and 4-DOF envs:
:func:`telesurg_env.plant.step_one` per period; a recorded input replayed through the
same period, :meth:`AxisSimulator.replay`: :func:`telesurg_env.plant.replay`), and
:class:`BatchedAxisSimulator`, N axes in arrays (the batched env:
:func:`telesurg_env.plant.step_many`, or ``step_many_fixed`` over ring buffers when the
links are fixed). Both return a :class:`StepResult` and share the parameter, effect and
link handling. This module holds the state and the links, and turns parameters and
effect plug-ins into the rows the compiled code reads. What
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
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, NamedTuple

import numba
import numpy as np

from telesurg_env import plant
from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived, piecewise_schedule
from telesurg_env.effects import Effect
from telesurg_env.params import AxisParams
from telesurg_env.sensors import ENCODER_MODES, encoder_count
from telesurg_env.streams import Streams

__all__ = ["AxisSimulator", "BatchedAxisSimulator", "Replay", "StepResult", "on_threads"]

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
    of them, the first the start), ``reading`` the encoder's. The other arrays hold one
    entry per constant-input piece or friction substep the integrator took, in time
    order: ``sample`` is the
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
    #: The encoder's reading at each sample time (re-counted at each anchor).
    reading: np.ndarray
    #: Whether that encoder is the single-channel one (its reading then departs from
    #: ``x`` wherever the carriage coasts on after the command reversed).
    single_channel: bool
    #: The first piece of each period (``n + 1``: the last one past the end).
    starts: np.ndarray
    #: The kernel's record, one column per piece or substep (see
    #: :func:`telesurg_env.plant._record`): shape ``(8, pieces)``, so that each quantity
    #: below (a row) is contiguous for the identification's column arithmetic.
    probe: np.ndarray
    #: Where a replay given a ``budget`` stopped (the sample index; ``None``: it ran to
    #: the end). A stopped replay holds its first ``stopped_at`` periods only.
    stopped_at: int | None = None

    @cached_property
    def sample(self) -> np.ndarray:
        return np.repeat(np.arange(self.starts.size - 1), np.diff(self.starts))

    @cached_property
    def speed_m_s(self) -> np.ndarray:
        return np.abs(self.probe[1])

    # The record's other quantities, as views of its rows (in plant._record's order).
    h_s = property(lambda self: self.probe[0])
    moving = property(lambda self: self.probe[2])
    x_m = property(lambda self: self.probe[3])
    drive_v = property(lambda self: self.probe[4])
    driven = property(lambda self: self.probe[5])
    weight = property(lambda self: self.probe[6])
    back_v = property(lambda self: self.probe[7])

    @cached_property
    def _period_s(self) -> np.ndarray:
        """Length of each period (the sum of its pieces), computed once."""
        return _period_sums(self.starts, self.h_s, np.ones(1), False)

    def per_sample(self, values: np.ndarray) -> np.ndarray:
        """Time-weighted mean over each period of a per-piece quantity (NaN over a
        skipped period, which has no pieces)."""
        values = np.asarray(values, dtype=np.float64)
        if values.shape != self.h_s.shape:
            raise ValueError(
                f"per_sample needs one value per piece, shape {self.h_s.shape}; got {values.shape}"
            )
        return _period_sums(self.starts, self.h_s, values, True) / self._period_s


@numba.njit(cache=True)
def _period_sums(
    starts: np.ndarray, h: np.ndarray, values: np.ndarray, weighted: bool
) -> np.ndarray:
    """Per period ``k``, the sum of ``h * values`` (``h`` alone unless ``weighted``)
    over its pieces ``starts[k]:starts[k + 1]``, in their order: what
    ``np.bincount(sample, weights=h * values)`` sums, to the bit, without the per-piece
    product and period index arrays."""
    n = starts.size - 1
    out = np.zeros(n)
    for k in range(n):
        acc = 0.0
        for r in range(starts[k], starts[k + 1]):
            acc += h[r] * values[r] if weighted else h[r]
        out[k] = acc
    return out


class _AxisLinks:
    """What a scalar and a batched axis share: the compiled rows, the effects and the
    control-loop links (validated once), and the drawing of one episode's links.

    Not used directly: :class:`AxisSimulator` (one axis, floats) and
    :class:`BatchedAxisSimulator` (N axes, arrays) build on it.
    """

    def __init__(
        self,
        params: tuple[AxisParams, ...],
        *,
        dt: float,
        effects: Sequence[Effect],
        encoder: str,
        actuation: LinkParams | None,
        sensor: LinkParams | None,
        substep_s: float,
        auto_home: bool,
    ) -> None:
        if encoder not in ENCODER_MODES:
            raise ValueError(f"encoder must be one of {ENCODER_MODES}, got {encoder!r}")
        self.params = params
        self.n = len(params)
        rows = np.array([plant.constants(p) for p in params])
        #: The axes' constants (:func:`telesurg_env.plant.constants`): one row per axis.
        self._c_rows = rows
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

    def _draw_links(
        self, n_steps: int, rngs: dict[str, np.random.Generator]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One axis's links over ``n_steps`` periods: the armature's pieces
        ``(durations, sources)`` and, per sample, the newest reading that has arrived."""
        dt = self.dt
        sends = np.arange(n_steps) * dt
        samples = np.arange(n_steps + 1) * dt
        act = draw_arrivals(sends, self.actuation, rngs["actuation_jitter"], rngs["actuation_loss"])
        sen = draw_arrivals(samples, self.sensor, rngs["sensor_jitter"], rngs["sensor_loss"])
        durations, sources = piecewise_schedule(act, dt, n_steps)
        sens_src = newest_arrived(sen, samples, _TIME_TOL * dt)
        return durations, sources, np.maximum(sens_src, 0)


class AxisSimulator(_AxisLinks):
    """One axis of the lead-screw plant, with its links: floats in, floats out.

    The single-axis and 4-DOF envs step it (:func:`telesurg_env.plant.step_one`), the
    identification replays recordings through it (:meth:`replay`), and :meth:`home`
    runs the paper's calibration. N axes at once: :class:`BatchedAxisSimulator`.

    Parameters
    ----------
    params : AxisParams
        The axis.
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
        params: AxisParams,
        *,
        dt: float,
        effects: Sequence[Effect] = (),
        encoder: str = "quadrature",
        actuation: LinkParams | None = None,
        sensor: LinkParams | None = None,
        substep_s: float = 2.5e-4,
        auto_home: bool = False,
    ) -> None:
        if not isinstance(params, AxisParams):
            raise TypeError(
                "params must be one AxisParams (for N axes use BatchedAxisSimulator), "
                f"got {type(params).__name__}"
            )
        super().__init__(
            (params,),
            dt=dt,
            effects=effects,
            encoder=encoder,
            actuation=actuation,
            sensor=sensor,
            substep_s=substep_s,
            auto_home=auto_home,
        )
        self._c = self._c_rows[0]
        self.supply_v = float(self._c[plant.C_SUPPLY])
        self.resolution_m = float(self._c[plant.C_RESOLUTION])
        # Encoder-edge chatter (EncoderChatter): bounces per period while the carriage
        # rests with the PWM on, each two counts in the command's direction; only the
        # single-channel encoder sees them (quadrature counts a bounce +1 -1).
        chatter = [e for e in self.effects if e.chatter_rate_hz > 0]
        self._chatter_per_period = sum(e.chatter_rate_hz for e in chatter) * self.dt
        self._chatter_still_m_s = min((e.still_speed_m_s for e in chatter), default=0.0)
        self._chatter_on = bool(chatter) and self.single_channel
        self._chatter_rng: np.random.Generator | None = None

    # ------------------------------------------------------------------ reset
    def _set_links(self, n_steps: int, rngs: dict[str, np.random.Generator]) -> None:
        self._dur, self._src, sens = self._draw_links(n_steps, rngs)
        self._sens = sens.tolist()

    def reset(self, n_steps: int, rngs: dict[str, np.random.Generator], x0_m: float = 0.0) -> None:
        """Start an episode of ``n_steps`` periods at rest at ``x0_m``, encoder homed.

        ``rngs``: the episode's random streams (:class:`~telesurg_env.streams.Streams`
        ``.fresh()``); only the links' jitter and loss draw from them.
        """
        self.horizon = int(n_steps)
        self._set_links(n_steps, rngs)
        self._cmd = np.zeros(n_steps + 1)
        self._enc_hist = np.zeros(n_steps + 1)
        self.x, self.v = float(x0_m), 0.0
        self.k = 0
        self.direction = 1.0
        self.count = float(encoder_count(self.x, self.resolution_m))
        self._enc_hist[0] = self.count * self.resolution_m
        if self._chatter_on:
            self._chatter_rng = rngs["encoder_chatter"]

    def extend(self, n_steps: int, rngs: dict[str, np.random.Generator]) -> None:
        """Lengthen the running episode to ``n_steps`` periods.

        ``rngs`` must be the episode's streams replayed from their start: the schedules
        are redrawn for the longer horizon and their first part is unchanged.
        """
        extra = n_steps - self.horizon
        self._set_links(n_steps, rngs)
        self._cmd = np.concatenate([self._cmd, np.zeros(extra)])
        self._enc_hist = np.concatenate([self._enc_hist, np.zeros(extra)])
        self.horizon = int(n_steps)

    # ------------------------------------------------------------------- step
    def advance(self, v_cmd: float) -> StepResult:
        """Apply the saturated command voltage issued now; integrate one period
        (:func:`telesurg_env.plant.step_one`)."""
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

    def _chatter(self, direction: float) -> None:
        """Add this period's chatter bounces to the single-channel count."""
        assert self._chatter_rng is not None
        bounces = int(self._chatter_rng.poisson(self._chatter_per_period))
        if bounces:
            self.count += 2.0 * bounces * direction
            self._enc_hist[self.k] = self.count * self.resolution_m

    def encoder_reading(self) -> float:
        """The reading the controller sees now (newest arrived through the sensor link)."""
        return self._enc_hist[self._sens[self.k]]

    def replay(
        self,
        u_v: np.ndarray,
        *,
        x0_m: float = 0.0,
        x_meas_m: np.ndarray | None = None,
        anchors: np.ndarray | None = None,
        skip: np.ndarray | None = None,
        windows: np.ndarray | None = None,
        budget: float = math.inf,
        power: float = 2.0,
    ) -> Replay:
        """Drive the axis with a recorded input, one sample per period.

        ``u_v[k]`` is the command issued at ``t_k`` (saturated to the supply here); the
        links and effects act as in every env step (:func:`telesurg_env.plant.replay`
        runs the env's own period). At the sample indices ``anchors`` the position is
        set to the measured ``x_meas_m`` (the velocity carries on): the identification
        compares the travel over windows that start where the record says the carriage
        is. Starts at rest at ``x0_m``. Periods where the boolean ``skip`` is set are
        not simulated (the state is held; see :func:`telesurg_env.plant.replay`).
        Returns a :class:`Replay`.

        With ``windows`` (rows of start and end sample indices, the ends increasing)
        and a finite ``budget`` (m^power), the replay stops at the first window end
        where the error of its travel over the windows so far, ``|d| ** power`` summed
        (``power`` in [1, 2]; 2: squared errors, 1: absolute), exceeds ``budget``: ``d = (x[end] -
        x_meas_m[start]) - (x_meas_m[end] - x_meas_m[start])``, with ``x`` read the
        encoder's way (the position, or a single-channel encoder's count). A caller
        that only needs to know whether a model beats a score does not simulate the
        rest of a record that already lost (see :attr:`Replay.stopped_at`). The
        periods it simulates are those of the whole replay, to the bit.
        """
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
        if skip is None:
            skip_k = np.zeros(n, dtype=bool)
        else:
            skip_k = np.asarray(skip, dtype=bool)
            if skip_k.shape != (n,):
                raise ValueError(f"skip must have one entry per sample ({n}), got {skip_k.shape}")
        if not budget >= 0.0:  # (NaN too)
            raise ValueError(f"budget must be >= 0 (m^power; inf: never stop), got {budget}")
        if isinstance(power, bool) or not isinstance(power, numbers.Real) or not 1 <= power <= 2:
            raise ValueError(
                f"power must be a number in [1, 2] (1: absolute, 2: squared errors), got {power!r}"
            )
        if windows is None or budget == math.inf:
            ends, origin, target = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
            budget = math.inf  # (nothing to check: never stop)
        else:
            if x_meas_m is None:
                raise ValueError("windows need x_meas_m")
            w = np.asarray(windows)
            if w.ndim != 2 or w.shape[1] != 2 or (w.size and w.dtype.kind not in "iu"):
                raise ValueError(
                    "windows must be an integer array of (start, end) sample index rows, "
                    f"shape (k, 2); got {w.dtype} of shape {w.shape}"
                )
            w = w.astype(np.int64)
            x_meas = np.asarray(x_meas_m, dtype=np.float64)
            if w.size and (
                np.any(np.diff(w[:, 1]) <= 0)
                or np.any(w < 0)
                or np.any(w[:, 0] > w[:, 1])
                or int(w.max()) >= x_meas.size
            ):
                raise ValueError(
                    "windows must be sample indices into x_meas_m "
                    f"(0 to {x_meas.size - 1}) with start <= end and increasing ends"
                )
            w = w[w[:, 1] < n]  # (the replay cannot stop after its last period)
            # (Contiguous, as the unchecked case's: one compiled replay serves both.)
            ends = np.ascontiguousarray(w[:, 1])
            origin, target = x_meas[w[:, 0]], x_meas[w[:, 1]]
        per_period = dur.shape[1]
        if self.use_substeps:
            per_period += math.ceil(self.dt / self.substep_s) + 1
        xs, vs, reading, starts, arr, stop = plant.replay(
            self._c,
            self._e,
            float(x0_m),
            u,
            at,
            np.ascontiguousarray(xm),
            dur,
            src,
            n * per_period,
            skip_k,
            ends,
            origin,
            target,
            float(budget),
            float(power),
            self.single_channel,
        )
        stopped = stop < n
        if stopped:
            xs, vs, reading, starts = (
                xs[: stop + 1],
                vs[: stop + 1],
                reading[: stop + 1],
                starts[: stop + 1],
            )
        return Replay(
            x=xs,
            v=vs,
            reading=reading,
            single_channel=self.single_channel,
            starts=starts,
            probe=arr,
            stopped_at=stop if stopped else None,
        )

    def home(self, volts: float, max_time_s: float = 30.0) -> float:
        """The paper's calibration run ([1]: "calibrated to remove any cumulative
        error").

        Drives the carriage at ``volts`` towards the home switch with the motor
        driver's local loop (no links; the same plant and effects as every step), in
        1 ms pieces, until the switch trips. There the count is set to the switch's
        position and the motor is braked at 0 V; the encoder counts the braking travel
        (about tau * v, a few counts) as usual. Returns the run's duration (s); the
        episode's clock does not move.
        """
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
        count = float(encoder_count(sw, res))
        x_trip = x
        for _ in range(100):  # brake for 0.1 s (> 20 tau): at rest, self-locked
            x, v, ticks, direction = plant.piece(c, e, x, v, 0.0, h, direction)
            count += ticks
            t += h
        if not self.single_channel:
            count += float(encoder_count(x, res) - encoder_count(x_trip, res))
        # After 0.1 s of braking the speed is below exp(-20) of its start: at rest, and
        # the self-locking screw holds it there.
        self.x, self.v, self.direction = x, 0.0, direction
        self.count = count
        self._enc_hist[self.k] = self.count * res
        return t


def on_threads(threads: int, run: Any, *args: Any) -> Any:
    """``run(*args, threads)`` with numba's thread count set to ``threads`` for the
    call and restored after it (a compiled ``prange`` over ``threads`` chunks then has
    one thread per chunk, whatever the caller's setting)."""
    outer = numba.get_num_threads()
    if outer == threads:
        return run(*args, threads)
    numba.set_num_threads(threads)
    try:
        return run(*args, threads)
    finally:
        numba.set_num_threads(outer)


class BatchedAxisSimulator(_AxisLinks):
    """N axes of the lead-screw plant, with their links: arrays in, arrays out.

    The batched env (N copies of one axis) steps it; each axis may have its own
    parameters. With random links (jitter, loss) every axis has its own link tables
    (:func:`telesurg_env.plant.step_many`); with fixed links every axis sees the same
    split of each period, so commands and readings live in ring buffers indexed by a
    global step counter and no table is drawn (:func:`telesurg_env.plant.step_many_fixed`).

    Parameters
    ----------
    params : sequence of AxisParams
        One entry per simulated axis.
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
    threads : int
        Threads the compiled step splits the axes over (numba's ``prange``; 1 to
        ``numba.config.NUMBA_NUM_THREADS``, default 1). More help only on idle cores:
        on a machine whose cores are busy, the threads wait for each other.
    """

    def __init__(
        self,
        params: Sequence[AxisParams],
        *,
        dt: float,
        effects: Sequence[Effect] = (),
        encoder: str = "quadrature",
        actuation: LinkParams | None = None,
        sensor: LinkParams | None = None,
        substep_s: float = 2.5e-4,
        auto_home: bool = False,
        threads: int = 1,
    ) -> None:
        most = int(numba.config.NUMBA_NUM_THREADS)
        if isinstance(threads, bool) or not isinstance(threads, int) or not 1 <= threads <= most:
            raise ValueError(f"threads must be an int in [1, {most}], got {threads!r}")
        self.threads = threads
        if isinstance(params, AxisParams):
            raise TypeError(
                "params must be a sequence of AxisParams (for one axis use AxisSimulator)"
            )
        axes = tuple(params)
        if not axes or not all(isinstance(p, AxisParams) for p in axes):
            raise TypeError("params must be a non-empty sequence of AxisParams")
        if any(e.chatter_rate_hz > 0 for e in effects):
            raise ValueError(
                "effect 'encoder_chatter' is supported only by the single-axis simulator "
                "(TeleSurg/LeadScrew-v0 and TeleSurg/Arm4DOF-v0), not by the batched env"
            )
        super().__init__(
            axes,
            dt=dt,
            effects=effects,
            encoder=encoder,
            actuation=actuation,
            sensor=sensor,
            substep_s=substep_s,
            auto_home=auto_home,
        )
        self.supply_v = self._c_rows[:, plant.C_SUPPLY]
        self.resolution_m = self._c_rows[:, plant.C_RESOLUTION]
        self._bidx = np.arange(self.n)
        self._ring = self.actuation.is_fixed and self.sensor.is_fixed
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
    def allocate(self, n_steps: int) -> None:
        """Allocate the N axes' episode buffers (no random draws)."""
        self.horizon = int(n_steps)
        n = self.n
        if self._ring:
            self._cmd_ring = np.zeros((self._ring_len, n))
            self._enc_ring = np.zeros((self._ring_len, n))
        else:
            self._dur = np.zeros((n, n_steps, 1))
            self._src = np.full((n, n_steps, 1), -1, dtype=np.int64)
            self._sens = np.zeros((n, n_steps + 1), dtype=np.int64)
            self._cmd = np.zeros((n, n_steps + 1))
            self._enc_hist = np.zeros((n, n_steps + 1))
        self.x = np.zeros(n)
        self.v = np.zeros(n)
        self.k = np.zeros(n, dtype=np.int64)
        self.direction = np.ones(n)
        self.count = np.zeros(n)

    def reset(
        self,
        n_steps: int,
        rngs: Sequence[dict[str, np.random.Generator]],
        x0_m: float | np.ndarray = 0.0,
    ) -> None:
        """Start an episode of ``n_steps`` periods for every axis, at rest at ``x0_m``
        (a float or one per axis), encoders homed. ``rngs``: one dict of streams per
        axis (:class:`~telesurg_env.streams.Streams` ``.fresh()``)."""
        rng_list = list(rngs)
        if len(rng_list) != self.n:
            raise ValueError(f"rngs must hold one dict per axis ({self.n}), got {len(rng_list)}")
        self.allocate(n_steps)
        x0 = np.broadcast_to(np.asarray(x0_m, dtype=np.float64), (self.n,))
        for b in range(self.n):
            self.reset_one(b, rng_list[b], float(x0[b]))

    def reset_many(
        self,
        rows: np.ndarray,
        rngs: Sequence[dict[str, np.random.Generator]],
        x0_m: float = 0.0,
    ) -> None:
        """Restart the axes ``rows`` (``rngs``: one dict of streams each) at rest at
        ``x0_m``: together when the links are fixed (nothing drawn), else one by one."""
        if not self._ring:
            for b, r in zip(rows, rngs, strict=True):
                self.reset_one(int(b), r, x0_m)
            return
        res = self.resolution_m[rows]
        self.x[rows] = x0_m
        self.v[rows] = 0.0
        self.k[rows] = 0
        self.direction[rows] = 1.0
        self.count[rows] = encoder_count(np.full(len(rows), float(x0_m)), res)
        self._cmd_ring[:, rows] = 0.0
        self._enc_ring[:, rows] = self.count[rows] * res

    def reset_one(self, b: int, rngs: dict[str, np.random.Generator], x0_m: float = 0.0) -> None:
        """Restart axis ``b`` (autoreset of one batched env) at rest at ``x0_m``."""
        res = self.resolution_m[b]
        self.x[b] = x0_m
        self.v[b] = 0.0
        self.k[b] = 0
        self.direction[b] = 1.0
        self.count[b] = encoder_count(x0_m, res)
        if self._ring:
            self._cmd_ring[:, b] = 0.0
            self._enc_ring[:, b] = self.count[b] * res
            return
        n_steps = self.horizon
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
    def advance(self, v_cmd: float | np.ndarray) -> StepResult:
        """Apply the saturated command voltages issued now (a float or one per axis);
        integrate one period of every axis."""
        volts = v_cmd
        if not (
            type(volts) is np.ndarray
            and volts.shape == (self.n,)
            and volts.dtype == np.float64
            and volts.flags.c_contiguous
        ):
            volts = np.ascontiguousarray(
                np.broadcast_to(np.asarray(v_cmd, dtype=np.float64), (self.n,))
            )
        # A new block each period, one row per quantity: its rows are the result's
        # arrays, never overwritten by a later period.
        out = np.empty((8, self.n))
        if self.threads == 1:
            self._step(volts, out)
        else:
            on_threads(self.threads, self._step, volts, out)
        if self._ring:
            self._g += 1
            self.k += 1
        return StepResult(out[0], out[1], out[2], out[3], out[4], out[5], out[6], out[7] > 0.0)

    @property
    def fused(self) -> bool:
        """Whether a caller may run this step's kernel itself (:meth:`fused_args`):
        the links are fixed, so every axis's period is :func:`telesurg_env.plant.
        fixed_axes` over the ring buffers."""
        return self._ring

    def fused_args(self) -> tuple[Any, ...]:
        """The arrays of :func:`telesurg_env.plant.fixed_axes` for this step (``c, e, x,
        v, direction, count, g, hs, lags, cmd_ring, enc_ring``), the step counters ``k``
        and the row of ``enc_ring`` the controller reads after it: for a compiled
        caller that steps the axes and reads their results in one pass (the batched
        env), which then calls :meth:`fused_done`. Only when :attr:`fused`."""
        g = self._g
        return (
            self._c_rows,
            self._e,
            self.x,
            self.v,
            self.direction,
            self.count,
            g,
            self._ring_h,
            self._ring_lag,
            self._cmd_ring,
            self._enc_ring,
            self.k,
            (g + 1 - self._sensor_lag) % self._ring_len,
        )

    def fused_done(self) -> None:
        """A fused caller has run one period of every axis (and counted ``k``)."""
        self._g += 1

    def _step(self, volts: np.ndarray, out: np.ndarray, threads: int = 1) -> None:
        """One period of every axis, through the compiled kernel: in this thread, or
        split over ``threads``."""
        if self._ring:
            args = (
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
            if threads == 1:
                plant.step_many_fixed(*args)
            else:
                plant.step_many_fixed_threads(*args, threads)
            return
        args = (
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
        if threads == 1:
            plant.step_many(*args)
        else:
            plant.step_many_threads(*args, threads)

    def encoder_reading(self) -> np.ndarray:
        """The readings the controller sees now (newest arrived through the sensor link)."""
        if self._ring:
            return self._enc_ring[(self._g - self._sensor_lag) % self._ring_len]
        return self._enc_hist[self._bidx, self._sens[self._bidx, self.k]]

    def hold(self, mask: np.ndarray, x_m: np.ndarray, count: np.ndarray) -> None:
        """Put the axes in ``mask`` back at rest at step 0, at ``x_m`` with encoder
        ``count`` (a batched env's copies that restarted this step and ignore it)."""
        self.x[mask], self.count[mask] = x_m, count
        self.v[mask] = 0.0
        self.k[mask] = 0
        self.direction[mask] = 1.0
