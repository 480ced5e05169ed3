"""The command channel: surgeon motion -> IR camera -> network -> the arm's controller.

Nothing on this path depends on what the arm does, so an episode's received reference
is computed whole at reset (vectorised), and ``step`` only reads it. This module is
shared by the single-axis, batched and 4-DOF envs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived
from telesurg_env.params import IRCameraParams
from telesurg_env.references import Reference
from telesurg_env.sensors import ir_frames
from telesurg_env.streams import Streams

if TYPE_CHECKING:
    from telesurg_env.config import AxisConfig

__all__ = ["CommandTrace", "command_trace", "command_traces", "episode_command_trace"]

_TIME_TOL = 1e-9


@numba.njit(cache=True, nogil=True)
def _hold_newest_sent(
    values: np.ndarray, sent: np.ndarray, due: np.ndarray, initial: np.ndarray, out: np.ndarray
) -> None:
    """``out[r, k]``: row ``r``'s value of the newest frame sent (``sent[r, j]``) among
    the frames ``j <= due[k]`` whose arrival is due by instant ``k`` (a fixed link
    delivers them in send order), or ``initial[r]`` before the first."""
    newest = np.empty(values.shape[1], dtype=np.int64)
    for r in range(values.shape[0]):
        last = -1
        for j in range(values.shape[1]):
            if sent[r, j]:
                last = j
            newest[j] = last
        for k in range(due.size):
            j = newest[due[k]] if due[k] >= 0 else -1
            out[r, k] = values[r, j] if j >= 0 else initial[r]


@dataclass(frozen=True)
class CommandTrace:
    """One episode of the command channel, sampled at the control instants.

    Attributes
    ----------
    surgeon_m : ndarray, shape (n + 1,)
        The surgeon's true position at ``t_k = k dt``.
    received_m : ndarray, shape (n + 1,)
        The reference as the arm's controller holds it at ``t_k``.
    """

    surgeon_m: np.ndarray
    received_m: np.ndarray


def command_trace(
    reference: Reference,
    *,
    n_steps: int,
    dt: float,
    camera: IRCameraParams | None,
    link: LinkParams,
    rngs: dict[str, np.random.Generator],
) -> CommandTrace:
    """Draw one episode of the command channel.

    With ``camera=None`` the sender samples the true motion at the control instants
    (ideal sensing); otherwise each camera frame (at ``camera.frame_rate_hz``) is one
    packet. Before the first packet arrives the controller holds the surgeon's initial
    position (the link was up, at rest, before the episode). ``rngs`` are the
    episode's :class:`~telesurg_env.streams.Streams`. N episodes at once, the same
    numbers: :func:`command_traces`.
    """
    surgeon, received = command_traces(
        reference, n_steps=n_steps, dt=dt, camera=camera, link=link, rngs=[rngs]
    )
    return CommandTrace(surgeon_m=surgeon[0], received_m=received[0])


def command_traces(
    reference: Reference,
    *,
    n_steps: int,
    dt: float,
    camera: IRCameraParams | None,
    link: LinkParams,
    rngs: Sequence[dict[str, np.random.Generator]],
) -> tuple[np.ndarray, np.ndarray]:
    """Draw N episodes of the command channel together (the batched env's reset).

    Episode ``i`` draws from its own streams ``rngs[i]`` and its row is exactly
    :func:`command_trace` with those streams: the draws are made per episode, the
    arithmetic on all rows at once. Returns ``(surgeon_m, received_m)``, each of shape
    ``(N, n_steps + 1)`` (see :class:`CommandTrace`).
    """
    streams = list(rngs)
    n = len(streams)
    t_ctrl = np.arange(n_steps + 1) * dt
    if reference.random:
        motion = reference.realize_many([r["reference"] for r in streams])
    else:  # a fixed waveform: the same for every episode
        one = reference.realize_many([streams[0]["reference"]])

        def motion(t: np.ndarray) -> np.ndarray:
            return np.broadcast_to(one(t), (n, t.size))

    surgeon = motion(t_ctrl)
    if camera is None:
        send_t = t_ctrl
        values = surgeon
        sent = np.ones(surgeon.shape, dtype=bool)
    else:
        n_frames = int(np.floor(t_ctrl[-1] * camera.frame_rate_hz + 1e-9)) + 1
        send_t = np.arange(n_frames) / camera.frame_rate_hz
        if send_t.shape == t_ctrl.shape and abs(camera.frame_rate_hz * dt - 1.0) < 1e-12:
            truth = surgeon  # frames at the control instants: evaluate the motion once
        else:
            truth = motion(send_t)
        values, sent = ir_frames(truth, camera, streams)
    tol = _TIME_TOL * dt
    initial = surgeon[:, 0]
    if link.is_fixed:
        # Packets arrive in send order: the newest arrived is the newest sent (and
        # detected) one among those whose arrival is due (newest_arrived's answer).
        due = np.searchsorted(send_t + link.latency_s, t_ctrl + tol, side="right") - 1
        received = np.empty((n, t_ctrl.size))
        _hold_newest_sent(values, sent, due, initial, received)
        return np.asarray(surgeon), received
    idx = np.empty((n, t_ctrl.size), dtype=np.int64)
    for i, r in enumerate(streams):
        jitter = r["command_jitter"] if link.jitter_s > 0 else None
        loss = r["command_loss"] if link.loss_prob > 0 else None
        arrivals = np.where(sent[i], draw_arrivals(send_t, link, jitter, loss), np.inf)
        idx[i] = newest_arrived(arrivals, t_ctrl, tol)
    held = np.take(values, np.maximum(idx, 0) + (np.arange(n) * values.shape[1])[:, None])
    received = np.where(idx >= 0, held, initial[:, None])
    return np.asarray(surgeon), received


def episode_command_trace(config: AxisConfig, seed: int, n_steps: int) -> CommandTrace:
    """The command channel of the episode that ``reset(seed=seed)`` starts.

    The single-axis and batched envs draw the same trace from the same seed (their
    ``np_random`` seeded with ``seed``, the episode's :class:`Streams` spawned from
    it); this draws it without building an env or its plant, for offline work on the
    reference alone (fitting predictors, the prediction floors).

    Parameters
    ----------
    config : AxisConfig
        The env's validated settings (reference, camera, command link, ``dt``).
    seed : int
        The episode's seed.
    n_steps : int
        Number of control periods (the trace has ``n_steps + 1`` instants).
    """
    from gymnasium.utils import seeding

    if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
        raise ValueError(f"n_steps must be an int >= 1, got {n_steps!r}")
    rng, _ = seeding.np_random(seed)
    return command_trace(
        config.reference,
        n_steps=n_steps,
        dt=config.dt,
        camera=config.camera,
        link=config.command_link,
        rngs=Streams(rng).fresh(),
    )
