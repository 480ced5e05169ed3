"""Batched single-axis env: N copies of ``TeleSurg/LeadScrew-v0`` stepped as arrays."""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import prange

from telesurg_env import plant
from telesurg_env.command import command_traces
from telesurg_env.config import AXIS_CONFIG_KEYS, AxisConfig, check_unknown
from telesurg_env.observation import (
    ENCODER,
    ERROR,
    HISTORY_START,
    M_PER_MM,
    MM_PER_M,
    POSITION_BOUND_MM,
    REFERENCE,
    ObservationLayout,
)
from telesurg_env.simulator import BatchedAxisSimulator, on_threads
from telesurg_env.streams import Streams, fresh_many

__all__ = ["INFO_KEYS", "LeadScrewVectorEnv"]

#: The ``info`` keys of a step and a reset (the single env's), each with its ``_key`` mask.
INFO_KEYS = (
    "true_position_m",
    "true_velocity_m_s",
    "true_error_m",
    "received_error_m",
    "surgeon_position_m",
    "received_reference_m",
    "voltage_v",
    "current_a",
    "power_w",
    "peak_power_w",
    "energy_j",
    "copper_loss_j",
    "friction_loss_j",
    "time_s",
)

#: The ``info`` entries that are zero at an episode's start (nothing driven yet).
_AT_REST_KEYS = (
    "voltage_v",
    "current_a",
    "power_w",
    "peak_power_w",
    "energy_j",
    "copper_loss_j",
    "friction_loss_j",
)


@numba.njit(cache=True)
def _fill_obs(
    obs: np.ndarray,
    encoder_m: np.ndarray,
    received_mm: np.ndarray,
    at: np.ndarray,
    hist: int,
    stride: int,
    last_action: np.ndarray,
) -> None:
    """Each copy's observation (:mod:`telesurg_env.observation`'s layout, as the single
    env builds it): ``at[b]`` is copy ``b``'s index in the flat received trace, whose
    consecutive steps are ``stride`` apart."""
    _obs_rows(0, obs.shape[0], obs, encoder_m, received_mm, at, hist, stride, last_action)


@numba.njit(cache=True)
def _obs_rows(
    first: int,
    stop: int,
    obs: np.ndarray,
    encoder_m: np.ndarray,
    received_mm: np.ndarray,
    at: np.ndarray,
    hist: int,
    stride: int,
    last_action: np.ndarray,
) -> None:
    """Copies ``first`` to ``stop - 1`` of :func:`_fill_obs`."""
    bound = POSITION_BOUND_MM
    for b in range(first, stop):
        enc_mm = min(max(encoder_m[b] * MM_PER_M, -bound), bound)
        ref = received_mm[at[b]]
        obs[b, ENCODER] = enc_mm
        obs[b, REFERENCE] = ref
        obs[b, ERROR] = ref - enc_mm
        for j in range(hist):
            obs[b, HISTORY_START + j] = received_mm[at[b] - (1 + j) * stride]
        obs[b, HISTORY_START + hist] = last_action[b]


@numba.njit(cache=True)
def _take_actions(actions: np.ndarray, supply_v: float, a: np.ndarray, volts: np.ndarray) -> bool:
    """``a``: the actions clipped to [-1, 1]; ``volts``: ``a`` times the supply. False
    (and nothing written) if any action is not finite."""
    for b in range(actions.size):
        if not np.isfinite(actions[b]):
            return False
    for b in range(actions.size):
        a[b] = min(max(np.float64(actions[b]), -1.0), 1.0)
        volts[b] = a[b] * supply_v
    return True


#: Rows of the block :func:`_fill_step` writes.
_SURGEON, _RECEIVED, _TRUE_ERROR, _RECEIVED_ERROR, _POWER, _REWARD, _TIME = range(7)


@numba.njit(cache=True)
def _step_rows(
    first: int,
    stop: int,
    x: np.ndarray,
    electrical_j: np.ndarray,
    k: np.ndarray,
    row: np.ndarray,
    surgeon_m: np.ndarray,
    received_mm: np.ndarray,
    dt: float,
    inv_dt: float,
    inv_err2: float,
    power_w: float,
    use_surgeon: bool,
    horizon: int,
    encoder_m: np.ndarray,
    hist: int,
    stride: int,
    last_action: np.ndarray,
    hit: np.ndarray,
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
    at: np.ndarray,
) -> bool:
    """Copies ``first`` to ``stop - 1`` of :func:`_fill_step` (``at``: scratch of N)."""
    any_done = False
    for b in range(first, stop):
        at[b] = row[b] + k[b] * stride
        surgeon = surgeon_m[at[b]]
        received = received_mm[at[b]] * M_PER_MM
        err = surgeon - x[b]
        rec_err = received - x[b]
        e = err if use_surgeon else rec_err
        power = electrical_j[b] / dt  # as the single env divides (the same bits)
        block[_SURGEON, b] = surgeon
        block[_RECEIVED, b] = received
        block[_TRUE_ERROR, b] = err
        block[_RECEIVED_ERROR, b] = rec_err
        block[_POWER, b] = power
        block[_REWARD, b] = -(e * e) * inv_err2 - power_w * np.maximum(power, 0.0)
        block[_TIME, b] = k[b] * dt
        truncated[b] = k[b] >= horizon
        done[b] = hit[b] or truncated[b]
        any_done = any_done or done[b]
    _obs_rows(first, stop, obs, encoder_m, received_mm, at, hist, stride, last_action)
    return any_done


@numba.njit(cache=True)
def _fill_step(
    x: np.ndarray,
    electrical_j: np.ndarray,
    k: np.ndarray,
    row: np.ndarray,
    surgeon_m: np.ndarray,
    received_mm: np.ndarray,
    dt: float,
    inv_dt: float,
    inv_err2: float,
    power_w: float,
    use_surgeon: bool,
    horizon: int,
    encoder_m: np.ndarray,
    hist: int,
    stride: int,
    last_action: np.ndarray,
    hit: np.ndarray,
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
) -> bool:
    """What a step reports for each copy ``b`` at its step ``k[b]``, in one pass: the
    rows of ``block`` (the surgeon, the received reference, both errors, the power,
    the reward, the time), ``truncated``, ``done`` (``hit`` or truncated; returns
    whether any is) and the observations (:func:`_fill_obs`).
    The reward is the single env's: ``-(e / error_scale)^2 - power_penalty
    max(P, 0) / power_scale``, ``e`` the error to the surgeon or to the received
    reference (``use_surgeon``)."""
    return _step_rows(
        0,
        x.size,
        x,
        electrical_j,
        k,
        row,
        surgeon_m,
        received_mm,
        dt,
        inv_dt,
        inv_err2,
        power_w,
        use_surgeon,
        horizon,
        encoder_m,
        hist,
        stride,
        last_action,
        hit,
        block,
        truncated,
        done,
        obs,
        np.empty(x.size, dtype=np.int64),
    )


@numba.njit(cache=True, parallel=True)
def _fill_step_threads(
    x: np.ndarray,
    electrical_j: np.ndarray,
    k: np.ndarray,
    row: np.ndarray,
    surgeon_m: np.ndarray,
    received_mm: np.ndarray,
    dt: float,
    inv_dt: float,
    inv_err2: float,
    power_w: float,
    use_surgeon: bool,
    horizon: int,
    encoder_m: np.ndarray,
    hist: int,
    stride: int,
    last_action: np.ndarray,
    hit: np.ndarray,
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
    n_threads: int,
) -> bool:
    """:func:`_fill_step` with the copies split into ``n_threads`` contiguous chunks,
    one per thread (numba's ``prange``; each copy's numbers are the same)."""
    n = x.size
    chunk = (n + n_threads - 1) // n_threads
    at = np.empty(n, dtype=np.int64)
    ended = np.zeros(n_threads, dtype=np.bool_)
    for j in prange(n_threads):
        ended[j] = _step_rows(
            j * chunk,
            min(n, (j + 1) * chunk),
            x,
            electrical_j,
            k,
            row,
            surgeon_m,
            received_mm,
            dt,
            inv_dt,
            inv_err2,
            power_w,
            use_surgeon,
            horizon,
            encoder_m,
            hist,
            stride,
            last_action,
            hit,
            block,
            truncated,
            done,
            obs,
            at,
        )
    return bool(ended.any())


@numba.njit(cache=True)
def _fused_rows(
    first: int,
    stop: int,
    a: np.ndarray,
    volts: np.ndarray,
    kernel: tuple,  # type: ignore[type-arg]
    out: np.ndarray,
    scratch: np.ndarray,
    slots: np.ndarray,
    k_old: np.ndarray,
    k: np.ndarray,
    hit: np.ndarray,
    fill: tuple,  # type: ignore[type-arg]
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
    at: np.ndarray,
) -> bool:
    """Copies ``first`` to ``stop - 1`` of one step: their period (:func:`telesurg_env.
    plant.fixed_axes`, the simulator's own kernel), then what the step reports
    (:func:`_step_rows`). ``kernel``: the simulator's :meth:`~telesurg_env.simulator.
    BatchedAxisSimulator.fused_args`; ``fill``: the env's constants of the report."""
    c, e, x, v, direction, count, g, hs, lags, cmd_ring, enc_ring, sim_k, reading = kernel
    row, surgeon_m, received_mm, dt, inv_dt, inv_err2, power_w, use_surgeon, horizon, hist = fill
    plant.fixed_axes(
        first,
        stop,
        c,
        e,
        x,
        v,
        direction,
        count,
        g,
        volts,
        hs,
        lags,
        cmd_ring,
        enc_ring,
        out,
        np.empty((8, 0)),
        scratch,
        slots,
    )
    for b in range(first, stop):
        hit[b] = out[7, b] > 0.0
        k[b] = k_old[b] + 1
        sim_k[b] += 1
    return _step_rows(
        first,
        stop,
        out[0],
        out[2],
        k,
        row,
        surgeon_m,
        received_mm,
        dt,
        inv_dt,
        inv_err2,
        power_w,
        use_surgeon,
        horizon,
        enc_ring[reading],
        hist,
        x.size,
        a,
        hit,
        block,
        truncated,
        done,
        obs,
        at,
    )


@numba.njit(cache=True)
def _fused_step(
    actions: np.ndarray,
    supply_v: float,
    a: np.ndarray,
    volts: np.ndarray,
    kernel: tuple,  # type: ignore[type-arg]
    out: np.ndarray,
    k_old: np.ndarray,
    k: np.ndarray,
    hit: np.ndarray,
    fill: tuple,  # type: ignore[type-arg]
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
) -> int:
    """One step of every copy whose links are fixed, in one compiled call: the actions
    checked and scaled (:func:`_take_actions`; -1, nothing changed, if one is not
    finite), every copy's period and report (:func:`_fused_rows`). Returns 1 if any
    copy is done, else 0. The same numbers as the simulator's step followed by
    :func:`_fill_step` (what a restarting step still runs)."""
    if not _take_actions(actions, supply_v, a, volts):
        return -1
    n = a.size
    n_p = kernel[7].size
    ended = _fused_rows(
        0,
        n,
        a,
        volts,
        kernel,
        out,
        np.empty(n_p),
        np.empty(n_p, dtype=np.int64),
        k_old,
        k,
        hit,
        fill,
        block,
        truncated,
        done,
        obs,
        np.empty(n, dtype=np.int64),
    )
    return 1 if ended else 0


@numba.njit(cache=True, parallel=True)
def _fused_step_threads(
    actions: np.ndarray,
    supply_v: float,
    a: np.ndarray,
    volts: np.ndarray,
    kernel: tuple,  # type: ignore[type-arg]
    out: np.ndarray,
    k_old: np.ndarray,
    k: np.ndarray,
    hit: np.ndarray,
    fill: tuple,  # type: ignore[type-arg]
    block: np.ndarray,
    truncated: np.ndarray,
    done: np.ndarray,
    obs: np.ndarray,
    n_threads: int,
) -> int:
    """:func:`_fused_step` with the copies split into ``n_threads`` contiguous chunks,
    one per thread, in one parallel region (each copy's numbers are the same)."""
    if not _take_actions(actions, supply_v, a, volts):
        return -1
    n = a.size
    n_p = kernel[7].size
    chunk = (n + n_threads - 1) // n_threads
    # Each thread's scratch on cache lines of its own (as plant.step_many_threads).
    scratch = np.empty((n_threads, n_p + plant.PAD))
    slots = np.empty((n_threads, n_p + plant.PAD), dtype=np.int64)
    at = np.empty(n, dtype=np.int64)
    ended = np.zeros(n_threads, dtype=np.bool_)
    for j in prange(n_threads):
        ended[j] = _fused_rows(
            j * chunk,
            min(n, (j + 1) * chunk),
            a,
            volts,
            kernel,
            out,
            scratch[j],
            slots[j],
            k_old,
            k,
            hit,
            fill,
            block,
            truncated,
            done,
            obs,
            at,
        )
    return 1 if ended.any() else 0


def _pool(workers: int) -> ThreadPoolExecutor:
    """The worker threads that draw parts of a reset wave beside the caller's thread
    (one pool per size and process, shared by the envs, started on first use: a
    forked child gets its own, as its parent's threads are not in it)."""
    return _pool_of(workers, os.getpid())


@functools.cache
def _pool_of(workers: int, pid: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(max_workers=workers, thread_name_prefix="telesurg-reset")


def _where(mask: np.ndarray, chosen: dict[str, Any], other: dict[str, Any]) -> dict[str, Any]:
    """Per key, ``chosen``'s value for the copies in ``mask`` and ``other``'s elsewhere."""
    return {key: np.where(mask, chosen[key], value) for key, value in other.items()}


class LeadScrewVectorEnv(VectorEnv):
    """N independent copies of :class:`~telesurg_env.envs.lead_screw.LeadScrewEnv`,
    integrated together by the compiled plant (:func:`telesurg_env.plant.step_many`: the
    single env's period, looped over the copies).

    Same observation, action, reward, termination and ``info`` keys as the single env
    (``info`` values are arrays of shape ``(num_envs,)``, each with Gymnasium's boolean
    mask ``info["_" + key]``; ``reset`` reports the same keys as ``step``). Seeding follows
    Gymnasium's ``SyncVectorEnv``: ``reset(seed=s)`` seeds copy ``i`` with ``s + i``,
    so copy ``i`` reproduces ``gym.make("TeleSurg/LeadScrew-v0", ...)`` reset with
    seed ``s + i``, step for step. Autoreset is Gymnasium's default "next step" mode,
    or its "same step" mode (the final observation and info in ``info["final_obs"]``
    and ``info["final_info"]``; what SB3's adapter,
    :class:`agents.vec_env.TeleSurgVecEnv`, uses).

    Parameters
    ----------
    num_envs : int
        Number of copies.
    max_episode_steps : int
        Truncation horizon (``gym.make_vec`` passes the registered 1000).
    autoreset_mode : AutoresetMode or str
        ``"NextStep"`` (default) or ``"SameStep"``.
    num_threads : int
        Threads the copies are split over (1 to ``numba.config.NUMBA_NUM_THREADS``,
        default 1): in the compiled step and its report (one parallel pass with fixed
        links, two with drawn links: the kernel of
        :class:`~telesurg_env.simulator.BatchedAxisSimulator`, then the report) and
        the reset wave's draws. The results do not depend on it. Two threads help
        only on idle cores: each parallel pass ends at a barrier, so a thread that
        another process holds off its core stalls every step (with one other busy
        process on a 2-core machine, 1200 steps of 1024 copies took 15-19 s on two
        threads against 0.36 s on one; ``OMP_WAIT_POLICY=PASSIVE`` in the environment
        before the first step brought it to 0.36-0.45 s there, at about 16 % more
        time on idle cores; see ``docs/speed.md``).
    **kwargs
        The single env's keyword arguments (validated the same way).

    Examples
    --------
    >>> import gymnasium as gym, telesurg_env
    >>> envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=4, reference="sine")
    >>> obs, info = envs.reset(seed=0)
    >>> obs.shape
    (4, 8)
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int = 1000,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        num_threads: int = 1,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in modes:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in modes]}, got {autoreset_mode!r}"
            )
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self._same_step = mode == AutoresetMode.SAME_STEP
        if (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int)
            or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be an int >= 1, got {max_episode_steps!r}")
        most = int(numba.config.NUMBA_NUM_THREADS)
        if (
            isinstance(num_threads, bool)
            or not isinstance(num_threads, int)
            or not 1 <= num_threads <= most
        ):
            raise ValueError(f"num_threads must be an int in [1, {most}], got {num_threads!r}")
        render_mode = kwargs.pop("render_mode", None)
        if render_mode is not None:
            raise ValueError(
                f"render_mode must be None: the batched env does not render (its "
                f"render_modes are []), got {render_mode!r}; render a single env, "
                "gym.make('TeleSurg/LeadScrew-v0', render_mode='rgb_array')"
            )
        check_unknown(kwargs, AXIS_CONFIG_KEYS, "LeadScrewVectorEnv")
        self.config = cfg = AxisConfig(**kwargs)
        self.num_envs = num_envs
        self.params = cfg.axis_params
        self.dt = cfg.dt
        # The single env's frame rate, one period a frame (for wrappers that read it).
        self.metadata["render_fps"] = 1.0 / cfg.dt
        self.horizon = int(max_episode_steps)
        self.sim = BatchedAxisSimulator(
            [self.params] * num_envs,
            dt=cfg.dt,
            effects=cfg.effects,
            encoder=cfg.encoder,
            actuation=cfg.actuation_link,
            sensor=cfg.sensor_link,
            substep_s=cfg.substep_s,
            auto_home=cfg.auto_home,
            threads=num_threads,
        )
        self._camera = cfg.camera
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.layout = ObservationLayout(cfg.ref_history)
        low, high = self.layout.bounds()
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._hist = cfg.ref_history
        self._inv_err2 = 1.0 / cfg.error_scale_m**2
        self._inv_dt = 1.0 / cfg.dt
        self._power_w = cfg.power_penalty / cfg.power_scale_w
        self._use_surgeon = cfg.reward_target == "surgeon"
        self._supply_v = self.params.supply_v
        n, w = self.horizon, self.horizon + 1
        # Per-copy traces in one flat array, step by step: copy b's value at its step
        # k is at row[b] + k N. Copies in lockstep (all of them until their first
        # autoreset, and a wave's restarts) then read consecutive numbers each step, not
        # one number from each of N rows of a copy-by-copy table (where each copy's read
        # falls on its own page of memory: 2.5 times as slow at N = 1024).
        self._width = w + self._hist
        self._surgeon = np.zeros(num_envs * self._width)
        self._received_mm = np.zeros(num_envs * self._width)
        self._row = self._hist * num_envs + np.arange(num_envs)
        #: Whether a step runs as one compiled call (fixed links; the tests compare it
        #: with the step in its parts, :meth:`_step_apart`).
        self._fused = self.sim.fused
        # The report's constants, in :func:`_step_rows`' order (the traces are filled
        # in place at each reset: these are the arrays for the env's life).
        self._fill = (
            self._row,
            self._surgeon,
            self._received_mm,
            self.dt,
            self._inv_dt,
            self._inv_err2,
            self._power_w,
            self._use_surgeon,
            self.horizon,
            self._hist,
        )
        self._k = np.zeros(num_envs, dtype=np.int64)
        self._last_action = np.zeros(num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._any_autoreset = False
        self._rngs: list[np.random.Generator] = [
            seeding.np_random(None)[0] for _ in range(num_envs)
        ]
        # Episodes started per copy: episode j of copy b draws from the streams of
        # self._rngs[b]'s child j, as the single env's j-th reset after its seed does.
        self._episodes = np.zeros(num_envs, dtype=np.int64)
        # Next episodes drawn ahead (see _reset_many): copy b's spare traces hold its
        # episode _spare_episode[b] (-1: none), drawn from _spare_streams[b].
        self._live = (self._surgeon, self._received_mm)
        self._spare: tuple[np.ndarray, np.ndarray] | None = None
        self._spare_episode = np.full(num_envs, -1, dtype=np.int64)
        self._spare_streams: list[Any] = [None] * num_envs
        self._spare_batch = max(2, min(64, num_envs // 8))
        self.sim.horizon = n
        self._started = False
        self._mask_names = {key: f"_{key}" for key in INFO_KEYS}
        self._every = np.ones(num_envs, dtype=np.bool_)
        self._every.flags.writeable = False
        self._every_masks = {self._mask_names[key]: self._every for key in INFO_KEYS}

    def _reset_many(self, rows: np.ndarray) -> None:
        """Start a new episode of the copies ``rows``: their command channels drawn
        together (:func:`~telesurg_env.command.command_traces`), each from its own
        streams (built together: :func:`~telesurg_env.streams.fresh_many`). On
        ``num_threads`` threads the rows are split into that many contiguous parts,
        each drawn by one thread (the rows are independent: the same numbers; numpy's
        array work and the compiled loops release Python's lock).

        A copy whose next episode was drawn ahead (:meth:`_draw_spares`) takes it from
        the spare traces: the same numbers, drawn earlier with other copies'. Copies
        that end at their own times (end stops, then truncations out of step) restart
        a few per step, and a draw's fixed costs are those of about ten rows (0.6 ms
        for one row, 6 ms for 64); so after a reset of fewer than ``_spare_batch`` rows,
        once that many copies
        lack a spare, their next episodes are drawn together. A wave (every copy at
        once, as after a reset in lockstep) draws its own rows and leaves the spares."""
        ahead = self._spare_episode[rows] == self._episodes[rows]
        if ahead.all():
            rngs = self._take_spares(rows)
        elif ahead.any():
            drawn = dict(zip(rows[ahead].tolist(), self._take_spares(rows[ahead]), strict=True))
            now = rows[~ahead]
            drawn.update(zip(now.tolist(), self._draw_split(now, *self._live), strict=True))
            rngs = [drawn[b] for b in rows.tolist()]
        else:
            rngs = self._draw_split(rows, *self._live)
        self._episodes[rows] += 1
        self.sim.reset_many(rows, rngs, 0.0)
        self._k[rows] = 0
        self._last_action[rows] = 0.0
        if rows.size < self._spare_batch:
            lacking = np.flatnonzero(self._spare_episode != self._episodes)
            if lacking.size >= self._spare_batch:
                self._draw_spares(lacking)

    def _draw_split(self, rows: np.ndarray, surgeon: np.ndarray, received: np.ndarray) -> list[Any]:
        """:meth:`_draw_rows` of ``rows`` into the flat traces ``surgeon`` and
        ``received``, on the env's threads (one contiguous part each)."""
        threads = max(1, min(self.sim.threads, rows.size))
        if threads == 1:
            return self._draw_rows(rows, surgeon, received)
        parts = np.array_split(rows, threads)
        later = [
            _pool(threads - 1).submit(self._draw_rows, part, surgeon, received)
            for part in parts[1:]
        ]
        rngs = self._draw_rows(parts[0], surgeon, received)
        for job in later:
            rngs += job.result()
        return rngs

    def _draw_spares(self, rows: np.ndarray) -> None:
        """Draw the next episode of the copies ``rows`` ahead, into the spare traces
        (allocated on first use), tagged with the episode it is."""
        if self._spare is None:
            self._spare = (np.zeros_like(self._surgeon), np.zeros_like(self._received_mm))
        for b, streams in zip(rows.tolist(), self._draw_split(rows, *self._spare), strict=True):
            self._spare_streams[b] = streams
        self._spare_episode[rows] = self._episodes[rows]

    def _take_spares(self, rows: np.ndarray) -> list[Any]:
        """Move the spare traces of the copies ``rows`` into the live ones; their
        streams."""
        assert self._spare is not None
        w, n = self._width, self.num_envs
        for live, spare in zip(self._live, self._spare, strict=True):
            live.reshape(w, n)[:, rows] = spare.reshape(w, n)[:, rows]
        self._spare_episode[rows] = -1
        streams = [self._spare_streams[b] for b in rows.tolist()]
        for b in rows.tolist():
            self._spare_streams[b] = None
        return streams

    def _draw_rows(
        self, rows: np.ndarray, surgeon_flat: np.ndarray, received_flat: np.ndarray
    ) -> list[Any]:
        """The episodes ``self._episodes[b]`` of the copies ``rows`` (distinct,
        sorted): their command traces, written into their rows of the flat traces
        ``surgeon_flat`` and ``received_flat`` (the live ones, or the spares);
        returns their streams."""
        episodes = self._episodes
        rngs = fresh_many([Streams.child(self._rngs[b], int(episodes[b])) for b in rows])
        surgeon, received = command_traces(
            self.config.reference,
            n_steps=self.horizon,
            dt=self.dt,
            camera=self._camera,
            link=self.config.command_link,
            rngs=rngs,
        )
        h, w = self._hist, self._width
        rec_mm = np.multiply(received, MM_PER_M, out=received)  # a new array: ours
        np.clip(rec_mm, -POSITION_BOUND_MM, POSITION_BOUND_MM, out=rec_mm)
        # Consecutive rows (every row, or a thread's part) are a slice: it copies
        # faster than a gather.
        at: slice | np.ndarray = rows
        if rows.size and int(rows[-1]) - int(rows[0]) + 1 == rows.size:
            at = slice(int(rows[0]), int(rows[-1]) + 1)
        for flat, trace in ((surgeon_flat, surgeon), (received_flat, rec_mm)):
            table = flat.reshape(w, self.num_envs)
            table[:h, at] = trace[:, :1].T
            table[h:, at] = trace.T
        return rngs

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every copy; ``seed`` is an int (copy i gets ``seed + i``) or a list."""
        if options:
            raise ValueError(f"LeadScrewVectorEnv.reset takes no options, got {options!r}")
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have num_envs={self.num_envs} entries")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            self._episodes[:] = 0
            self._spare_episode[:] = -1  # drawn from the old seeds
        if not self._started:
            self.sim.allocate(self.horizon)
            self._started = True
        self._reset_many(np.arange(self.num_envs))
        self._autoreset[:] = False
        self._any_autoreset = False
        return self._obs(), self._with_masks(self._rest_info())

    def _rest_info(self) -> dict[str, Any]:
        """The ``info`` a copy reports at its episode's start (the single env's reset
        info), computed for every copy from its current state: right for the copies
        that have just been reset."""
        x = self.sim.x.copy()
        zeros = np.zeros(self.num_envs)
        at = self._row + self._k * self.num_envs
        surgeon = np.take(self._surgeon, at)
        received = np.take(self._received_mm, at) * M_PER_MM
        return {
            "true_position_m": x,
            "true_velocity_m_s": zeros,
            "true_error_m": surgeon - x,
            "received_error_m": received - x,
            "surgeon_position_m": surgeon,
            "received_reference_m": received,
            **{key: zeros.copy() for key in _AT_REST_KEYS},
            "time_s": zeros.copy(),
        }

    def _with_masks(self, info: dict[str, Any], mask: np.ndarray | None = None) -> dict[str, Any]:
        """Gymnasium's vector ``info`` convention: beside each key ``k`` a boolean
        array ``_k`` saying which copies set it: here every copy sets every key (a
        copy that restarted this step reports its reset's values), or the copies in
        ``mask`` (a same-step autoreset's ``final_info``)."""
        names = self._mask_names
        if mask is None:
            # One read-only all-True array for every key (nothing to copy each step).
            if tuple(info) == INFO_KEYS:
                return {**info, **self._every_masks}
            every = self._every
            return {**info, **{names[key]: every for key in info}}
        return {**info, **{names[key]: mask.copy() for key in info}}

    def _obs(self, at: np.ndarray | None = None) -> np.ndarray:
        """The observations; ``at``: each copy's index in the flat traces (its start
        plus its step times N), when the caller has it."""
        if at is None:
            at = self._row + self._k * self.num_envs
        obs = np.empty((self.num_envs, self.layout.size), dtype=np.float32)
        _fill_obs(
            obs,
            np.ascontiguousarray(self.sim.encoder_reading()),
            self._received_mm,
            at,
            self._hist,
            self.num_envs,
            self._last_action,
        )
        return obs

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        a_in = np.asarray(actions)
        if a_in.dtype != np.float64 and a_in.dtype != np.float32:
            a_in = a_in.astype(np.float64)
        n = self.num_envs
        if a_in.shape != (n, 1) and a_in.shape != (n,):
            raise ValueError(
                f"actions must have shape ({n}, 1) (armature voltages in [-1, 1]), got {a_in.shape}"
            )
        if not self._started:
            if not np.isfinite(a_in).all():
                raise ValueError("actions must be finite (in [-1, 1]); got NaN or inf")
            raise RuntimeError("call reset() before step()")
        a, volts = np.empty(n), np.empty(n)
        block = np.empty((7, n))
        truncated, done = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        obs = np.empty((n, self.layout.size), dtype=np.float32)
        reset_now = self._autoreset
        restarting = self._any_autoreset
        if self._fused and not restarting:
            # The common step, in one compiled call: the actions, every copy's period
            # and its report (the same numbers as the path below).
            out, k, hit = np.empty((8, n)), np.empty(n, dtype=np.int64), np.empty(n, np.bool_)
            args = (
                a_in.reshape(n),
                self._supply_v,
                a,
                volts,
                self.sim.fused_args(),
                out,
                self._k,
                k,
                hit,
                self._fill,
                block,
                truncated,
                done,
                obs,
            )
            if self.sim.threads == 1:
                status = _fused_step(*args)
            else:
                status = on_threads(self.sim.threads, _fused_step_threads, *args)
            if status < 0:
                raise ValueError("actions must be finite (in [-1, 1]); got NaN or inf")
            self.sim.fused_done()
            self._k = k
            any_done = status > 0
            x, v, e_el, e_cu, e_fr, peak, current = out[:7]
        else:
            x, v, e_el, e_cu, e_fr, peak, current, hit, any_done, a, volts = self._step_apart(
                a_in.reshape(n), a, volts, block, truncated, done, obs
            )
        self._last_action = a
        rewards = block[_REWARD]
        terminated = hit
        if restarting:
            # The restarted copies neither end nor earn this step.
            terminated = terminated & ~reset_now
            truncated = truncated & ~reset_now
            rewards = np.where(reset_now, 0.0, rewards)
            done = terminated | truncated
            any_done = bool(done.any())
        if not self._same_step:
            self._autoreset = done
            self._any_autoreset = any_done
        info = {
            "true_position_m": x,  # StepResult's own arrays, not the simulator's state
            "true_velocity_m_s": v,
            "true_error_m": block[_TRUE_ERROR],
            "received_error_m": block[_RECEIVED_ERROR],
            "surgeon_position_m": block[_SURGEON],
            "received_reference_m": block[_RECEIVED],
            "voltage_v": volts,
            "current_a": current,
            "power_w": block[_POWER],
            "peak_power_w": peak,
            "energy_j": e_el,
            "copper_loss_j": e_cu,
            "friction_loss_j": e_fr,
            "time_s": block[_TIME],
        }
        if restarting:
            # A copy that restarted this step reports its reset's info.
            info = _where(reset_now, self._rest_info(), info)
        if self._same_step and any_done:
            # Gymnasium's same-step autoreset: the final observation and info go into
            # info["final_obs"] / info["final_info"], the copy starts its next episode.
            final_obs = np.full(self.num_envs, None, dtype=object)
            ended = np.flatnonzero(done)
            last = self._obs()
            for b in ended:
                final_obs[b] = last[b]
            self._reset_many(ended)
            final_info = self._with_masks(
                {key: np.where(done, value, np.zeros_like(value)) for key, value in info.items()},
                done,
            )
            info = self._with_masks(_where(done, self._rest_info(), info))
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"], info["_final_info"] = final_info, done.copy()
            return self._obs(), rewards, terminated, truncated, info
        return obs, rewards, terminated, truncated, self._with_masks(info)

    def _step_apart(
        self,
        actions: np.ndarray,
        a: np.ndarray,
        volts: np.ndarray,
        block: np.ndarray,
        truncated: np.ndarray,
        done: np.ndarray,
        obs: np.ndarray,
    ) -> tuple[Any, ...]:
        """A step in its parts: the actions (:func:`_take_actions`), the restarts of a
        next-step autoreset, the simulator's period, the report (:func:`_fill_step`).
        Links drawn per copy, or copies restarting, take this path; the others the
        fused one (the same numbers). Returns the period's arrays, ``hit``, whether any
        copy is done, and the actions and voltages applied."""
        n = self.num_envs
        if not _take_actions(actions, self._supply_v, a, volts):
            raise ValueError("actions must be finite (in [-1, 1]); got NaN or inf")
        reset_now = self._autoreset
        restarting = self._any_autoreset
        if restarting:
            # Gymnasium's next-step autoreset: these copies restart and ignore the action.
            self._reset_many(np.flatnonzero(reset_now))
            a = np.where(reset_now, 0.0, a)
            volts = a * self._supply_v
            saved = (self.sim.x[reset_now], self.sim.count[reset_now])
        x, v, e_el, e_cu, e_fr, peak, current, hit = self.sim.advance(volts)
        k = self._k = self._k + 1
        if restarting:
            # Restarted copies stay where reset put them (at rest, 0 V, step 0).
            self.sim.hold(reset_now, *saved)
            x = self.sim.x.copy()
            k = self._k = np.where(reset_now, 0, k)
        row, surgeon_m, received_mm, dt, inv_dt, inv_err2, power_w, use_surgeon, horizon, hist = (
            self._fill
        )
        fill_args = (
            x,
            e_el,
            k,
            row,
            surgeon_m,
            received_mm,
            dt,
            inv_dt,
            inv_err2,
            power_w,
            use_surgeon,
            horizon,
            np.ascontiguousarray(self.sim.encoder_reading()),
            hist,
            n,
            a,
            hit,
            block,
            truncated,
            done,
            obs,
        )
        if self.sim.threads == 1:
            any_done = _fill_step(*fill_args)
        else:
            any_done = on_threads(self.sim.threads, _fill_step_threads, *fill_args)
        return x, v, e_el, e_cu, e_fr, peak, current, hit, any_done, a, volts

    def close_extras(self, **kwargs: Any) -> None:
        """Nothing to release."""
