"""``telesurg reproduce``: the paper's Tables 1 and 2 on the simulated arm, side by side.

Runs the paper's PI, with the published gains, on each simulated axis through the
paper's protocol and compares every figure with the paper's. Beside it, a calibrated
variant: the same PI with both gains multiplied by one factor, chosen (bisection) so
that the simulated z rise time equals the paper's 0.41 s. The published gains are
never changed silently; the calibrated column says what it would take.

Protocol choices (the paper does not state them):

* The test signals are generated on the arm's side (no IR camera, no latency), and the
  arm has the paper's single-channel encoder.
* Step: ``step_m`` (default 50 mm) at t = 0.1 s, 5 s long; rise, overshoot, settling
  from python-control's ``step_info``; steady-state error = |target - mean of last
  0.5 s|. ``DIR/step_amplitude.png`` shows how the figures move with the amplitude.
* Deadzone time: the 0.1 m, 0.25 Hz sine, 20 s, mean stationary time at the reversals.
* Drift ([1] Table 2): 0.1 sin(2 pi 0.25 t) for 68 s and 0.1 tri(2 pi 0.375 t) for
  41 s; offset = |true position - encoder reading| at the end, % of distance.
* Peak power: the largest instantaneous V_m I over all runs, per axis, and their sum
  for the arm (the paper's 360 W limitation).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from baselines.base import Controller
from baselines.pi import PaperPI, PIController
from telesurg.evaluate import Trajectory, rollout
from telesurg.metrics import deadzone_time, drift_metrics, step_metrics
from telesurg_env.io import atomic_write_csv, atomic_write_text
from telesurg_env.params import AXIS_NAMES, IRCameraParams, paper_axis

__all__ = ["PAPER", "ReproductionResult", "reproduce"]

#: [1] Table 1 and Table 2, per axis (x, y, z), and the 360 W limitation.
PAPER: dict[str, tuple[float, ...]] = {
    "steady_state_error_mm": (0.9, 0.313, 0.9),
    "rise_time_s": (0.35, 0.28, 0.41),
    "overshoot_pct": (16.0, 16.3, 11.9),
    "settling_time_2pct_s": (1.31, 0.95, 1.21),
    "deadzone_time_s": (0.33, 0.35, 0.33),
    "encoder_resolution_mm": (0.375, 0.313, 0.313),
    "camera_resolution_mm_per_px": (0.586, 0.586, 0.576),
    "drift_sine_offset_mm": (0.938, 3.73, 2.5),
    "drift_sine_displacement_m": (6.8, 6.8, 6.8),
    "drift_sine_offset_pct": (0.0138, 0.0549, 0.0368),
    "drift_triangle_offset_mm": (11.6, 7.34, 24.1),
    "drift_triangle_displacement_m": (4.4, 4.3, 4.4),
    "drift_triangle_offset_pct": (0.264, 0.171, 0.548),
}
PAPER_PEAK_POWER_W = 360.0
COLUMNS = (
    "figure",
    "axis",
    "paper",
    "simulation",
    "difference_pct",
    "calibrated",
    "calibrated_difference_pct",
    "extended",
    "extended_difference_pct",
)
#: The model extension of the "extended" column (published gains): the driver leaves
#: the motor open while the PWM is off, so the carriage coasts instead of braking
#: (see :class:`telesurg_env.effects.CoastingDriver`).
EXTENSION = ("coasting_driver",)
_BASE = {"ir_camera": "ideal", "encoder": "single_channel"}


@dataclass(frozen=True)
class ReproductionResult:
    """Rows of the reproduction table and where they were written."""

    rows: list[tuple[Any, ...]]
    gain_factor: float
    csv_path: Path
    markdown_path: Path
    figures: list[Path]


def _pct(sim: float, paper: float) -> float:
    return 100.0 * (sim - paper) / paper if paper else math.nan


def _run(
    axis: str,
    ctrl: Controller,
    reference: dict,
    duration_s: float,
    seed: int,
    effects: tuple[str, ...] = (),
) -> Trajectory:
    return rollout(
        ctrl,
        seed=seed,
        duration_s=duration_s,
        axis=axis,
        reference=reference,
        effects=list(effects),
        **_BASE,
    )


def _scaled(factor: float) -> Callable[[], Controller]:
    return lambda: PIController(PaperPI.KP_V_M * factor, PaperPI.KI_V_M_S * factor, dt=0.01)


def _step_ref(step_m: float) -> dict:
    return {"kind": "step", "amplitude_m": step_m, "start_s": 0.1}


def calibrate_gain_factor(step_m: float, seed: int, target_rise_s: float = 0.41) -> float:
    """The factor on both PI gains that gives the paper's z rise time in simulation."""

    def rise(factor: float) -> float:
        tr = _run("z", _scaled(factor)(), _step_ref(step_m), 5.0, seed)
        m = step_metrics(tr.t_s, tr["true_position_m"], target_m=step_m, step_time_s=0.1)
        return m.rise_time_s - target_rise_s

    lo, hi = 1.0, 64.0
    if rise(lo) <= 0:
        return lo
    while rise(hi) > 0 and hi < 4096:
        hi *= 2
    return float(brentq(rise, lo, hi, xtol=1e-3))


def _axis_figures(
    axis: str,
    make: Callable[[], Controller],
    step_m: float,
    seed: int,
    effects: tuple[str, ...] = (),
) -> dict:
    out: dict[str, float] = {}
    runs: dict[str, Trajectory] = {}
    tr = runs["step"] = _run(axis, make(), _step_ref(step_m), 5.0, seed, effects)
    m = step_metrics(tr.t_s, tr["true_position_m"], target_m=step_m, step_time_s=0.1)
    out["steady_state_error_mm"] = abs(m.steady_state_error_m) * 1e3
    out["rise_time_s"] = m.rise_time_s
    out["overshoot_pct"] = m.overshoot_pct
    out["settling_time_2pct_s"] = m.settling_time_s
    tr = runs["sine"] = _run(axis, make(), {"kind": "sine"}, 20.0, seed, effects)
    out["deadzone_time_s"] = deadzone_time(tr.t_s, tr["surgeon_position_m"], tr["true_position_m"])
    out["encoder_resolution_mm"] = paper_axis(axis).encoder_resolution_m * 1e3
    out["camera_resolution_mm_per_px"] = IRCameraParams.for_axis(axis).resolution_mm_per_px
    for name, ref, dur in (
        ("sine", {"kind": "sine"}, 68.0),
        ("triangle", {"kind": "triangle"}, 41.0),
    ):
        tr = runs[f"drift_{name}"] = _run(axis, make(), ref, dur, seed, effects)
        d = drift_metrics(tr["true_position_m"], tr.encoder_m)
        out[f"drift_{name}_offset_mm"] = abs(d.offset_m) * 1e3
        out[f"drift_{name}_displacement_m"] = d.distance_m
        out[f"drift_{name}_offset_pct"] = d.offset_pct
    out["peak_power_w"] = max(float(np.max(r["peak_power_w"])) for r in runs.values())
    return {"figures": out, "runs": runs}


def reproduce(out_dir: Path, *, step_m: float = 0.05, seed: int = 0) -> ReproductionResult:
    """Run the reproduction; write ``reproduction.csv``, ``reproduction.md`` and PNGs."""
    if not 0 < step_m <= 0.15:
        raise ValueError(f"step_m must be in (0, 0.15] m (inside the travel), got {step_m!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (a Gymnasium seed), got {seed!r}")
    factor = calibrate_gain_factor(step_m, seed)
    published = {a: _axis_figures(a, lambda: PaperPI(dt=0.01), step_m, seed) for a in AXIS_NAMES}
    calibrated = {a: _axis_figures(a, _scaled(factor), step_m, seed) for a in AXIS_NAMES}
    extended = {
        a: _axis_figures(a, lambda: PaperPI(dt=0.01), step_m, seed, EXTENSION) for a in AXIS_NAMES
    }
    rows = []
    for fig, values in PAPER.items():
        for i, axis in enumerate(AXIS_NAMES):
            paper = values[i]
            sim = published[axis]["figures"][fig]
            cal = calibrated[axis]["figures"][fig]
            ext = extended[axis]["figures"][fig]
            rows.append(
                (
                    fig,
                    axis,
                    paper,
                    sim,
                    _pct(sim, paper),
                    cal,
                    _pct(cal, paper),
                    ext,
                    _pct(ext, paper),
                )
            )
    arm = {
        k: sum(v[a]["figures"]["peak_power_w"] for a in AXIS_NAMES)
        for k, v in (("pub", published), ("cal", calibrated), ("ext", extended))
    }
    p0 = PAPER_PEAK_POWER_W
    rows.append(
        (
            "peak_power_w",
            "arm",
            p0,
            arm["pub"],
            _pct(arm["pub"], p0),
            arm["cal"],
            _pct(arm["cal"], p0),
            arm["ext"],
            _pct(arm["ext"], p0),
        )
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "reproduction.csv"
    md_path = out_dir / "reproduction.md"
    atomic_write_csv(
        csv_path, COLUMNS, [[f"{v:.6g}" if isinstance(v, float) else v for v in r] for r in rows]
    )
    atomic_write_text(md_path, _markdown(rows, factor, step_m))
    figures = _plots(out_dir, published, calibrated, factor, step_m, seed)
    return ReproductionResult(rows, factor, csv_path, md_path, figures)


def _markdown(rows: list, factor: float, step_m: float) -> str:
    lines = [
        "# The paper's Tables 1 and 2 on the simulated arm",
        "",
        f"Paper PI as published (Kp = 55 V/m, Ki = 150 V/(m.s)) and calibrated (both gains "
        f"x {factor:.2f}, so that the simulated z rise time is the paper's 0.41 s), and "
        "extended (published gains, the driver leaving the motor open while the PWM is off: "
        "coasting instead of back-EMF braking); "
        f"{step_m * 1e3:.0f} mm step, single-channel encoder, references generated on "
        "the arm's side. Difference = (simulation - paper) / paper.",
        "",
        "| figure | axis | paper | simulation | difference % | calibrated "
        "| calibrated difference % | extended | extended difference % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for fig, axis, paper, sim, dp, cal, dc, ext, de in rows:
        lines.append(
            f"| {fig} | {axis} | {paper:.4g} | {sim:.4g} | {dp:+.0f} | {cal:.4g} | {dc:+.0f} "
            f"| {ext:.4g} | {de:+.0f} |"
        )
    return "\n".join(lines) + "\n"


def _plots(
    out_dir: Path, published: dict, calibrated: dict, factor: float, step_m: float, seed: int
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    ramp = {"kind": "ramp", "slope_m_s": 0.05, "start_s": 0.1, "max_m": 0.15}
    for name, title in (("step", "Step"), ("ramp", "Ramp"), ("sine", "Sinusoidal")):
        if name == "ramp":
            pub = _run("z", PaperPI(dt=0.01), ramp, 5.0, seed)
            cal = _run("z", _scaled(factor)(), ramp, 5.0, seed)
        else:
            pub, cal = published["z"]["runs"][name], calibrated["z"]["runs"][name]
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(pub.t_s, pub["surgeon_position_m"] * 1e3, "g-", lw=1.2, label="reference")
        ax.plot(pub.t_s, pub["true_position_m"] * 1e3, "b-", label="paper PI (published gains)")
        ax.plot(
            cal.t_s, cal["true_position_m"] * 1e3, "r--", label=f"calibrated (gains x {factor:.2f})"
        )
        ax.set_xlabel("time (s)")
        ax.set_ylabel("z position (mm)")
        ax.set_title(
            f"{title} response of the z-axis lead screw (simulated; cf. the paper's figure)"
        )
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"z_{name}_response.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    # How the step figures move with the (unstated) step amplitude.
    amps = np.array([0.01, 0.025, 0.05, 0.1])
    stats = []
    for a in amps:
        tr = _run("z", PaperPI(dt=0.01), _step_ref(float(a)), 5.0, seed)
        m = step_metrics(tr.t_s, tr["true_position_m"], target_m=float(a), step_time_s=0.1)
        stats.append((m.rise_time_s, m.overshoot_pct, m.settling_time_s))
    st = np.array(stats)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    for k, (lab, paper) in enumerate(
        (("rise time (s)", 0.41), ("overshoot (%)", 11.9), ("2 % settling (s)", 1.21))
    ):
        axes[k].plot(amps * 1e3, st[:, k], "bo-", label="paper PI (simulated)")
        axes[k].axhline(paper, color="k", ls=":", label="paper, z")
        axes[k].set_xlabel("step amplitude (mm)")
        axes[k].set_ylabel(lab)
        axes[k].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("z step response vs. step amplitude (the paper does not state its amplitude)")
    fig.tight_layout()
    path = out_dir / "step_amplitude.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
