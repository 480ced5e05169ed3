"""Latency, jitter and packet loss on a link, in seconds.

A link carries packets sent at known times. Each packet arrives ``latency_s`` plus a
jitter drawn uniformly from ``[0, jitter_s]`` later, or never (lost, with probability
``loss_prob``). The receiver always uses the newest packet (by send time) that has
arrived, and holds it until a newer one arrives: packet loss holds the last value.

Because send times and delays do not depend on what the packets carry, the whole
schedule of an episode is drawn at reset, vectorised, and ``step`` only looks it up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LinkParams", "draw_arrivals", "newest_arrived", "piecewise_schedule"]

#: Arrival times within this fraction of a control period of a query count as arrived
#: (floating-point sums of ``k * dt + latency`` must not push a packet one step late).
_TIME_TOL = 1e-9

MAX_LATENCY_S = 10.0


@dataclass(frozen=True)
class LinkParams:
    """One direction of a link.

    Parameters
    ----------
    latency_s : float
        Fixed delay, 0 to 10 s (the paper requires < 0.5 s for the surgeon [1]).
    jitter_s : float
        Extra delay drawn uniformly in ``[0, jitter_s]`` per packet (>= 0).
    loss_prob : float
        Probability in [0, 1) that a packet never arrives (the last value is held).
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss_prob: float = 0.0

    def __post_init__(self) -> None:
        check_latency("latency_s", self.latency_s)
        check_latency("jitter_s", self.jitter_s)
        if not isinstance(self.loss_prob, (int, float)) or not 0 <= self.loss_prob < 1:
            raise ValueError(f"loss_prob must be in [0, 1), got {self.loss_prob!r}")

    @property
    def is_ideal(self) -> bool:
        """No delay, no jitter, no loss."""
        return self.latency_s == 0 and self.jitter_s == 0 and self.loss_prob == 0

    @property
    def is_fixed(self) -> bool:
        """Deterministic: no jitter and no loss."""
        return self.jitter_s == 0 and self.loss_prob == 0


def check_latency(name: str, value: object) -> float:
    """Validate a delay in seconds: a finite number in ``[0, 10]``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(
            f"{name} must be a number of seconds in [0, {MAX_LATENCY_S}], got {value!r}"
        )
    if not np.isfinite(value) or not 0 <= value <= MAX_LATENCY_S:
        raise ValueError(f"{name} must be in [0, {MAX_LATENCY_S}] s, got {value!r}")
    return float(value)


def draw_arrivals(
    send_times: np.ndarray,
    link: LinkParams,
    jitter_rng: np.random.Generator | None = None,
    loss_rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Arrival time of each packet (``inf`` when lost).

    Jitter and loss draw from separate generators, one draw per packet in send order,
    so the first ``n`` arrivals do not depend on how many packets follow.
    """
    arrivals = send_times + link.latency_s
    if link.jitter_s > 0:
        if jitter_rng is None:
            raise ValueError("a random generator is needed for jitter")
        arrivals = arrivals + jitter_rng.uniform(0.0, link.jitter_s, size=send_times.shape)
    if link.loss_prob > 0:
        if loss_rng is None:
            raise ValueError("a random generator is needed for packet loss")
        lost = loss_rng.random(size=send_times.shape) < link.loss_prob
        arrivals = np.where(lost, np.inf, arrivals)
    return arrivals


def newest_arrived(arrivals: np.ndarray, query_times: np.ndarray, tol_s: float) -> np.ndarray:
    """Index of the newest-sent packet that has arrived by each query time (-1: none).

    ``arrivals`` are in send order (packet ``i`` sent before ``i + 1``).
    """
    order = np.argsort(arrivals, kind="stable")
    sorted_arr = arrivals[order]
    newest = np.maximum.accumulate(order)
    pos = np.searchsorted(sorted_arr, query_times + tol_s, side="right") - 1
    return np.where(pos >= 0, newest[np.maximum(pos, 0)], -1)


def piecewise_schedule(
    arrivals: np.ndarray, dt: float, n_steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """What the receiver holds during each control interval ``[k dt, (k+1) dt)``.

    Packet ``j`` is the command sent at ``j * dt``. Returns ``(durations, sources)``,
    both of shape ``(n_steps, J)``: interval ``k`` is split into ``J`` consecutive
    pieces, piece ``p`` lasting ``durations[k, p]`` seconds (0 for padding) with the
    receiver holding packet ``sources[k, p]`` (-1: nothing received yet).
    """
    tol = _TIME_TOL * dt
    starts = np.arange(n_steps) * dt
    src_at_start = newest_arrived(arrivals, starts, tol)
    # Switching events: arrivals that become the newest packet strictly inside an interval.
    order = np.argsort(arrivals, kind="stable")
    sorted_arr = arrivals[order]
    newest = np.maximum.accumulate(order)
    is_new = np.r_[True, newest[1:] > newest[:-1]]
    ev_t = sorted_arr[is_new]
    ev_src = newest[is_new]
    finite = np.isfinite(ev_t)
    ev_t, ev_src = ev_t[finite], ev_src[finite]
    ev_step = np.floor((ev_t + tol) / dt).astype(np.int64)
    ev_off = ev_t - ev_step * dt
    inside = (ev_off > tol) & (ev_step < n_steps) & (ev_step >= 0)
    ev_step, ev_off, ev_src = ev_step[inside], ev_off[inside], ev_src[inside]
    counts = np.bincount(ev_step, minlength=n_steps) if ev_step.size else np.zeros(n_steps, int)
    n_pieces = int(counts.max(initial=0)) + 1
    durations = np.zeros((n_steps, n_pieces))
    sources = np.full((n_steps, n_pieces), -1, dtype=np.int64)
    sources[:, 0] = src_at_start
    # Offsets of the pieces' starts in each interval (0 for the first piece).
    offsets = np.full((n_steps, n_pieces), dt)
    offsets[:, 0] = 0.0
    if ev_step.size:
        first = np.r_[0, np.cumsum(counts)[:-1]]
        rank = np.arange(ev_step.size) - first[ev_step]
        offsets[ev_step, rank + 1] = ev_off
        sources[ev_step, rank + 1] = ev_src
    ends = np.concatenate([offsets[:, 1:], np.full((n_steps, 1), dt)], axis=1)
    # Padding pieces start at dt, so their duration is 0; a real piece ends where
    # the next one starts (or at dt).
    durations = np.maximum(ends - offsets, 0.0)
    # Padding pieces hold the interval's last real packet (so a zero-length piece
    # never changes what the armature sees at the end of the interval).
    padding = offsets >= dt
    last_real = np.maximum.accumulate(np.where(padding, 0, np.arange(n_pieces)), axis=1)
    sources = np.take_along_axis(sources, last_real, axis=1)
    return durations, sources
