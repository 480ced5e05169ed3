"""``telesurg demo``: the paper's PI step response on the simulated arm, as CSV + PNG."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

import telesurg_env  # noqa: F401  (registers the envs)
from baselines import PaperPI
from telesurg_env.io import atomic_write_csv
from telesurg_env.observation import ENCODER, M_PER_MM
from telesurg_env.params import AxisParams

__all__ = ["DemoResult", "run_demo"]

COLUMNS = (
    "time_s",
    "surgeon_position_m",
    "received_reference_m",
    "encoder_m",
    "true_position_m",
    "true_velocity_m_s",
    "voltage_v",
    "current_a",
    "power_w",
)


@dataclass(frozen=True)
class DemoResult:
    """What the demo wrote and the headline numbers it measured."""

    csv_path: Path
    png_path: Path
    final_error_m: float
    peak_power_w: float
    rows: np.ndarray


def run_demo(
    out_dir: Path,
    *,
    axis: str = "z",
    amplitude_m: float = 0.05,
    duration_s: float = 5.0,
    seed: int = 0,
    encoder: str = "single_channel",
    params: AxisParams | None = None,
) -> DemoResult:
    """Simulate the paper's PI tracking a step on ``axis``; write CSV and plot.

    ``params`` replaces the paper's parameters of ``axis`` (an identified model, say).
    A step outside the axis's travel is run (the carriage stops at the end stop) with a
    :class:`UserWarning`; a bad ``duration_s`` or ``seed`` raises :class:`ValueError`
    before anything is written.
    """
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (a Gymnasium seed), got {seed!r}")
    n = int(round(duration_s / 0.01))
    env = gym.make(
        "TeleSurg/LeadScrew-v0",
        axis=axis,
        reference={"kind": "step", "amplitude_m": amplitude_m, "start_s": 0.1},
        encoder=encoder,
        params=params,
        max_episode_steps=n,
    )
    p = env.unwrapped.params
    if not p.travel_min_m < amplitude_m < p.travel_max_m:
        warnings.warn(
            f"a {amplitude_m * 1e3:g} mm step is outside the {axis} axis's travel "
            f"({p.travel_min_m * 1e3:g} to {p.travel_max_m * 1e3:g} mm from the centre, "
            "where the carriage starts): the carriage will stop at the end stop",
            UserWarning,
            stacklevel=2,
        )
    obs, _ = env.reset(seed=seed)
    pi = PaperPI(dt=env.unwrapped.dt)
    rows = []
    peak = 0.0
    for _ in range(n):
        action, _ = pi.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        peak = max(peak, info["peak_power_w"])
        rows.append(
            [
                info["time_s"],
                info["surgeon_position_m"],
                info["received_reference_m"],
                float(obs[ENCODER]) * M_PER_MM,
                info["true_position_m"],
                info["true_velocity_m_s"],
                info["voltage_v"],
                info["current_a"],
                info["power_w"],
            ]
        )
        if terminated or truncated:
            break
    env.close()
    data = np.array(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "demo_step_response.csv"
    png_path = out_dir / "demo_step_response.png"
    atomic_write_csv(csv_path, COLUMNS, data.tolist())
    _plot(data, png_path, axis, amplitude_m)
    return DemoResult(csv_path, png_path, float(data[-1, 1] - data[-1, 4]), peak, data)


def _plot(data: np.ndarray, path: Path, axis: str, amplitude_m: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = data[:, 0]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, data[:, 1] * 1e3, "g-", label="surgeon (true)")
    ax1.plot(t, data[:, 2] * 1e3, "r:", label="reference received (IR camera)")
    ax1.plot(t, data[:, 4] * 1e3, "b-", label="carriage (true)")
    ax1.plot(t, data[:, 3] * 1e3, color="orange", ls="--", label="encoder reading")
    ax1.set_ylabel("position (mm)")
    ax1.set_title(
        f"Paper PI (Kp=55 V/m, Ki=150 V/(m.s)), {amplitude_m * 1e3:.0f} mm step, {axis} axis"
    )
    ax1.legend(loc="lower right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.plot(t, data[:, 6], "k-", label="armature command (V)")
    ax2.axhline(5.0 if axis == "z" else 0.0, color="grey", ls=":", lw=1)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("voltage (V)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
