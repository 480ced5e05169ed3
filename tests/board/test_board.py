"""The board's floor rows, tracks and plot: floors present and ordered, cached like the
other rows; the random-plant wrapper; distinct plot styles and log-safe intervals."""

from __future__ import annotations

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import telesurg.leaderboard as lb
from telesurg.leaderboard import COLUMNS, Scenario, error_bars, grid, plot_style, run_leaderboard
from telesurg_env.wrappers import RandomPlant

SCENARIOS = [
    Scenario(0, True, "surgeon"),
    Scenario(250, True, "surgeon"),
    Scenario(250, True, "step"),
]
KW = dict(n_seeds=3, duration_s=2.0, workers=1, progress=False)


def read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def board(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("board")
    run_leaderboard(
        out, controllers=["pi_ff_brake", "ridge_pi_ff_brake"], scenarios=SCENARIOS, **KW
    )
    return out


def test_floor_rows_are_on_the_board_for_surgeon_scenarios_only(board: Path) -> None:
    rows = read(board / "leaderboard.csv")
    floors = [r for r in rows if r["kind"] == "floor"]
    got = {(r["controller"], r["latency_ms"], r["reference"]) for r in floors}
    want = {
        (f, lat, "surgeon")
        for f in ("floor:oracle", "floor:prediction", "floor:hold")
        for lat in ("0", "250")
    }
    assert got == want
    assert {r["kind"] for r in rows if r["controller"] == "ridge_pi_ff_brake"} == {"controller"}
    assert {r["track"] for r in rows} == {"command"}
    for r in floors:
        assert r["seeds"] == "20000 20001 20002" and float(r["tracking_rms_mm_mean"]) > 0
        assert r["detail"]
    md = (board / "leaderboard.md").read_text()
    assert "*floor:prediction*" in md and "*floor:oracle*" in md


def test_floor_hold_is_no_better_than_prediction_and_oracle_is_latency_free(board: Path) -> None:
    rows = read(board / "leaderboard.csv")

    def rms(name: str, lat: str) -> float:
        (r,) = [r for r in rows if r["controller"] == name and r["latency_ms"] == lat]
        return float(r["tracking_rms_mm_mean"])

    assert rms("floor:hold", "250") >= rms("floor:prediction", "250")
    assert rms("floor:oracle", "0") == rms("floor:oracle", "250")
    # The same numbers as telesurg.floors on the same seeds.
    from telesurg.floors import floor_prediction

    f = floor_prediction((20000, 20001, 20002), duration_s=2.0, latency_ms=250)
    assert rms("floor:prediction", "250") == pytest.approx(f.mean_mm, rel=1e-5)


def test_floor_rows_are_cached(board: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    before = (board / "leaderboard.csv").read_bytes()
    ran: list[object] = []

    def boom(*args: object, **kwargs: object) -> dict:
        ran.append(args)
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(lb, "run_cell", boom)
    run_leaderboard(
        board, controllers=["pi_ff_brake", "ridge_pi_ff_brake"], scenarios=SCENARIOS, **KW
    )
    assert ran == [] and (board / "leaderboard.csv").read_bytes() == before


def test_no_floors_when_asked(tmp_path: Path) -> None:
    run_leaderboard(
        tmp_path, controllers=["paper_pi"], scenarios=SCENARIOS[1:2], floors=False, **KW
    )
    assert [r["kind"] for r in read(tmp_path / "leaderboard.csv")] == ["controller"]


def test_plot_entries_never_share_colour_and_style() -> None:
    styles = [plot_style(i)[:2] for i in range(48)]
    assert len(set(styles)) == 48
    assert len({plot_style(i)[0] for i in range(12)}) == 12


def test_plotted_board_has_distinct_styles_and_positive_error_bars(tmp_path: Path) -> None:
    rows = []
    for i in range(15):
        for lat in (0, 250):
            # Intervals wider than the mean: a symmetric bar would cross zero.
            rows.append(
                {c: "0" for c in COLUMNS}
                | {
                    "controller": f"c{i}",
                    "kind": "controller",
                    "track": "command",
                    "latency_ms": str(lat),
                    "ir_noise": "True",
                    "reference": "surgeon",
                    "tracking_rms_mm_mean": str(1.0 + i),
                    "tracking_rms_mm_ci95": str(5.0 + i),
                }
            )
    for name in ("floor:oracle", "floor:prediction", "floor:hold"):
        for lat in (0, 250):
            rows.append(
                {c: "0" for c in COLUMNS}
                | {
                    "controller": name,
                    "kind": "floor",
                    "track": "command",
                    "latency_ms": str(lat),
                    "ir_noise": "True",
                    "reference": "surgeon",
                    "tracking_rms_mm_mean": "1.0",
                    "tracking_rms_mm_ci95": "2.0",
                }
            )
    drawn = lb._plot(tmp_path / "p.png", rows)
    lines = [d for d in drawn if d["kind"] == "line"]
    assert len(lines) == 15
    assert len({(d["colour"], d["style"]) for d in lines}) == 15
    assert {d["name"] for d in drawn if d["kind"] == "floor"} == {
        "floor:oracle",
        "floor:prediction",
        "floor:hold",
    }
    for d in drawn:
        assert np.all(np.asarray(d["low"]) > 0)
    yerr = error_bars(np.array([1.0, 2.0]), np.array([0.5, 3.0]))
    assert yerr[0].tolist() == [0.5, pytest.approx(1.98)] and yerr[1].tolist() == [0.5, 3.0]


def test_grid_tracks_and_references() -> None:
    g = grid(tracks=("command", "loop_latency"), references=("surgeon_sines",))
    assert {s.track for s in g} == {"command", "loop_latency"} and len(g) == 8
    assert g[-1].env_kwargs()["actuation_latency_s"] > 0
    full = grid(full=True)
    assert {s.reference for s in full} == set(lb.REFERENCES) and "surgeon_sines" in lb.REFERENCES
    assert Scenario(0, True, "surgeon", "ir_outliers").env_kwargs()["ir_camera"]["outlier_prob"] > 0
    with pytest.raises(ValueError, match="tracks must be among"):
        grid(tracks=("moon",))
    some = grid(latencies_ms=(250, 500))
    assert {s.latency_ms for s in some} == {250, 500} and len(some) == 4
    with pytest.raises(ValueError, match=r"latencies_ms must be among \[0, 100, 250, 500\]"):
        grid(latencies_ms=(300,))
    with pytest.raises(ValueError, match="track must be one of"):
        Scenario(0, True, "surgeon", "moon")
    assert {"ridge_pi_ff_brake", "ridge_lqi_brake"} <= set(lb.CLASSIC)


def test_random_plant_draws_a_plant_per_episode_from_the_env_rng() -> None:
    def first_steps(seed: int) -> tuple[dict, np.ndarray]:
        env = RandomPlant(gym.make("TeleSurg/LeadScrew-v0", ir_noise=False))
        _, info = env.reset(seed=seed)
        obs = [env.step(np.array([0.8], np.float32))[0] for _ in range(30)]
        return info["plant"], np.array(obs)

    p1, o1 = first_steps(3)
    p1b, o1b = first_steps(3)
    p2, o2 = first_steps(4)
    assert p1 == p1b and np.array_equal(o1, o1b)  # a function of the seed
    assert p1 != p2 and not np.array_equal(o1, o2)
    env = RandomPlant(gym.make("TeleSurg/LeadScrew-v0"))
    env.reset(seed=0)
    plants = [env.reset()[1]["plant"]["mass_mismatch"] for _ in range(5)]
    assert len(set(plants)) == 5 and all(abs(m) <= 0.3 for m in plants)
    u = env.unwrapped
    assert u.params.carriage_mass_kg != u.plant_params.carriage_mass_kg  # params stay nominal
    with pytest.raises(ValueError, match="mismatch must be in"):
        RandomPlant(gym.make("TeleSurg/LeadScrew-v0"), mismatch=2.0)


def test_random_plant_track_runs_a_cell() -> None:
    row = lb.run_cell(
        lb.Cell("pi_ff_brake", Scenario(100, True, "surgeon", "random_plant"), (20000, 20001), 2.0)
    )
    assert row["track"] == "random_plant" and row["tracking_rms_mm_mean"] > 0
    plain = lb.run_cell(lb.Cell("pi_ff_brake", Scenario(100, True, "surgeon"), (20000, 20001), 2.0))
    assert row["tracking_rms_mm_mean"] != plain["tracking_rms_mm_mean"]
