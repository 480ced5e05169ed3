"""``telesurg leaderboard``: every controller over a grid of scenarios, on held-out seeds.

A cell is one controller in one scenario (command latency, IR noise, reference), run on
every evaluation seed (never used in training: agents train on seeds < 10 000 and
evaluate during training on 10 000+; the leaderboard uses 20 000+). Each cell's row
holds the mean and 95 % confidence interval (Student t) over the seeds of the tracking
RMS against the surgeon's true motion at the same instant (so latency counts), the RMS
against the reference as received, max error, drift, energy, peak power and, for the
step, rise / overshoot / settling (relative to the surgeon's step, latency included).

``DIR/leaderboard.csv`` is rewritten atomically after every finished cell: an
interrupted run leaves the previous file whole, and a rerun skips the cells already in
it (same controller, scenario, seeds and configuration hash). Cells run in parallel on
the local cores, or on a Ray cluster (``ray_address``; Ray is an optional extra).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import subprocess
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents import trained_dir

__all__ = [
    "COLUMNS",
    "Cell",
    "Scenario",
    "available_controllers",
    "code_version",
    "grid",
    "run_cell",
    "run_leaderboard",
]

#: The committed agents (package data, found by ``importlib.resources``).
AGENT_DIR = trained_dir()
LATENCIES_MS = (0, 100, 250, 500)
REFERENCES = ("step", "sine", "triangle", "surgeon")
EVAL_SEED_BASE = 20_000
#: The classic controllers on the board (registry names).
CLASSIC = (
    "paper_pi",
    "pi_ff",
    "pi_ff_brake",
    "tuned_pi",
    "smith_pi",
    "lqi",
    "predictive",
    "predictive_brake",
)
STEP_AMPLITUDE_M = 0.05
STEP_START_S = 0.1
#: Scenario env settings shared by every cell: the paper's z axis and encoder, the IR
#: camera, 20 periods of reference history (what the trained agents observe).
BASE_ENV: dict[str, Any] = {"axis": "z", "encoder": "single_channel", "ref_history": 20}

COLUMNS = (
    "controller",
    "latency_ms",
    "ir_noise",
    "reference",
    "n_seeds",
    "tracking_rms_mm_mean",
    "tracking_rms_mm_ci95",
    "received_rms_mm_mean",
    "received_rms_mm_ci95",
    "max_error_mm_mean",
    "drift_mm_mean",
    "energy_j_mean",
    "peak_power_w_mean",
    "rise_time_s_mean",
    "overshoot_pct_mean",
    "settling_time_s_mean",
    "duration_s",
    "seeds",
    "config_hash",
    "code_version",
)


@dataclass(frozen=True)
class Scenario:
    """One column of the grid."""

    latency_ms: int
    ir_noise: bool
    reference: str

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` keyword arguments of this scenario."""
        ref: Any = self.reference
        if self.reference == "step":
            ref = {"kind": "step", "amplitude_m": STEP_AMPLITUDE_M, "start_s": STEP_START_S}
        return {
            **BASE_ENV,
            "reference": ref,
            "command_latency_s": self.latency_ms / 1000.0,
            "ir_noise": self.ir_noise,
        }


@dataclass(frozen=True)
class Cell:
    """One controller in one scenario, over ``seeds``."""

    controller: str
    scenario: Scenario
    seeds: tuple[int, ...]
    duration_s: float

    def row_key(self, agent_dir: Path) -> tuple[str, str, str, str, str, str]:
        """The identity of this cell's CSV row (see :func:`_row_key`)."""
        s = self.scenario
        return (
            self.controller,
            str(s.latency_ms),
            str(s.ir_noise),
            s.reference,
            " ".join(map(str, self.seeds)),
            _config_hash(self, agent_dir),
        )


def grid(full: bool = False) -> list[Scenario]:
    """The quick grid (latencies x IR noise on x step and surgeon references) or the
    full grid (latencies x IR noise off/on x all four references)."""
    noises = (False, True) if full else (True,)
    refs = REFERENCES if full else ("step", "surgeon")
    return [Scenario(lat, noise, ref) for lat in LATENCIES_MS for noise in noises for ref in refs]


def available_controllers(agent_dir: Path = AGENT_DIR) -> list[str]:
    """Classic controllers and every trained agent (``agent:<folder name>``)."""
    agents = sorted(f"agent:{p.name}" for p in agent_dir.glob("*") if (p / "agent.json").is_file())
    return [*CLASSIC, *agents]


def code_version() -> str:
    """Package version and git commit (``+dirty`` when the tree has changes)."""
    from telesurg_env import __version__

    # The git commit only of a source checkout: an installed copy sits in
    # site-packages, which may lie inside some other repository.
    root = Path(__file__).resolve().parents[1]
    if not (root / "pyproject.toml").is_file():
        return __version__
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        return f"{__version__}+{sha}{'.dirty' if dirty else ''}"
    except (OSError, subprocess.CalledProcessError):
        return __version__


def _config_hash(cell: Cell, agent_dir: Path) -> str:
    blob: dict[str, Any] = {
        "scenario": cell.scenario.env_kwargs(),
        "controller": cell.controller,
        "duration": cell.duration_s,
    }
    if cell.controller.startswith("agent:"):
        meta = json.loads((agent_dir / cell.controller[6:] / "agent.json").read_text())
        blob["agent"] = meta.get("config_hash")
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _ci95(values: Sequence[float]) -> float:
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return math.nan
    return float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def _make_controller(name: str, env: Any, agent_dir: Path) -> Any:
    from baselines.registry import make_controller

    if name.startswith("agent:"):
        from agents.policy import load_agent

        return load_agent(agent_dir / name[6:], env)
    u = env.unwrapped
    cfg = u.config
    return make_controller(
        name,
        u.params,
        dt=u.dt,
        command_latency_s=cfg.command_latency_s,
        loop_latency_s=cfg.actuation_latency_s + cfg.sensor_latency_s,
    )


def run_cell(cell: Cell, agent_dir: Path = AGENT_DIR) -> dict[str, Any]:
    """Run one cell on all its seeds; return its CSV row (without ``code_version``)."""
    import gymnasium as gym
    import torch

    import telesurg_env  # noqa: F401
    from telesurg.evaluate import rollout
    from telesurg.metrics import drift_metrics, step_metrics, tracking_metrics

    torch.set_num_threads(1)
    n = int(round(cell.duration_s / 0.01))
    per: dict[str, list[float]] = {
        k: [] for k in ("rms", "recv", "max", "drift", "energy", "peak", "rise", "os", "settle")
    }
    for seed in cell.seeds:
        env = gym.make("TeleSurg/LeadScrew-v0", max_episode_steps=n, **cell.scenario.env_kwargs())
        ctrl = _make_controller(cell.controller, env, agent_dir)
        tr = rollout(ctrl, seed=seed, duration_s=cell.duration_s, env=env)
        env.close()
        x, s, r = tr["true_position_m"], tr["surgeon_position_m"], tr["received_reference_m"]
        tm = tracking_metrics(s, x)
        per["rms"].append(tm.rms_m * 1e3)
        per["max"].append(tm.max_m * 1e3)
        per["recv"].append(tracking_metrics(r, x).rms_m * 1e3)
        per["drift"].append(abs(drift_metrics(x, tr.encoder_m).offset_m) * 1e3)
        per["energy"].append(float(np.sum(tr["energy_j"])))
        per["peak"].append(float(np.max(tr["peak_power_w"])))
        if cell.scenario.reference == "step" and not tr.terminated:
            try:
                m = step_metrics(tr.t_s, x, target_m=STEP_AMPLITUDE_M, step_time_s=STEP_START_S)
                per["rise"].append(m.rise_time_s)
                per["os"].append(m.overshoot_pct)
                per["settle"].append(m.settling_time_s)
            except ValueError:
                pass

    def mean(k: str) -> float:
        v = np.asarray(per[k], dtype=np.float64)
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else math.nan

    s = cell.scenario
    return {
        "controller": cell.controller,
        "latency_ms": s.latency_ms,
        "ir_noise": s.ir_noise,
        "reference": s.reference,
        "n_seeds": len(cell.seeds),
        "tracking_rms_mm_mean": mean("rms"),
        "tracking_rms_mm_ci95": _ci95(per["rms"]),
        "received_rms_mm_mean": mean("recv"),
        "received_rms_mm_ci95": _ci95(per["recv"]),
        "max_error_mm_mean": mean("max"),
        "drift_mm_mean": mean("drift"),
        "energy_j_mean": mean("energy"),
        "peak_power_w_mean": mean("peak"),
        "rise_time_s_mean": mean("rise"),
        "overshoot_pct_mean": mean("os"),
        "settling_time_s_mean": mean("settle"),
        "duration_s": cell.duration_s,
        "seeds": " ".join(map(str, cell.seeds)),
        "config_hash": _config_hash(cell, agent_dir),
    }


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or list(reader.fieldnames) != list(COLUMNS):
            raise ValueError(
                f"{path} is not a leaderboard CSV of this version (columns differ); move it away"
            )
        return list(reader)


def _row_key(row: dict[str, Any]) -> tuple[str, str, str, str, str, str]:
    return (
        str(row["controller"]),
        str(row["latency_ms"]),
        str(row["ir_noise"]),
        str(row["reference"]),
        str(row["seeds"]),
        str(row["config_hash"]),
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _write(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    from telesurg.io import atomic_write_csv

    def order(r: dict[str, Any]) -> tuple[str, str, int, str]:
        return (str(r["reference"]), str(r["ir_noise"]), int(r["latency_ms"]), str(r["controller"]))

    atomic_write_csv(
        path, COLUMNS, [[_fmt(r[c]) for c in COLUMNS] for r in sorted(rows, key=order)]
    )


def run_leaderboard(
    out_dir: Path,
    *,
    controllers: Sequence[str] | None = None,
    full: bool = False,
    n_seeds: int = 5,
    duration_s: float = 10.0,
    workers: int | None = None,
    ray_address: str | None = None,
    agent_dir: Path = AGENT_DIR,
    progress: bool = True,
    scenarios: Sequence[Scenario] | None = None,
) -> Path:
    """Run the grid; write ``leaderboard.csv``, ``leaderboard.md`` and ``leaderboard.png``.

    Validates every controller name (and loads every agent) before anything is written.
    """
    known = available_controllers(agent_dir)
    names = list(known if controllers is None else controllers)
    for name in names:
        if name not in known:
            raise ValueError(f"unknown controller {name!r}; available: {known}")
    if not 2 <= n_seeds <= 1000:
        raise ValueError(f"n_seeds must be in [2, 1000] (a 95 % interval needs two), got {n_seeds}")
    if not duration_s > 1.0:
        raise ValueError(f"duration_s must be > 1 s, got {duration_s!r}")
    _check_agents(names, agent_dir)
    seeds = tuple(EVAL_SEED_BASE + i for i in range(n_seeds))
    cells = [Cell(c, s, seeds, float(duration_s)) for s in (scenarios or grid(full)) for c in names]
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "leaderboard.csv"
    rows = _read_rows(csv_path)
    done = {_row_key(r) for r in rows}
    todo = [c for c in cells if c.row_key(agent_dir) not in done]
    version = code_version()
    for row in _execute(todo, agent_dir, workers, ray_address, progress):
        row["code_version"] = version
        rows.append(row)
        _write(csv_path, rows)
    if not csv_path.exists():
        _write(csv_path, rows)
    wanted = {c.row_key(agent_dir) for c in cells}
    current = [r for r in _read_rows(csv_path) if _row_key(r) in wanted]
    _summaries(out_dir, current)
    return csv_path


def _check_agents(names: Sequence[str], agent_dir: Path) -> None:
    import gymnasium as gym

    import telesurg_env  # noqa: F401
    from agents.policy import load_agent

    for name in names:
        if name.startswith("agent:"):
            env = gym.make("TeleSurg/LeadScrew-v0", **Scenario(0, True, "surgeon").env_kwargs())
            load_agent(agent_dir / name[6:], env)
            env.close()


def _execute(
    cells: list[Cell], agent_dir: Path, workers: int | None, ray_address: str | None, progress: bool
) -> Iterable[dict[str, Any]]:
    from tqdm import tqdm

    bar = tqdm(total=len(cells), desc="leaderboard cells", disable=not progress)
    if not cells:
        bar.close()
        return
    if ray_address is not None:
        import ray

        ray.init(
            address=None if ray_address == "local" else ray_address,
            ignore_reinit_error=True,
            include_dashboard=False,
            num_cpus=workers if ray_address == "local" else None,
        )
        remote = ray.remote(num_cpus=1)(run_cell)
        pending = [remote.remote(c, agent_dir) for c in cells]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            bar.update(1)
            yield ray.get(ready[0])
        bar.close()
        return
    n = workers or os.cpu_count() or 1
    if n == 1:
        for c in cells:
            yield run_cell(c, agent_dir)
            bar.update(1)
        bar.close()
        return
    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = [pool.submit(run_cell, c, agent_dir) for c in cells]
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            bar.update(1)
            yield fut.result()
    bar.close()


def _summaries(out_dir: Path, rows: list[dict[str, str]]) -> None:
    from telesurg.io import atomic_write_text

    lines = [
        "# Leaderboard",
        "",
        "Tracking RMS (mm) of the carriage's true position against the surgeon's true "
        "motion at the same instant, mean ± 95 % CI over the evaluation seeds; z axis, "
        "paper's single-channel encoder, deadzone on.",
        "",
    ]
    refs = sorted({r["reference"] for r in rows})
    for ref in refs:
        for noise in sorted({r["ir_noise"] for r in rows if r["reference"] == ref}):
            sub = [r for r in rows if r["reference"] == ref and r["ir_noise"] == noise]
            lats = sorted({int(r["latency_ms"]) for r in sub})
            ctrls = list(dict.fromkeys(r["controller"] for r in sub))
            lines += [f"## reference = {ref}, IR noise = {noise}", ""]
            lines.append("| controller | " + " | ".join(f"{lat} ms" for lat in lats) + " |")
            lines.append("|---|" + "---|" * len(lats))
            for c in ctrls:
                cells = []
                for lat in lats:
                    hit = [r for r in sub if r["controller"] == c and int(r["latency_ms"]) == lat]
                    cells.append(
                        f"{float(hit[0]['tracking_rms_mm_mean']):.2f} "
                        f"± {float(hit[0]['tracking_rms_mm_ci95']):.2f}"
                        if hit
                        else "-"
                    )
                lines.append(f"| {c} | " + " | ".join(cells) + " |")
            lines.append("")
    atomic_write_text(out_dir / "leaderboard.md", "\n".join(lines) + "\n")
    _plot(out_dir / "leaderboard.png", rows)


def _plot(path: Path, rows: list[dict[str, str]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    refs = sorted({r["reference"] for r in rows})
    if not refs:
        return
    fig, axes = plt.subplots(1, len(refs), figsize=(5 * len(refs), 4), squeeze=False)
    for ax, ref in zip(axes[0], refs, strict=True):
        sub = [r for r in rows if r["reference"] == ref and r["ir_noise"] == "True"] or [
            r for r in rows if r["reference"] == ref
        ]
        for c in dict.fromkeys(r["controller"] for r in sub):
            pts = sorted(
                (
                    int(r["latency_ms"]),
                    float(r["tracking_rms_mm_mean"]),
                    float(r["tracking_rms_mm_ci95"]),
                )
                for r in sub
                if r["controller"] == c
            )
            lat, m, ci = (np.array(v) for v in zip(*pts, strict=True))
            ax.errorbar(
                lat,
                m,
                yerr=np.nan_to_num(ci),
                marker="o",
                capsize=3,
                label=c,
                ls="--" if c.startswith("agent:") else "-",
            )
        ax.set_xlabel("command latency (ms)")
        ax.set_ylabel("tracking RMS vs. surgeon (mm)")
        ax.set_yscale("log")
        ax.set_title(f"reference: {ref}")
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
