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
it (same controller, scenario, seeds, configuration hash and code version; an agent's
configuration hash covers the bytes of its ``model.zip``, its training seed and its
config hash, a plug-in controller's the bytes of its module). Cells run in parallel on
the local cores, or on a Ray cluster (``ray_address``; Ray is an optional extra).

Besides the registry's classic controllers and the committed agents, the board takes
plug-in controllers (``"MODULE:FACTORY"``: ``FACTORY(env)`` returns an object with
SB3's ``predict``) and agent files (``agents=[PATH]``: a plain SB3 ``.zip``, with an
optional ``agent.json`` beside it); see docs/leaderboard.md. A plug-in or agent that
fails to load, or a cell that fails to run, is skipped with a one-line warning.

An episode that ends at an end stop is scored over the full intended duration with its
error held at the last value (:meth:`telesurg.evaluate.Trajectory.held_error_m`), and
counted in the row's ``hit_end_stop`` column.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import importlib
import json
import math
import os
import subprocess
import sys
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents import trained_dir

__all__ = [
    "COLUMNS",
    "Cell",
    "Entry",
    "Scenario",
    "available_controllers",
    "check_controllers",
    "code_version",
    "file_sha256",
    "grid",
    "is_plugin",
    "load_plugin",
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
    "hit_end_stop",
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
    """One controller in one scenario, over ``seeds``.

    ``source`` is the agent's folder or zip for an agent (``None``: the committed agent
    ``agent_dir/<name>``, or a classic / plug-in controller); ``env_overrides`` the
    agent's env kwargs the board applies (``ref_history``, ``dt``); ``fingerprint`` what
    identifies the controller's content beyond its name (model bytes, training seed,
    config hash; a plug-in module's bytes), so a changed agent is recomputed.
    """

    controller: str
    scenario: Scenario
    seeds: tuple[int, ...]
    duration_s: float
    source: str | None = None
    env_overrides: tuple[tuple[str, Any], ...] = field(default=())
    fingerprint: str = ""

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` keyword arguments of this cell (scenario + agent overrides)."""
        return {**self.scenario.env_kwargs(), **dict(self.env_overrides)}

    def config_hash(self) -> str:
        """A short hash of everything that defines the cell's numbers but the seeds."""
        blob = {
            "scenario": self.env_kwargs(),
            "controller": self.controller,
            "duration": self.duration_s,
            "fingerprint": self.fingerprint,
        }
        return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[
            :12
        ]

    def row_key(self, version: str) -> tuple[str, ...]:
        """The identity of this cell's CSV row under code version ``version``."""
        s = self.scenario
        return (
            self.controller,
            str(s.latency_ms),
            str(s.ir_noise),
            s.reference,
            " ".join(map(str, self.seeds)),
            self.config_hash(),
            version,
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


@functools.lru_cache(maxsize=256)
def _file_sha256(path: str, mtime_ns: int, size: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (cached on path, modification time and size)."""
    st = path.stat()
    return _file_sha256(str(path.resolve()), st.st_mtime_ns, st.st_size)


def _one_line(message: str) -> str:
    """``message`` with its own newlines folded, at most 400 characters."""
    return " ".join(str(message).split())[:400]


def _warn(message: str) -> None:
    """A one-line warning on stderr."""
    print(f"telesurg leaderboard: warning: {_one_line(message)}", file=sys.stderr)


def is_plugin(name: str) -> bool:
    """Whether ``name`` names a plug-in controller ``MODULE:FACTORY``."""
    return ":" in name and not name.startswith("agent:")


def load_plugin(spec: str) -> tuple[Any, Path | None]:
    """The factory ``FACTORY`` of module ``MODULE`` (``spec = "MODULE:FACTORY"``) and the
    module's file. The current folder is put on ``sys.path`` first (as ``python -m``
    does), so a module beside the user's shell is found."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ValueError(f"--controller {spec!r}: a plug-in is MODULE:FACTORY")
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)
    module = importlib.import_module(module_name)
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"{spec}: {attr} is not callable")
    src = getattr(module, "__file__", None)
    return obj, (Path(src) if src else None)


def _ci95(values: Sequence[float]) -> float:
    from scipy import stats

    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return math.nan
    return float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def _make_controller(cell: Cell, env: Any, agent_dir: Path) -> Any:
    from baselines.registry import make_controller

    name = cell.controller
    if cell.source is not None or name.startswith("agent:"):
        from agents.policy import load_agent

        return load_agent(Path(cell.source) if cell.source else agent_dir / name[6:], env)
    if is_plugin(name):
        factory, _ = load_plugin(name)
        ctrl = factory(env)
        if not callable(getattr(ctrl, "predict", None)):
            raise TypeError(f"{name} returned {type(ctrl).__name__}, which has no predict()")
        return ctrl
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
    """Run one cell on all its seeds; return its CSV row (without ``code_version``).

    The time limit is the cell's duration in the env's own periods (its ``dt``). An
    episode that hits an end stop is scored over the full duration with its error held
    at the last value, and counted in ``hit_end_stop``.
    """
    import torch

    from telesurg.evaluate import make_episode_env, rollout
    from telesurg.metrics import drift_metrics, step_metrics, tracking_metrics

    torch.set_num_threads(1)
    per: dict[str, list[float]] = {
        k: [] for k in ("rms", "recv", "max", "drift", "energy", "peak", "rise", "os", "settle")
    }
    stopped = 0
    for seed in cell.seeds:
        env = make_episode_env(duration_s=cell.duration_s, **cell.env_kwargs())
        ctrl = _make_controller(cell, env, agent_dir)
        tr = rollout(ctrl, seed=seed, duration_s=cell.duration_s, env=env)
        env.close()
        x = tr["true_position_m"]
        stopped += tr.hit_end_stop
        # The metrics of an error signal e: RMS and max of e - 0.
        e = tr.held_error_m("surgeon_position_m")
        tm = tracking_metrics(e, np.zeros_like(e))
        per["rms"].append(tm.rms_m * 1e3)
        per["max"].append(tm.max_m * 1e3)
        e_recv = tr.held_error_m("received_reference_m")
        per["recv"].append(tracking_metrics(e_recv, np.zeros_like(e_recv)).rms_m * 1e3)
        per["drift"].append(abs(drift_metrics(x, tr.encoder_m).offset_m) * 1e3)
        per["energy"].append(float(np.sum(tr["energy_j"])))
        per["peak"].append(float(np.max(tr["peak_power_w"])))
        if cell.scenario.reference == "step" and not tr.terminated:
            try:
                m = step_metrics(tr.t_s, x, target_m=STEP_AMPLITUDE_M, step_time_s=STEP_START_S)
                per["rise"].append(m.rise_time_s)
                per["os"].append(m.overshoot_pct)
                per["settle"].append(m.settling_time_s)
            except (ValueError, IndexError):
                # No step response to measure (python-control's step_info raises
                # IndexError on a response that never reaches the rise band): NaN.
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
        "hit_end_stop": int(stopped),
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
        "config_hash": cell.config_hash(),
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


def _row_key(row: dict[str, Any]) -> tuple[str, ...]:
    return (
        str(row["controller"]),
        str(row["latency_ms"]),
        str(row["ir_noise"]),
        str(row["reference"]),
        str(row["seeds"]),
        str(row["config_hash"]),
        str(row["code_version"]),
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _write(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    from telesurg_env.io import atomic_write_csv

    def order(r: dict[str, Any]) -> tuple[str, str, int, str]:
        return (str(r["reference"]), str(r["ir_noise"]), int(r["latency_ms"]), str(r["controller"]))

    atomic_write_csv(
        path, COLUMNS, [[_fmt(r[c]) for c in COLUMNS] for r in sorted(rows, key=order)]
    )


def run_leaderboard(
    out_dir: Path,
    *,
    controllers: Sequence[str] | None = None,
    agents: Sequence[Path | str] = (),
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

    Parameters
    ----------
    out_dir : Path
        Output folder; a ``leaderboard.csv`` already there is resumed.
    controllers : sequence of str, optional
        Registry names, committed agents (``agent:<folder>``) and plug-ins
        (``MODULE:FACTORY``). Default: every classic controller and committed agent.
    agents : sequence of path
        Agent files (a plain SB3 ``.zip`` or a folder with ``model.zip``), with an
        optional ``agent.json`` beside; each becomes a row ``agent:<name>``.
    n_seeds : int
        Evaluation seeds per cell, in [2, 1000] (default 5).
    duration_s : float
        Episode length in s, > 1 (default 10).

    Unknown registry names and bad numbers raise ``ValueError`` before anything is
    written. A plug-in or agent that cannot be loaded, and a cell that fails, are
    skipped with a one-line warning on stderr.
    """
    if not 2 <= n_seeds <= 1000:
        raise ValueError(f"n_seeds must be in [2, 1000] (a 95 % interval needs two), got {n_seeds}")
    if not duration_s > 1.0:
        raise ValueError(f"duration_s must be > 1 s, got {duration_s!r}")
    known = available_controllers(agent_dir)
    names = list(known if controllers is None else controllers)
    for name in names:
        if name not in known and not is_plugin(name):
            raise ValueError(f"unknown controller {name!r}; available: {known} or MODULE:FACTORY")
    scen = list(scenarios or grid(full))
    entries, skipped = check_controllers(names, agents, agent_dir=agent_dir, scenario=scen[0])
    if not entries:
        raise ValueError(f"no controller left to run: {'; '.join(skipped)}")
    for message in skipped:
        _warn(message)
    seeds = tuple(EVAL_SEED_BASE + i for i in range(n_seeds))
    cells = [
        Cell(e.name, s, seeds, float(duration_s), e.source, e.env_overrides, e.fingerprint)
        for s in scen
        for e in entries
    ]
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "leaderboard.csv"
    rows = _read_rows(csv_path)
    version = code_version()
    done = {_row_key(r) for r in rows}
    todo = [c for c in cells if c.row_key(version) not in done]
    for row in _execute(todo, agent_dir, workers, ray_address, progress):
        row["code_version"] = version
        rows.append(row)
        _write(csv_path, rows)
    if not csv_path.exists():
        _write(csv_path, rows)
    wanted = {c.row_key(version) for c in cells}
    current = [r for r in _read_rows(csv_path) if _row_key(r) in wanted]
    _summaries(out_dir, current)
    return csv_path


@dataclass(frozen=True)
class Entry:
    """A controller on the board, checked: its row name and what a cell needs."""

    name: str
    source: str | None = None
    env_overrides: tuple[tuple[str, Any], ...] = ()
    fingerprint: str = ""


def _agent_labels(paths: Sequence[Path]) -> list[str]:
    """Row names of agent files: the folder of a ``model.zip``, else the zip's stem,
    with as many parent folders as it takes to tell them apart (the RL Zoo names every
    model ``<env>.zip``)."""

    def parts(path: Path) -> tuple[str, ...]:
        model = path / "model.zip" if path.is_dir() else path
        p = model.resolve().with_suffix("").parts
        return p[:-1] if model.name == "model.zip" else p

    all_parts = [parts(Path(p)) for p in paths]
    labels = [p[-1] for p in all_parts]
    for k in range(2, max((len(p) for p in all_parts), default=1) + 1):
        dup = {lab for lab in labels if labels.count(lab) > 1}
        if not dup:
            break
        labels = [
            "/".join(p[-k:]) if lab in dup else lab
            for p, lab in zip(all_parts, labels, strict=True)
        ]
    return labels


def _agent_entry(name: str, path: Path, scenario: Scenario) -> Entry:
    """Load the agent at ``path`` on ``scenario``'s env (with its overrides)."""
    from agents.policy import infer_ref_history, load_agent, read_agent
    from telesurg.evaluate import make_episode_env

    files = read_agent(path)
    over = tuple(sorted(infer_ref_history(files).items()))
    env = make_episode_env(duration_s=1.0, **{**scenario.env_kwargs(), **dict(over)})
    try:
        load_agent(path, env)
    finally:
        env.close()
    meta = files.meta
    fingerprint = json.dumps(
        {
            "model_sha256": file_sha256(files.model_path),
            "seed": meta.get("seed"),
            "config_hash": meta.get("config_hash"),
            "algo": files.algo,
            "residual": meta.get("residual"),
            "residual_scale": meta.get("residual_scale"),
        },
        sort_keys=True,
    )
    return Entry(name, str(Path(path).resolve()), over, fingerprint)


def _plugin_entry(name: str, scenario: Scenario) -> Entry:
    """Import plug-in ``name``, build it on ``scenario``'s env and try one action."""
    from telesurg.evaluate import make_episode_env

    factory, source = load_plugin(name)
    env = make_episode_env(duration_s=1.0, **scenario.env_kwargs())
    try:
        ctrl = factory(env)
        if not callable(getattr(ctrl, "predict", None)):
            raise TypeError(f"the factory returned {type(ctrl).__name__}, which has no predict()")
        obs, _ = env.reset(seed=EVAL_SEED_BASE)
        action, _ = ctrl.predict(
            obs, state=None, episode_start=np.array([True]), deterministic=True
        )
        a = np.asarray(action, dtype=np.float64)
        if a.shape != env.action_space.shape or not np.all(np.isfinite(a)):
            raise ValueError(
                f"predict returned {a!r}; expected a finite action of shape "
                f"{env.action_space.shape}"
            )
    finally:
        env.close()
    fingerprint = file_sha256(source) if source is not None and source.is_file() else ""
    return Entry(name, None, (), fingerprint)


def check_controllers(
    names: Sequence[str],
    agents: Sequence[Path | str] = (),
    *,
    agent_dir: Path = AGENT_DIR,
    scenario: Scenario | None = None,
) -> tuple[list[Entry], list[str]]:
    """Resolve and check every controller before the grid runs.

    Classic names pass as they are. Committed agents, agent files and plug-ins are
    loaded on ``scenario``'s env (a plug-in also acts once). Returns the entries that
    passed and one line per entry that did not (:func:`run_leaderboard` warns with
    them and runs the rest, so one bad entry never aborts the grid).
    """
    scenario = scenario or Scenario(0, True, "surgeon")
    out: list[Entry] = []
    skipped: list[str] = []
    for name in names:
        try:
            if name.startswith("agent:"):
                out.append(_agent_entry(name, agent_dir / name[6:], scenario))
            elif is_plugin(name):
                out.append(_plugin_entry(name, scenario))
            else:
                out.append(Entry(name))
        except Exception as err:
            skipped.append(_one_line(f"skipping controller {name}: {type(err).__name__}: {err}"))
    for raw, label in zip(agents, _agent_labels([Path(a) for a in agents]), strict=True):
        path = Path(raw)
        name = f"agent:{label}"
        if any(e.name == name for e in out):
            skipped.append(f"skipping agent {path}: another agent is already named {name}")
            continue
        try:
            out.append(_agent_entry(name, path, scenario))
        except Exception as err:
            skipped.append(_one_line(f"skipping agent {path}: {type(err).__name__}: {err}"))
    return out, skipped


def _describe(cell: Cell) -> str:
    s = cell.scenario
    return f"{cell.controller} at {s.latency_ms} ms, IR noise {s.ir_noise}, {s.reference}"


def _execute(
    cells: list[Cell], agent_dir: Path, workers: int | None, ray_address: str | None, progress: bool
) -> Iterable[dict[str, Any]]:
    """Rows of the finished cells, as they finish; a failed cell is warned about and
    skipped (no row, so a rerun tries it again)."""
    from tqdm import tqdm

    bar = tqdm(total=len(cells), desc="leaderboard cells", disable=not progress)
    if not cells:
        bar.close()
        return

    def failed(cell: Cell, err: BaseException) -> None:
        _warn(f"cell {_describe(cell)} failed, skipped: {type(err).__name__}: {err}")

    if ray_address is not None:
        import ray

        ray.init(
            address=None if ray_address == "local" else ray_address,
            ignore_reinit_error=True,
            include_dashboard=False,
            num_cpus=workers if ray_address == "local" else None,
        )
        remote = ray.remote(num_cpus=1)(run_cell)
        pending = {remote.remote(c, agent_dir): c for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ready[0])
            bar.update(1)
            try:
                row = ray.get(ready[0])
            except Exception as err:
                failed(cell, err)
                continue
            yield row
        bar.close()
        return
    n = workers or os.cpu_count() or 1
    if n == 1:
        for c in cells:
            try:
                row = run_cell(c, agent_dir)
            except Exception as err:
                failed(c, err)
                row = None
            bar.update(1)
            if row is not None:
                yield row
        bar.close()
        return
    from concurrent.futures import as_completed

    with ProcessPoolExecutor(max_workers=n) as pool:
        futures = {pool.submit(run_cell, c, agent_dir): c for c in cells}
        for fut in as_completed(futures):
            bar.update(1)
            try:
                row = fut.result()
            except Exception as err:
                failed(futures[fut], err)
                continue
            yield row
    bar.close()


def _summaries(out_dir: Path, rows: list[dict[str, str]]) -> None:
    from telesurg_env.io import atomic_write_text

    lines = [
        "# Leaderboard",
        "",
        "Tracking RMS (mm) of the carriage's true position against the surgeon's true "
        "motion at the same instant, mean ± 95 % CI over the evaluation seeds; z axis, "
        "paper's single-channel encoder, deadzone on. An episode that hit an end stop "
        "is scored over the full duration with its error held at the last value; "
        "'(k/n end stop)' counts such seeds.",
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
                    if not hit:
                        cells.append("-")
                        continue
                    r0 = hit[0]
                    stops = int(r0["hit_end_stop"])
                    cells.append(
                        f"{float(r0['tracking_rms_mm_mean']):.2f} "
                        f"± {float(r0['tracking_rms_mm_ci95']):.2f}"
                        + (f" ({stops}/{r0['n_seeds']} end stop)" if stops else "")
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
