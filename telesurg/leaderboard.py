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
from baselines.registry import LEARNED_SUPERVISED as _LEARNED_SUPERVISED
from telesurg.scenarios import LATENCIES_MS, REFERENCES, TRACKS

__all__ = [
    "COLUMNS",
    "Cell",
    "Entry",
    "Scenario",
    "available_controllers",
    "check_controllers",
    "code_version",
    "file_sha256",
    "floor_cells",
    "grid",
    "is_plugin",
    "load_plugin",
    "run_cell",
    "run_leaderboard",
]

#: The committed agents (package data, found by ``importlib.resources``).
AGENT_DIR = trained_dir()
#: The references with floor rows (surgeon-type: a committed ridge predictor each).
FLOOR_REFERENCES = ("surgeon", "surgeon_sines")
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
    "ridge_pi_ff_brake",
    "ridge_lqi_brake",
)
#: The registry's controllers with a part learned offline by supervised regression
#: (not RL), :data:`baselines.registry.LEARNED_SUPERVISED`: kind ``learned_supervised``.
LEARNED_SUPERVISED = _LEARNED_SUPERVISED
#: Tracks whose floors are computed (the command channel and the plant are the env's:
#: the floors' received traces equal the cell's). ``random_plant`` has none.
FLOOR_TRACKS = ("command", "loop_latency", "ir_outliers")
STEP_AMPLITUDE_M = 0.05
STEP_START_S = 0.1
#: Scenario env settings shared by every cell: the paper's z axis and encoder, the IR
#: camera, 20 periods of reference history (what the trained agents observe).
BASE_ENV: dict[str, Any] = {"axis": "z", "encoder": "single_channel", "ref_history": 20}

COLUMNS = (
    "controller",
    "kind",
    "track",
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
    "detail",
)


@dataclass(frozen=True)
class Scenario:
    """One column of the grid."""

    latency_ms: int
    ir_noise: bool
    reference: str
    track: str = "command"

    def __post_init__(self) -> None:
        if self.track not in TRACKS:
            raise ValueError(f"track must be one of {list(TRACKS)}, got {self.track!r}")
        if self.reference not in REFERENCES:
            raise ValueError(f"reference must be one of {list(REFERENCES)}, got {self.reference!r}")

    def env_kwargs(self) -> dict[str, Any]:
        """``gym.make`` keyword arguments of this scenario (its track's included)."""
        ref: Any = self.reference
        if self.reference == "step":
            ref = {"kind": "step", "amplitude_m": STEP_AMPLITUDE_M, "start_s": STEP_START_S}
        return {
            **BASE_ENV,
            "reference": ref,
            "command_latency_s": self.latency_ms / 1000.0,
            "ir_noise": self.ir_noise,
            **TRACKS[self.track],
        }

    def make_env(self, duration_s: float, overrides: dict[str, Any] | None = None) -> Any:
        """The scenario's episode env (``overrides``: an agent's ``ref_history``, ``dt``),
        wrapped in :class:`~telesurg_env.wrappers.RandomPlant` on the ``random_plant``
        track."""
        from telesurg.evaluate import make_episode_env

        env = make_episode_env(duration_s=duration_s, **{**self.env_kwargs(), **(overrides or {})})
        if self.track == "random_plant":
            from telesurg_env.wrappers import RandomPlant

            env = RandomPlant(env)
        return env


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

    @property
    def kind(self) -> str:
        """``"floor"``, ``"agent"`` (RL), ``"learned_supervised"`` (a registry controller
        with a part fitted offline by regression) or ``"controller"`` (classic or plug-in)."""
        if self.controller.startswith("floor:"):
            return "floor"
        if self.source is not None or self.controller.startswith("agent:"):
            return "agent"
        if self.controller in LEARNED_SUPERVISED:
            return "learned_supervised"
        return "controller"

    def config_hash(self) -> str:
        """A short hash of everything that defines the cell's numbers but the seeds
        (for ``floor:oracle``, which runs without latency, the command latency is left
        out: one oracle row serves every latency)."""
        scen = self.env_kwargs()
        if self.controller == "floor:oracle":
            scen["command_latency_s"] = None
        blob = {
            "scenario": scen,
            "track": self.scenario.track,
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
            s.track,
            str(s.latency_ms),
            str(s.ir_noise),
            s.reference,
            " ".join(map(str, self.seeds)),
            self.config_hash(),
            version,
        )


def grid(
    full: bool = False,
    *,
    tracks: Sequence[str] = ("command",),
    references: Sequence[str] | None = None,
    latencies_ms: Sequence[int] | None = None,
) -> list[Scenario]:
    """The quick grid (latencies x IR noise on x step and surgeon references) or the
    full grid (latencies x IR noise off/on x all five references), on each of ``tracks``
    (default: the command track only); ``references`` replaces the grid's references,
    ``latencies_ms`` its latencies (among :data:`LATENCIES_MS`, the latencies the
    predictors were fitted for)."""
    lats = tuple(latencies_ms) if latencies_ms else LATENCIES_MS
    for lat in lats:
        if lat not in LATENCIES_MS:
            raise ValueError(f"latencies_ms must be among {list(LATENCIES_MS)}, got {lat!r}")
    for t in tracks:
        if t not in TRACKS:
            raise ValueError(f"tracks must be among {list(TRACKS)}, got {t!r}")
    if not tracks:
        raise ValueError(f"tracks must name at least one of {list(TRACKS)}")
    noises = (False, True) if full else (True,)
    refs = tuple(references) if references else (REFERENCES if full else ("step", "surgeon"))
    for r in refs:
        if r not in REFERENCES:
            raise ValueError(f"references must be among {list(REFERENCES)}, got {r!r}")
    return [
        Scenario(lat, noise, ref, track)
        for track in dict.fromkeys(tracks)
        for lat in dict.fromkeys(lats)
        for noise in noises
        for ref in dict.fromkeys(refs)
    ]


def floor_cells(
    scenarios: Iterable[Scenario], seeds: tuple[int, ...], duration_s: float
) -> list[Cell]:
    """The floor cells (``floor:oracle``, ``floor:prediction``, ``floor:hold``) of the
    surgeon-type scenarios (:data:`FLOOR_REFERENCES`) on the tracks with floors
    (:data:`FLOOR_TRACKS`). ``floor:prediction``'s fingerprint is the SHA-256 of the
    committed predictor it uses, so a refitted predictor is rescored."""
    from baselines.ridge import predictor_path
    from telesurg.floors import FLOOR_NAMES

    out = []
    for s in scenarios:
        if s.reference not in FLOOR_REFERENCES or s.track not in FLOOR_TRACKS:
            continue
        for name in FLOOR_NAMES:
            fp = ""
            if name == "floor:prediction":
                path = predictor_path(s.reference, s.latency_ms)
                fp = file_sha256(path) if path.is_file() else ""
            out.append(Cell(name, s, seeds, duration_s, fingerprint=fp))
    return out


def available_controllers(agent_dir: Path = AGENT_DIR) -> list[str]:
    """Classic controllers, the supervised learned ones and every trained agent
    (``agent:<folder name>``)."""
    agents = sorted(f"agent:{p.name}" for p in agent_dir.glob("*") if (p / "agent.json").is_file())
    return [*CLASSIC, *LEARNED_SUPERVISED, *agents]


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

    from telesurg.evaluate import rollout
    from telesurg.metrics import drift_metrics, step_metrics, tracking_metrics

    if cell.kind == "floor":
        return _run_floor(cell)
    torch.set_num_threads(1)
    per: dict[str, list[float]] = {
        k: [] for k in ("rms", "recv", "max", "drift", "energy", "peak", "rise", "os", "settle")
    }
    stopped = 0
    for seed in cell.seeds:
        env = cell.scenario.make_env(cell.duration_s, dict(cell.env_overrides))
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
        "kind": cell.kind,
        "track": s.track,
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
        "detail": "",
    }


def _run_floor(cell: Cell) -> dict[str, Any]:
    """A floor cell's row, through :mod:`telesurg.floors` on the cell's seeds; the
    columns a floor has no value for (energy, drift, step metrics...) are NaN, and
    ``hit_end_stop`` counts the oracle's stopped seeds as all or none (1 flag)."""
    from telesurg.floors import floor_hold, floor_oracle, floor_prediction

    s = cell.scenario
    fn = {"floor:oracle": floor_oracle, "floor:prediction": floor_prediction}.get(
        cell.controller, floor_hold
    )
    extra = TRACKS[s.track]
    f = fn(
        cell.seeds,
        duration_s=cell.duration_s,
        reference=s.reference,
        latency_ms=s.latency_ms,
        ir_noise=s.ir_noise,
        axis=BASE_ENV["axis"],
        **extra,
    )
    nan = math.nan
    return {
        "controller": cell.controller,
        "kind": "floor",
        "track": s.track,
        "latency_ms": s.latency_ms,
        "ir_noise": s.ir_noise,
        "reference": s.reference,
        "n_seeds": len(cell.seeds),
        "hit_end_stop": int(f.terminated),
        "tracking_rms_mm_mean": f.mean_mm,
        "tracking_rms_mm_ci95": f.ci95_mm,
        **{
            k: nan
            for k in COLUMNS
            if (k.endswith("_mean") and k != "tracking_rms_mm_mean") or k == "received_rms_mm_ci95"
        },
        "duration_s": cell.duration_s,
        "seeds": " ".join(map(str, cell.seeds)),
        "config_hash": cell.config_hash(),
        "detail": f.detail,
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


def _cell_key(row: dict[str, Any]) -> tuple[str, ...]:
    """What a row measures: the entry, the scenario and the seeds."""
    return (
        str(row["controller"]),
        str(row["track"]),
        str(row["latency_ms"]),
        str(row["ir_noise"]),
        str(row["reference"]),
        str(row["seeds"]),
    )


def _row_key(row: dict[str, Any]) -> tuple[str, ...]:
    """:func:`_cell_key` and what made the row (the configuration and the code): a row
    is resumed only if all of it matches."""
    return (*_cell_key(row), str(row["config_hash"]), str(row["code_version"]))


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def _write(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    from telesurg_env.io import atomic_write_csv

    def order(r: dict[str, Any]) -> tuple[str, str, str, int, str]:
        return (
            str(r["track"]),
            str(r["reference"]),
            str(r["ir_noise"]),
            int(r["latency_ms"]),
            str(r["controller"]),
        )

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
    floors: bool = True,
    tracks: Sequence[str] = ("command",),
    references: Sequence[str] | None = None,
    latencies_ms: Sequence[int] | None = None,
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
    scenarios : sequence of Scenario, optional
        The grid; default :func:`grid` of ``full``, ``tracks`` and ``references``.
    floors : bool
        Add the floor rows (``floor:oracle``, ``floor:prediction``, ``floor:hold``) of
        the surgeon-type scenarios (default True). The oracle runs without latency, so
        one oracle run per reference, noise and track serves every latency.
    tracks : sequence of str
        Tracks of the default grid, among :data:`TRACKS` (default ``("command",)``).
    references : sequence of str, optional
        References of the default grid, among :data:`REFERENCES`.
    latencies_ms : sequence of int, optional
        Command latencies of the default grid, among :data:`LATENCIES_MS` (default: all).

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
    scen = list(
        scenarios or grid(full, tracks=tracks, references=references, latencies_ms=latencies_ms)
    )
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
    if floors:
        cells += floor_cells(scen, seeds, float(duration_s))
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "leaderboard.csv"
    rows = _read_rows(csv_path)
    version = code_version()
    done = {_row_key(r) for r in rows}
    todo = [c for c in cells if c.row_key(version) not in done]
    # One oracle run per configuration hash (it has no latency): the others copy its row.
    copies: dict[str, list[Cell]] = {}
    run: list[Cell] = []
    for c in todo:
        if c.controller == "floor:oracle":
            group = copies.setdefault(c.config_hash(), [])
            if not group:
                run.append(c)
            group.append(c)
        else:
            run.append(c)
    for row in _execute(run, agent_dir, workers, ray_address, progress):
        row["code_version"] = version
        same = copies.get(str(row["config_hash"])) if row["controller"] == "floor:oracle" else None
        for c in same or [None]:
            r = dict(row) if c is None else {**row, "latency_ms": c.scenario.latency_ms}
            # A re-run replaces the cell's stale row (other weights, seed or code).
            rows = [old for old in rows if _cell_key(old) != _cell_key(r)]
            rows.append(r)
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

    files = read_agent(path)
    over = tuple(sorted(infer_ref_history(files).items()))
    env = scenario.make_env(1.0, dict(over))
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
            "residual_taps": meta.get("residual_taps", 0),
            "residual_correct": meta.get("residual_correct", "action"),
        },
        sort_keys=True,
    )
    return Entry(name, str(Path(path).resolve()), over, fingerprint)


def _plugin_entry(name: str, scenario: Scenario) -> Entry:
    """Import plug-in ``name``, build it on ``scenario``'s env and try one action."""
    factory, source = load_plugin(name)
    env = scenario.make_env(1.0)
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
    return (
        f"{cell.controller} at {s.latency_ms} ms, IR noise {s.ir_noise}, {s.reference}, "
        f"track {s.track}"
    )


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


def _kind_order(r: dict[str, str]) -> tuple[int, int]:
    """Controllers, then supervised learned ones, then agents, then the floors (oracle,
    prediction, hold)."""
    floors = ("floor:oracle", "floor:prediction", "floor:hold")
    c = r["controller"]
    kind = {"controller": 0, "learned_supervised": 1, "agent": 2, "floor": 3}.get(
        r.get("kind", ""), 0
    )
    return kind, floors.index(c) if c in floors else 0


def _summaries(out_dir: Path, rows: list[dict[str, str]]) -> None:
    from telesurg_env.io import atomic_write_text

    lines = [
        "# Leaderboard",
        "",
        "Tracking RMS (mm) of the carriage's true position against the surgeon's true "
        "motion at the same instant, mean ± 95 % CI over the evaluation seeds; z axis, "
        "paper's single-channel encoder, deadzone on. An episode that hit an end stop "
        "is scored over the full duration with its error held at the last value; "
        "'(k/n end stop)' counts such seeds. Rows `floor:*` are not controllers but "
        "yardsticks (docs/leaderboard.md): `floor:oracle` the best classic controller "
        "given the true motion with no latency, `floor:prediction` the linear (ridge) "
        "predictor's own error, which a better predictor can beat, `floor:hold` no "
        "prediction. On the `command` track the latency is outside the loop, so "
        "`smith_pi` (a Smith predictor for latency inside it) is `tuned_pi`. `kind`: `controller` "
        "(classic), `learned_supervised` (a predictor fitted offline), `agent` (RL), "
        "`floor`.",
        "",
    ]
    groups = sorted({(r["track"], r["reference"], r["ir_noise"]) for r in rows})
    for track, ref, noise in groups:
        sub = [
            r
            for r in rows
            if r["track"] == track and r["reference"] == ref and r["ir_noise"] == noise
        ]
        lats = sorted({int(r["latency_ms"]) for r in sub})
        ctrls = list(dict.fromkeys(r["controller"] for r in sorted(sub, key=_kind_order)))
        # The evaluation behind the intervals: seeds per cell and episode length.
        runs = sorted({(r["n_seeds"], r["duration_s"]) for r in sub if r.get("kind") != "floor"})
        over = "; ".join(f"{n} seeds of {float(d):g} s" for n, d in runs) or "-"
        lines += [f"## track = {track}, reference = {ref}, IR noise = {noise}", ""]
        lines += [f"Each cell: {over} per entry.", ""]
        lines.append("| controller | kind | " + " | ".join(f"{lat} ms" for lat in lats) + " |")
        lines.append("|---|---|" + "---|" * len(lats))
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
                    + (
                        f" ({stops}/{r0['n_seeds']} end stop)"
                        if stops and r0["kind"] != "floor"
                        else ""
                    )
                )
            name = f"*{c}*" if c.startswith("floor:") else c
            kind = next(r.get("kind", "") for r in sub if r["controller"] == c)
            lines.append(f"| {name} | {kind} | " + " | ".join(cells) + " |")
        lines.append("")
    atomic_write_text(out_dir / "leaderboard.md", "\n".join(lines) + "\n")
    _plot(out_dir / "leaderboard.png", rows)


#: 12 distinct colours (matplotlib's tab10 plus black and gold), cycled with 4 line
#: styles: entry i gets colour i mod 12 and style (i // 12) mod 4, so up to 48
#: entries never share both; markers cycle too, as a third cue.
PLOT_COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
    "#000000",
    "#e6ab02",
)
PLOT_LINESTYLES = ("-", "--", "-.", ":")
PLOT_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*", "h")
#: The floors' bands: colour and hatch each.
FLOOR_STYLES = {
    "floor:oracle": ("#2ca02c", "//"),
    "floor:prediction": ("#1f77b4", "\\\\"),
    "floor:hold": ("#7f7f7f", ".."),
}
#: The lower end of an error bar is clipped at this fraction of the mean, so that on a
#: log axis an interval reaching zero or below stays drawable (and visibly long).
CI_CLIP_FRACTION = 0.01


def plot_style(index: int) -> tuple[str, str, str]:
    """(colour, line style, marker) of the ``index``-th plotted entry."""
    n = len(PLOT_COLOURS)
    return (
        PLOT_COLOURS[index % n],
        PLOT_LINESTYLES[(index // n) % len(PLOT_LINESTYLES)],
        PLOT_MARKERS[index % len(PLOT_MARKERS)],
    )


def error_bars(mean: np.ndarray, ci: np.ndarray) -> np.ndarray:
    """Asymmetric ``yerr`` (2 x n) for a log axis: up ``ci``, down ``ci`` but never
    below ``CI_CLIP_FRACTION x mean`` (a NaN interval draws no bar)."""
    m = np.asarray(mean, dtype=np.float64)
    c = np.nan_to_num(np.asarray(ci, dtype=np.float64))
    low = np.maximum(m - c, CI_CLIP_FRACTION * m)
    return np.vstack([m - low, c])


def _plot(path: Path, rows: list[dict[str, str]]) -> list[dict[str, Any]]:
    """Draw one panel per (track, reference), IR noise on where there is a choice; the
    controllers as lines with error bars, the floors as bands (their 95 % interval,
    hatched). Returns what was drawn, per entry: name, colour, style, and the error
    bars' lower ends (for the tests)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["track"], r["reference"]) for r in rows})
    if not panels:
        return []
    names = [
        c
        for c in dict.fromkeys(r["controller"] for r in sorted(rows, key=_kind_order))
        if not c.startswith("floor:")
    ]
    style = {c: plot_style(i) for i, c in enumerate(names)}
    drawn: list[dict[str, Any]] = []
    ncol = min(len(panels), 3)
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.5 * ncol, 4.2 * nrow), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (track, ref) in zip(axes.flat, panels, strict=False):
        here = [r for r in rows if r["track"] == track and r["reference"] == ref]
        sub = [r for r in here if r["ir_noise"] == "True"] or here
        for c in dict.fromkeys(r["controller"] for r in sorted(sub, key=_kind_order)):
            pts = sorted(
                (
                    int(r["latency_ms"]),
                    float(r["tracking_rms_mm_mean"]),
                    float(r["tracking_rms_mm_ci95"]),
                )
                for r in sub
                if r["controller"] == c
            )
            lat, m, ci = (np.array(v, dtype=np.float64) for v in zip(*pts, strict=True))
            if c in FLOOR_STYLES:
                colour, hatch = FLOOR_STYLES[c]
                if lat.size == 1:  # one latency: a band across its neighbourhood
                    lat, m, ci = np.array([lat[0] - 20.0, lat[0] + 20.0]), m.repeat(2), ci.repeat(2)
                lo, hi = m - error_bars(m, ci)[0], m + np.nan_to_num(ci)
                ax.fill_between(lat, lo, hi, color=colour, alpha=0.18, hatch=hatch, lw=0, label=c)
                ax.plot(lat, m, color=colour, lw=0.8, alpha=0.8)
                drawn.append({"name": c, "kind": "floor", "colour": colour, "low": lo})
                continue
            colour, ls, marker = style[c]
            yerr = error_bars(m, ci)
            ax.errorbar(
                lat, m, yerr=yerr, color=colour, ls=ls, marker=marker, capsize=3, label=c, ms=4
            )
            drawn.append(
                {"name": c, "kind": "line", "colour": colour, "style": ls, "low": m - yerr[0]}
            )
        ax.set_xlabel("command latency (ms)")
        ax.set_ylabel("tracking RMS vs. surgeon (mm)")
        ax.set_yscale("log")
        ax.set_title(f"{ref}, track {track}")
        ax.grid(alpha=0.3, which="both")
    handles: dict[str, Any] = {}
    for ax in axes.flat[: len(panels)]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(
        list(handles.values()),
        list(handles),
        fontsize=7,
        loc="center left",
        bbox_to_anchor=(1.0, 0.5),
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return drawn
