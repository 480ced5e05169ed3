"""Scoring metrics: step response, deadzone time, tracking, drift and power.

One module, used by the reproduction, the leaderboard and the tests. The step-response
figures are python-control's :func:`control.step_info` definitions (10-90 % rise
time, 2 % settling time, overshoot in % of the final value), applied to the response
re-based on the step's start; a test checks the agreement.

References
----------
.. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012: Table 1
   (steady-state error, rise time, overshoot, 2 % settling time, deadzone time),
   Table 2 (offset error after the 68 s sine and 41 s triangle runs, and as a % of
   the distance travelled), "Maximum instantaneous power consumption of 360 W".
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import control
import numpy as np

__all__ = [
    "DriftMetrics",
    "PowerMetrics",
    "StepMetrics",
    "TrackingMetrics",
    "deadzone_time",
    "drift_metrics",
    "power_metrics",
    "step_metrics",
    "tracking_metrics",
]


def _as_1d(name: str, a: np.ndarray) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _check_time(t: np.ndarray, *others: tuple[str, np.ndarray]) -> None:
    if t.size < 3:
        raise ValueError(f"the signal is too short: {t.size} samples, need at least 3")
    if np.any(np.diff(t) <= 0):
        raise ValueError("time must be strictly increasing")
    for name, x in others:
        if x.shape != t.shape:
            raise ValueError(f"{name} has {x.size} samples but time has {t.size}")


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures ([1] Table 1), python-control definitions."""

    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    steady_state_error_m: float
    final_value_m: float

    def as_dict(self) -> dict[str, float]:
        """Field name -> value."""
        return asdict(self)


def step_metrics(
    t_s: np.ndarray,
    y_m: np.ndarray,
    *,
    target_m: float,
    step_time_s: float = 0.0,
    initial_m: float = 0.0,
    tail_s: float = 0.5,
) -> StepMetrics:
    """Rise time, overshoot, settling time and steady-state error of a step response.

    The response after ``step_time_s`` is re-based (``y - initial_m``, time from the
    step) and passed to :func:`control.step_info` with the step's size as the final
    value, so overshoot and settling are relative to where the arm was told to go,
    as a control engineer reads a step response; the steady-state error is
    ``target - mean(y over the last tail_s)``.

    Raises
    ------
    ValueError
        If the signal ends before the response has a settled tail (the last
        ``tail_s`` must start after the step), or the step has zero size.
    """
    t = _as_1d("t_s", t_s)
    y = _as_1d("y_m", y_m)
    _check_time(t, ("y_m", y))
    size = target_m - initial_m
    if size == 0:
        raise ValueError("target_m equals initial_m: a zero step has no step metrics")
    after = t >= step_time_s
    if t[-1] - tail_s <= step_time_s or np.count_nonzero(after) < 3:
        raise ValueError(
            f"the signal is too short to contain a settled step: it ends at {t[-1]:g} s, "
            f"the step is at {step_time_s:g} s and the settled tail needs {tail_s:g} s"
        )
    tt = t[after] - step_time_s
    yy = y[after] - initial_m
    info = control.step_info(yy, timepts=tt, final_output=size)
    tail = t >= t[-1] - tail_s
    final = float(np.mean(y[tail]))
    return StepMetrics(
        rise_time_s=float(info["RiseTime"]),
        overshoot_pct=float(info["Overshoot"]),
        settling_time_s=float(info["SettlingTime"]),
        steady_state_error_m=float(target_m - final),
        final_value_m=final,
    )


def deadzone_time(
    t_s: np.ndarray,
    reference_m: np.ndarray,
    position_m: np.ndarray,
    *,
    still_speed_m_s: float = 1e-3,
    skip_first: int = 1,
) -> float:
    """Mean time the arm stays stationary at the reversals of a periodic reference.

    [1]: "The deadzone time is the duration that the system remains stationary due to
    non-linear friction, and is most evident in the sinusoidal response." At each
    reversal of the reference (its velocity changes sign), find the run of samples
    around it in which the carriage's speed is below ``still_speed_m_s``; its length
    is that reversal's deadzone time (the run may start before the reversal, for an
    arm that leads its reference). Returns the mean over the reversals (the first
    ``skip_first`` are skipped: the start-up transient). A reversal where the arm
    never stops counts as 0.
    """
    t = _as_1d("t_s", t_s)
    r = _as_1d("reference_m", reference_m)
    x = _as_1d("position_m", position_m)
    _check_time(t, ("reference_m", r), ("position_m", x))
    dr = np.diff(r)
    sgn = np.sign(dr)
    nz = np.flatnonzero(sgn != 0)
    if nz.size < 2:
        raise ValueError("the reference has no reversal: deadzone time needs a periodic reference")
    flips = nz[1:][sgn[nz[1:]] != sgn[nz[:-1]]]
    if flips.size < skip_first + 1:
        raise ValueError("the reference has too few reversals for a deadzone time")
    # Search window after each reversal: half the spacing between reversals (the arm
    # stops after the reference turns, by the loop's lag, but before the next turn).
    window = int(np.median(np.diff(flips))) // 2 if flips.size > 1 else t.size
    speed = np.abs(np.diff(x)) / np.diff(t)
    still = speed < still_speed_m_s
    durations = []
    # Still runs as [start, end) sample ranges of the speed signal.
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    run_start, run_end = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for i in flips[skip_first:]:
        # The run around the reversal: one that contains it, else the nearest one that
        # starts or ends within the window (an arm that lags stops after the reference
        # turns, one that leads stops before).
        near = (run_end > i - window) & (run_start < i + window)
        if not np.any(near):
            durations.append(0.0)
            continue
        cand_s, cand_e = run_start[near], run_end[near]
        dist = np.where(
            (cand_s <= i) & (i < cand_e), 0, np.minimum(np.abs(cand_s - i), np.abs(cand_e - i))
        )
        j = int(np.argmin(dist))
        k_end = min(int(cand_e[j]), t.size - 1)
        durations.append(float(t[k_end] - t[int(cand_s[j])]))
    return float(np.mean(durations))


@dataclass(frozen=True)
class TrackingMetrics:
    """RMS and maximum tracking error (m)."""

    rms_m: float
    max_m: float


def tracking_metrics(reference_m: np.ndarray, position_m: np.ndarray) -> TrackingMetrics:
    """RMS and max of ``reference - position`` (same instants)."""
    r = _as_1d("reference_m", reference_m)
    x = _as_1d("position_m", position_m)
    if r.shape != x.shape or r.size == 0:
        raise ValueError(
            "reference_m and position_m must have the same non-zero length, "
            f"got {r.size} and {x.size}"
        )
    e = r - x
    return TrackingMetrics(rms_m=float(np.sqrt(np.mean(e * e))), max_m=float(np.max(np.abs(e))))


@dataclass(frozen=True)
class DriftMetrics:
    """The paper's drift protocol ([1] Table 2)."""

    offset_m: float
    distance_m: float
    offset_pct: float


def drift_metrics(true_position_m: np.ndarray, encoder_m: np.ndarray) -> DriftMetrics:
    """Offset at the end of a run and as % of the distance travelled.

    The offset is what the controller does not know: the carriage's true position
    minus the encoder's reading at the end of the run (the accumulated count error;
    the paper recorded it at the end of each test). Distance: the carriage's total
    travel ``sum |dx|``.
    """
    x = _as_1d("true_position_m", true_position_m)
    enc = _as_1d("encoder_m", encoder_m)
    if x.shape != enc.shape or x.size < 2:
        raise ValueError("true_position_m and encoder_m must have the same length >= 2")
    offset = float(x[-1] - enc[-1])
    distance = float(np.sum(np.abs(np.diff(x))))
    pct = 100.0 * abs(offset) / distance if distance > 0 else float("nan")
    return DriftMetrics(offset_m=offset, distance_m=distance, offset_pct=pct)


@dataclass(frozen=True)
class PowerMetrics:
    """Electrical figures of a run (per axis or summed over the arm)."""

    mean_power_w: float
    peak_power_w: float
    energy_j: float
    copper_loss_j: float


def power_metrics(
    energy_j: np.ndarray, peak_power_w: np.ndarray, copper_loss_j: np.ndarray, dt_s: float
) -> PowerMetrics:
    """From the env's per-step ``info["energy_j"]``, ``["peak_power_w"]`` and
    ``["copper_loss_j"]``: total energy, copper loss, mean and peak electrical power.

    For the whole arm, pass the per-step sums over the axes (the peak of the sum is
    bounded by the sum of the per-axis peaks; the env reports the exact per-axis
    peaks, and :func:`power_metrics` of the sum uses the sum of the peaks).
    """
    e = _as_1d("energy_j", energy_j)
    p = _as_1d("peak_power_w", peak_power_w)
    cu = _as_1d("copper_loss_j", copper_loss_j)
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    total = float(np.sum(e))
    return PowerMetrics(
        mean_power_w=total / (e.size * dt_s),
        peak_power_w=float(np.max(np.abs(p))) if p.size else 0.0,
        energy_j=total,
        copper_loss_j=float(np.sum(cu)),
    )
