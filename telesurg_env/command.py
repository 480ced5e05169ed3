"""The command channel: surgeon motion -> IR camera -> network -> the arm's controller.

Nothing on this path depends on what the arm does, so an episode's received reference
is computed whole at reset (vectorised), and ``step`` only reads it. This module is
shared by the single-axis, batched and 4-DOF envs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from telesurg_env.channels import LinkParams, draw_arrivals, newest_arrived
from telesurg_env.params import IRCameraParams
from telesurg_env.references import Reference
from telesurg_env.sensors import ir_frames
from telesurg_env.streams import Streams

if TYPE_CHECKING:
    from telesurg_env.config import AxisConfig

__all__ = ["CommandTrace", "command_trace", "episode_command_trace"]

_TIME_TOL = 1e-9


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
    episode's :class:`~telesurg_env.streams.Streams`.
    """
    motion = reference.realize(rngs["reference"])
    t_ctrl = np.arange(n_steps + 1) * dt
    surgeon = np.asarray(motion(t_ctrl), dtype=np.float64)
    if camera is None:
        send_t = t_ctrl
        values = surgeon
        sent = np.ones(send_t.shape, dtype=bool)
    else:
        n_frames = int(np.floor(t_ctrl[-1] * camera.frame_rate_hz + 1e-9)) + 1
        send_t = np.arange(n_frames) / camera.frame_rate_hz
        if send_t.shape == t_ctrl.shape and abs(camera.frame_rate_hz * dt - 1.0) < 1e-12:
            truth = surgeon  # frames at the control instants: evaluate the motion once
        else:
            truth = np.asarray(motion(send_t), dtype=np.float64)
        values, sent = ir_frames(truth, camera, rngs)
    arrivals = draw_arrivals(send_t, link, rngs["command_jitter"], rngs["command_loss"])
    arrivals = np.where(sent, arrivals, np.inf)
    idx = newest_arrived(arrivals, t_ctrl, _TIME_TOL * dt)
    initial = surgeon[0]
    received = np.where(idx >= 0, values[np.maximum(idx, 0)], initial)
    return CommandTrace(surgeon_m=surgeon, received_m=received)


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
