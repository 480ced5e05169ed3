"""The recording as the identification reads it: filtered, differentiated, windowed.

:func:`signals` turns a :class:`~telesurg_ident.data.Recording` into :class:`Signals`:
the input aligned with the motion at the middle of each sample interval, the position
low-passed (4th-order zero-phase Butterworth) and differentiated, and for the paper's
model the windows of its position-increment form (the encoder's own counts, never
differentiated) with the settling time and the end stops left out. The structures and
their regression (:mod:`telesurg_ident.models`) read these; a candidate's own motion in
the simulator travels with them (``Signals.motion``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.signal import butter, sosfiltfilt

from telesurg_env.simulator import Replay
from telesurg_ident.data import DataError, Recording

__all__ = ["SETTLE_S", "Signals", "delayed", "positions_range", "signals"]

#: Start of the record left out of the windowed fit (s): the longest dead time
#: searched (80 ms) plus the lags' settling (~5 tau).
SETTLE_S = 0.1


@dataclass(frozen=True)
class Signals:
    """Filtered signals of a recording, and the filter to apply to new columns."""

    t: np.ndarray
    u: np.ndarray  # raw input (V)
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    gain: float
    sos: np.ndarray
    dt: float
    #: The candidate model's own motion under the recorded input, computed by the
    #: simulator (:meth:`telesurg_env.simulator.AxisSimulator.replay`, anchored at the
    #: window starts): when and how fast the model's carriage moves, per piece and
    #: substep, so a state-dependent condition is judged on the model's motion and not
    #: on the measured velocity it tries to explain (a coarse encoder's velocity is
    #: worst exactly where friction matters); and the model's travel over each window.
    motion: Replay | None = None
    #: The recorded positions, unfiltered (``x_raw[k]`` at ``t_k``; one more than ``u``).
    x_raw: np.ndarray | None = None
    #: Window length (samples) of the position-increment form, 0 for per-sample.
    window: int = 0
    #: Windows used (position-increment form): not those in which the carriage
    #: touches an end stop, which the model does not know.
    keep: np.ndarray | None = None
    #: Friction columns already built, by effect and nonlinear parameters (they do not
    #: change while the threshold, time constant or dead time is searched).
    column_cache: dict[Any, list[np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    #: :func:`positions_range` of ``x``, when already worked out (set by
    #: :func:`signals`; a copy made with another ``x`` must reset it to ``None``).
    positions_m: tuple[float, float] | None = field(default=None, repr=False, compare=False)

    def filt(self, s: np.ndarray) -> np.ndarray:
        return sosfiltfilt(self.sos, s)

    @property
    def bounds(self) -> np.ndarray:
        """Sample indices of the window boundaries (position-increment form). The
        windows in the first :data:`SETTLE_S` are left out, for every model alike: the
        lags start from rest where the carriage may not (a held-out segment starts
        mid-motion), and a dead time needs input from before the record's start."""
        first = self.window * max(1, math.ceil(SETTLE_S / (self.window * self.dt) - 1e-9))
        return np.arange(first, self.u.size + 1, self.window)

    def per_window(self, s: np.ndarray) -> np.ndarray:
        """Window means of a per-interval signal (itself when not windowed)."""
        if not self.window:
            return s
        b = self.bounds
        c = np.r_[0.0, np.cumsum(s)]
        out = (c[b[1:]] - c[b[:-1]]) / self.window
        return out if self.keep is None else out[self.keep]


def delayed(s: np.ndarray, delay_samples: float) -> np.ndarray:
    """``s`` delayed by a fractional number of samples (zero before the start): a dead
    time that ends inside a sample gives that sample the time-weighted mix of the old
    and the new input, as the simulator's split periods do."""
    if delay_samples <= 0:
        return s
    n = int(math.floor(delay_samples))
    phi = delay_samples - n

    def shift(m: int) -> np.ndarray:
        # Along the first axis (a 2-D ``s`` is one column per signal).
        out = np.zeros_like(s, dtype=float)
        if m < len(s):
            out[m:] = s[: len(s) - m]
        return out

    return shift(n) if phi < 1e-9 else (1.0 - phi) * shift(n) + phi * shift(n + 1)


def signals(
    rec: Recording,
    cutoff_hz: float | None = None,
    window_s: float | None = None,
    travel_m: tuple[float, float] | None = None,
) -> Signals:
    """Filter a recording (4th-order zero-phase Butterworth) and differentiate.

    The input ``u[k]`` is the command held over ``[t_k, t_k+1)`` (zero-order hold), so
    the signals are aligned at the middle of each interval: velocity ``(x[k+1] -
    x[k]) / dt`` (exact for the interval), position and acceleration there; the last
    sample is dropped. Aligning at ``t_k`` instead would put every input half a sample
    late, which at the deadzone's 5 V jumps is a systematic error comparable to the
    effects looked for. ``window_s`` selects the position-increment form (see
    :func:`design`) with windows of that length; ``travel_m`` gives the end stops
    (windows within 0.5 mm of one are left out).
    """
    fs = 1.0 / rec.dt
    fc = min(50.0, 0.2 * fs / 2) if cutoff_hz is None else float(cutoff_hz)
    sos = butter(4, fc, btype="low", fs=fs, output="sos")
    xf = sosfiltfilt(sos, rec.x)
    dt = np.diff(rec.t)
    v = np.diff(xf) / dt
    x_mid = 0.5 * (xf[1:] + xf[:-1])
    t_mid = 0.5 * (rec.t[1:] + rec.t[:-1])
    a = np.gradient(v, t_mid)
    window = 0 if window_s is None else max(1, int(round(window_s / rec.dt)))
    if window and rec.n - 1 < 4 * window:
        raise DataError(
            f"{rec.name}: {rec.n} samples make fewer than 4 windows of {window_s} s: too "
            "short to fit"
        )
    sig = Signals(
        t_mid,
        rec.u[:-1],
        x_mid,
        v,
        a,
        rec.force_gain,
        sos,
        rec.dt,
        x_raw=rec.x.copy(),
        window=window,
    )
    sig = replace(sig, positions_m=positions_range(sig))
    if window and travel_m is not None:
        b = sig.bounds
        lo = np.array([rec.x[i : j + 1].min() for i, j in itertools.pairwise(b)])
        hi = np.array([rec.x[i : j + 1].max() for i, j in itertools.pairwise(b)])
        sig = replace(sig, keep=(lo > travel_m[0] + 5e-4) & (hi < travel_m[1] - 5e-4))
    return sig


def positions_range(sig: Signals) -> tuple[float, float]:
    """Where the record's carriage was (1st to 99th percentile of the position; kept by
    :func:`signals`, which every stage's copy of the signals inherits)."""
    if sig.positions_m is not None:
        return sig.positions_m
    lo, hi = np.percentile(sig.x, [1, 99])
    return float(lo), float(hi)
