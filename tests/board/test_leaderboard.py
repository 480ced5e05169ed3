"""The leaderboard: CSV columns and statistics, atomic writes, skipping finished cells,
bad input, and the same grid on a local Ray instance."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import telesurg.leaderboard as lb
from telesurg.leaderboard import COLUMNS, Cell, Scenario, grid, run_cell, run_leaderboard

SCENARIOS = [Scenario(0, False, "step"), Scenario(250, True, "surgeon")]
CONTROLLERS = ["paper_pi", "pi_ff_brake"]


def read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lb")
    run_leaderboard(
        out,
        controllers=CONTROLLERS,
        scenarios=SCENARIOS,
        n_seeds=3,
        duration_s=2.0,
        workers=1,
        progress=False,
        floors=False,
    )
    return out


def test_grids_have_the_documented_scenarios() -> None:
    quick, full = grid(), grid(full=True)
    assert {s.latency_ms for s in full} == {0, 100, 250, 500}
    assert {s.ir_noise for s in full} == {False, True}
    assert {s.reference for s in full} == {"step", "sine", "triangle", "surgeon", "surgeon_sines"}
    assert len(full) == 40 and set(quick) < set(full)
    assert Scenario(250, True, "surgeon").env_kwargs()["command_latency_s"] == 0.25


def test_csv_has_one_row_per_cell_with_the_documented_columns(board: Path) -> None:
    rows = read(board / "leaderboard.csv")
    with (board / "leaderboard.csv").open() as f:
        assert next(csv.reader(f)) == list(COLUMNS)
    assert len(rows) == len(SCENARIOS) * len(CONTROLLERS)
    for r in rows:
        assert r["seeds"] == "20000 20001 20002" and r["n_seeds"] == "3"
        assert len(r["config_hash"]) == 12 and r["code_version"].startswith("0.1.0")
        assert float(r["tracking_rms_mm_mean"]) > 0
    md = (board / "leaderboard.md").read_text()
    assert "reference = surgeon" in md and "| paper_pi | controller |" in md
    assert "Each cell: 3 seeds of" in md
    assert (board / "leaderboard.png").stat().st_size > 1000


def test_cell_statistics_are_mean_and_student_t_interval(board: Path) -> None:
    """Recompute one cell seed by seed: the row's mean and 95 % CI are the sample mean
    and t(0.975, n-1) s / sqrt(n) of the per-seed tracking RMS against the surgeon."""
    import gymnasium as gym

    from baselines.registry import make_controller
    from telesurg.evaluate import rollout

    scen = SCENARIOS[1]
    rms = []
    for seed in (20000, 20001, 20002):
        env = gym.make("TeleSurg/LeadScrew-v0", max_episode_steps=200, **scen.env_kwargs())
        u = env.unwrapped
        ctrl = make_controller("paper_pi", u.params, dt=u.dt, command_latency_s=0.25)
        tr = rollout(ctrl, seed=seed, duration_s=2.0, env=env)
        e = tr["surgeon_position_m"] - tr["true_position_m"]
        rms.append(math.sqrt(float(np.mean(e * e))) * 1e3)
    row = next(
        r
        for r in read(board / "leaderboard.csv")
        if r["controller"] == "paper_pi" and r["latency_ms"] == "250"
    )
    assert float(row["tracking_rms_mm_mean"]) == pytest.approx(np.mean(rms), rel=1e-5)
    ci = stats.t.ppf(0.975, 2) * np.std(rms, ddof=1) / math.sqrt(3)
    assert float(row["tracking_rms_mm_ci95"]) == pytest.approx(ci, rel=1e-5)


def test_step_cells_have_step_metrics_and_noise_free_cells_no_spread(board: Path) -> None:
    rows = [r for r in read(board / "leaderboard.csv") if r["reference"] == "step"]
    for r in rows:
        assert 0 < float(r["rise_time_s_mean"]) < 2.0
        # IR noise off, no jitter or loss: every seed gives the same run.
        assert float(r["tracking_rms_mm_ci95"]) == pytest.approx(0.0, abs=1e-9)


def test_rerun_skips_finished_cells(board: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = (board / "leaderboard.csv").read_bytes()

    ran: list[object] = []

    def boom(*args: object, **kwargs: object) -> dict:
        ran.append(args)  # a failing cell is only warned about: record the call
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(lb, "run_cell", boom)
    run_leaderboard(
        board,
        controllers=CONTROLLERS,
        scenarios=SCENARIOS,
        n_seeds=3,
        duration_s=2.0,
        workers=1,
        progress=False,
        floors=False,
    )
    assert (board / "leaderboard.csv").read_bytes() == before
    assert ran == []


def test_an_interrupted_run_keeps_a_whole_csv(
    board: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Kill the run in the middle of its third cell: the CSV holds the two finished
    cells, whole, and a rerun completes the rest without redoing them."""
    out = tmp_path / "lb"
    real = lb.run_cell
    calls = {"n": 0}

    def flaky(cell: Cell, agent_dir: Path = lb.AGENT_DIR) -> dict:
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(cell, agent_dir)

    monkeypatch.setattr(lb, "run_cell", flaky)
    with pytest.raises(KeyboardInterrupt):
        run_leaderboard(
            out,
            controllers=CONTROLLERS,
            scenarios=SCENARIOS,
            n_seeds=3,
            duration_s=2.0,
            workers=1,
            progress=False,
            floors=False,
        )
    rows = read(out / "leaderboard.csv")
    assert len(rows) == 2 and all(len(r) == len(COLUMNS) for r in rows)
    assert not list(out.glob(".leaderboard.csv.*"))  # no temporary file left behind
    monkeypatch.setattr(lb, "run_cell", real)
    run_leaderboard(
        out,
        controllers=CONTROLLERS,
        scenarios=SCENARIOS,
        n_seeds=3,
        duration_s=2.0,
        workers=1,
        progress=False,
        floors=False,
    )
    assert len(read(out / "leaderboard.csv")) == 4
    # Same numbers as the uninterrupted board, cell by cell.
    key = ("controller", "latency_ms", "reference")
    ref = {
        tuple(r[k] for k in key): r["tracking_rms_mm_mean"] for r in read(board / "leaderboard.csv")
    }
    got = {
        tuple(r[k] for k in key): r["tracking_rms_mm_mean"] for r in read(out / "leaderboard.csv")
    }
    assert got == ref


def test_bad_input_is_rejected_before_anything_is_written(tmp_path: Path) -> None:
    out = tmp_path / "lb"
    with pytest.raises(ValueError, match="unknown controller 'best_pi'"):
        run_leaderboard(out, controllers=["best_pi"], progress=False)
    with pytest.raises(ValueError, match="n_seeds"):
        run_leaderboard(out, controllers=CONTROLLERS, n_seeds=1, progress=False)
    with pytest.raises(ValueError, match="duration_s"):
        run_leaderboard(out, controllers=CONTROLLERS, duration_s=0.5, progress=False)
    assert not out.exists()


def test_a_foreign_csv_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "leaderboard.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="columns differ"):
        run_leaderboard(
            tmp_path,
            controllers=CONTROLLERS,
            scenarios=SCENARIOS[:1],
            n_seeds=2,
            duration_s=2.0,
            workers=1,
            progress=False,
            floors=False,
        )
    assert (tmp_path / "leaderboard.csv").read_text() == "a,b\n1,2\n"


def test_run_cell_on_an_agent_if_any_is_committed() -> None:
    agents = [c for c in lb.available_controllers() if c.startswith("agent:")]
    if not agents:
        pytest.skip("no trained agent in agents/trained")
    row = run_cell(Cell(agents[0], Scenario(250, True, "surgeon"), (20000, 20001), 2.0))
    assert row["n_seeds"] == 2 and row["tracking_rms_mm_mean"] > 0


@pytest.mark.slow  # starting a local Ray instance takes 30-200 s on two cores
def test_the_grid_runs_on_a_local_ray_instance(board: Path, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    out = tmp_path / "lb"
    try:
        run_leaderboard(
            out,
            controllers=CONTROLLERS,
            scenarios=SCENARIOS[:1],
            n_seeds=3,
            duration_s=2.0,
            workers=2,
            ray_address="local",
            progress=False,
        )
    finally:
        ray.shutdown()
    got = {r["controller"]: r["tracking_rms_mm_mean"] for r in read(out / "leaderboard.csv")}
    ref = {
        r["controller"]: r["tracking_rms_mm_mean"]
        for r in read(board / "leaderboard.csv")
        if r["latency_ms"] == "0"
    }
    assert got == ref  # the same numbers as the local process run
