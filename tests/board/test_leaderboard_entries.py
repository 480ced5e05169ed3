"""The leaderboard's entries: your own controller (MODULE:FACTORY) and agent files, bad
ones skipped with a warning, rows recomputed when an agent changes, end-stop episodes
penalised and flagged, and the time limit counted in the env's own period."""

from __future__ import annotations

import csv
import json
import math
import shutil
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import telesurg.leaderboard as lb
import telesurg_env  # noqa: F401
from telesurg.cli import main
from telesurg.evaluate import make_episode_env, rollout
from telesurg.leaderboard import Cell, Scenario, run_cell, run_leaderboard

ENV_ID = "TeleSurg/LeadScrew-v0"
SCEN = [Scenario(0, True, "surgeon")]
QUICK = {
    "scenarios": SCEN,
    "n_seeds": 2,
    "duration_s": 1.5,
    "workers": 1,
    "progress": False,
    "floors": False,
}


def read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def plain_ppo(path: Path, *, ref_history: int, seed: int = 0) -> Path:
    """A PPO trained with plain SB3 code for 128 steps (no project helper)."""
    from stable_baselines3 import PPO

    env = gym.make(ENV_ID, ref_history=ref_history, episode_s=1.0)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=64,
        batch_size=64,
        n_epochs=1,
        seed=seed,
        device="cpu",
        policy_kwargs={"net_arch": [8]},
    )
    model.learn(128)
    model.save(path)
    env.close()
    return path.with_suffix(".zip")


def perturbed(src: Path, dst: Path) -> Path:
    """The same agent with other weights."""
    from stable_baselines3 import PPO

    model = PPO.load(src, device="cpu")
    vec = model.policy.parameters_to_vector()
    model.policy.load_from_vector(vec + np.random.default_rng(1).normal(0, 0.5, vec.shape))
    model.save(dst)
    return dst


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A plain-SB3 PPO on the board's observation (ref_history 20)."""
    return plain_ppo(tmp_path_factory.mktemp("ppo") / "ppo20", ref_history=20)


def write_module(folder: Path, name: str, body: str) -> None:
    (folder / f"{name}.py").write_text(textwrap.dedent(body))


P_CONTROLLER = """
    import numpy as np

    class P:
        def __init__(self, kp_per_mm):
            self.kp = kp_per_mm

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            # obs[2]: received reference - encoder, in mm.
            return np.clip(np.array([self.kp * obs[2]], np.float32), -1, 1), state

    def make(env):
        return P(0.2)

    def full_speed(env):
        class Full:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                return np.array([1.0], np.float32), state
        return Full()

    def no_predict(env):
        return object()

    def fails_later(env):
        class Late:
            n = 0
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                self.n += 1
                if self.n > 10:
                    raise RuntimeError("boom at step 11")
                return np.zeros(1, np.float32), state
        return Late()
"""


# ------------------------------------------------------------ your own controller
def test_a_controller_module_from_the_current_folder_runs_on_the_board(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    write_module(tmp_path, "my_ctrl_a", P_CONTROLLER)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.path", [p for p in __import__("sys").path if p not in ("", ".")])
    out = tmp_path / "lb"
    rc = main(
        [
            "leaderboard",
            "--controller",
            "my_ctrl_a:make",
            "--controller",
            "paper_pi",
            "--seeds",
            "2",
            "--duration-s",
            "1.5",
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert rc == 0, capsys.readouterr().err
    rows = read(out / "leaderboard.csv")
    mine = [r for r in rows if r["controller"] == "my_ctrl_a:make"]
    assert len(mine) == len(lb.grid()) and all(float(r["tracking_rms_mm_mean"]) > 0 for r in mine)
    # Scored by the same loop as a classic controller: the row is the rollout's RMS.
    import my_ctrl_a  # type: ignore[import-not-found]

    r0 = next(r for r in mine if r["latency_ms"] == "0" and r["reference"] == "surgeon")
    env = make_episode_env(duration_s=1.5, **Scenario(0, True, "surgeon").env_kwargs())
    rms = []
    for seed in (20000, 20001):
        tr = rollout(my_ctrl_a.make(env), seed=seed, duration_s=1.5, env=env)
        rms.append(math.sqrt(np.mean(tr.held_error_m() ** 2)) * 1e3)
    assert float(r0["tracking_rms_mm_mean"]) == pytest.approx(np.mean(rms), rel=1e-5)


def test_bad_controllers_are_skipped_with_one_line_warnings(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    write_module(tmp_path, "my_ctrl_b", P_CONTROLLER)
    write_module(tmp_path, "my_broken", "raise ImportError('no such dependency: foo')\n")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "lb"
    names = [
        "my_ctrl_b:make",
        "my_broken:make",
        "my_ctrl_b:no_predict",
        "my_ctrl_b:nope",
        "no_such_module_xyz:make",
        "my_ctrl_b:fails_later",
    ]
    run_leaderboard(out, controllers=names, **QUICK)
    rows = read(out / "leaderboard.csv")
    assert [r["controller"] for r in rows] == ["my_ctrl_b:make"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5, err
    assert all(line.startswith("telesurg leaderboard: warning: ") for line in err)
    for name in names[1:5]:
        assert any(f"skipping controller {name}" in line for line in err)
    assert any("my_ctrl_b:fails_later" in line and "boom at step 11" in line for line in err)


def test_only_bad_controllers_is_an_error_and_writes_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError, match="no controller left to run: skipping controller no_such"):
        run_leaderboard(tmp_path / "lb", controllers=["no_such_module_xyz:make"], **QUICK)
    assert not (tmp_path / "lb").exists()


# ------------------------------------------------------------------- end stops
def test_an_episode_at_an_end_stop_is_held_and_flagged(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Full voltage hits the +0.2 m stop after about 0.8 s: the row counts both seeds
    and scores them over the whole 3 s with the error held at its value at the stop,
    not over the 0.8 s that ran."""
    write_module(tmp_path, "my_ctrl_c", P_CONTROLLER)
    monkeypatch.chdir(tmp_path)
    cell = Cell("my_ctrl_c:full_speed", SCEN[0], (20000, 20001), 3.0)
    row = run_cell(cell)
    assert row["hit_end_stop"] == 2
    import my_ctrl_c  # type: ignore[import-not-found]

    env = make_episode_env(duration_s=3.0, **SCEN[0].env_kwargs())
    held, partial = [], []
    for seed in cell.seeds:
        tr = rollout(my_ctrl_c.full_speed(env), seed=seed, duration_s=3.0, env=env)
        assert tr.hit_end_stop and len(tr.t_s) < 150 and tr.n_planned == 300
        e = tr["surgeon_position_m"] - tr["true_position_m"]
        e_held = tr.held_error_m()
        assert len(e_held) == 300 and np.all(e_held[len(e) :] == e[-1])
        held.append(math.sqrt(np.mean(e_held**2)) * 1e3)
        partial.append(math.sqrt(np.mean(e**2)) * 1e3)
    assert row["tracking_rms_mm_mean"] == pytest.approx(np.mean(held), rel=1e-9)
    assert np.mean(held) > 1.1 * np.mean(partial)  # the old, partial score was lower
    lb._summaries(tmp_path, [{k: str(v) for k, v in {**row, "code_version": "x"}.items()}])
    assert "(2/2 end stop)" in (tmp_path / "leaderboard.md").read_text()


# --------------------------------------------------------------------- periods
@pytest.mark.parametrize("dt", [0.005, 0.001])
def test_the_time_limit_is_the_duration_in_the_envs_own_period(dt: float) -> None:
    env = make_episode_env(duration_s=2.0, dt=dt)
    assert env.spec is not None and env.spec.max_episode_steps == round(2.0 / dt)
    env.close()
    if dt == 0.001:
        return  # the run below at 1 ms would take seconds; the limit is the point
    cell = Cell("paper_pi", Scenario(0, False, "sine"), (20000, 20001), 2.0, None, (("dt", dt),))
    row = run_cell(cell)
    from baselines.registry import make_controller

    env = gym.make(ENV_ID, max_episode_steps=10_000, **cell.env_kwargs())
    u = env.unwrapped
    tr = rollout(make_controller("paper_pi", u.params, dt=dt), seed=20000, duration_s=2.0, env=env)
    assert len(tr.t_s) == 400 and tr.t_s[-1] == pytest.approx(2.0)
    rms = math.sqrt(np.mean(tr.held_error_m() ** 2)) * 1e3
    assert row["tracking_rms_mm_mean"] == pytest.approx(rms, rel=1e-9)


# ------------------------------------------------------------------ agent files
def test_a_plain_sb3_zip_without_agent_json_runs_on_the_board(tmp_path: Path) -> None:
    """Trained with plain SB3 on the default env (ref_history 4): the algorithm comes
    from the zip and ref_history from its observation size."""
    z = plain_ppo(tmp_path / "mine", ref_history=4)
    out = tmp_path / "lb"
    run_leaderboard(out, controllers=[], agents=[z], **QUICK)
    (row,) = read(out / "leaderboard.csv")
    assert row["controller"] == "agent:mine" and float(row["tracking_rms_mm_mean"]) > 0
    rc = main(
        ["leaderboard", "--controller", "paper_pi", "--agent", str(z), "--seeds", "2"]
        + ["--duration-s", "1.5", "--workers", "1", "--no-progress", "--out", str(out)]
        + ["--full"] * 0
    )
    assert rc == 0
    assert {"paper_pi", "agent:mine"} <= {r["controller"] for r in read(out / "leaderboard.csv")}


def test_a_minimal_agent_json_names_the_algorithm_and_env_kwargs(
    tmp_path: Path, ppo_zip: Path
) -> None:
    folder = tmp_path / "a2"
    folder.mkdir()
    shutil.copy2(ppo_zip, folder / "model.zip")
    (folder / "agent.json").write_text(
        json.dumps({"algo": "ppo", "env_kwargs": {"ref_history": 20}})
    )
    entries, skipped = lb.check_controllers([], [folder])
    assert skipped == []
    assert [e.name for e in entries] == ["agent:a2"]
    assert dict(entries[0].env_overrides) == {"ref_history": 20}
    (folder / "agent.json").write_text(json.dumps({"algo": "dqn_nope"}))
    entries, skipped = lb.check_controllers([], [folder])
    assert entries == [] and "unknown algorithm 'dqn_nope'" in skipped[0]


def test_a_garbage_zip_is_skipped_with_a_warning(
    tmp_path: Path, ppo_zip: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "garbage.zip"
    bad.write_bytes(b"PK\x03\x04 this is not a model")
    out = tmp_path / "lb"
    run_leaderboard(
        out, controllers=["paper_pi"], agents=[bad, tmp_path / "missing.zip", ppo_zip], **QUICK
    )
    names = sorted(r["controller"] for r in read(out / "leaderboard.csv"))
    assert names == ["agent:ppo20", "paper_pi"]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("warning: skipping agent" in line for line in err)
    assert "garbage.zip" in err[0] and "missing.zip" in err[1]


# ------------------------------------------------------------------ stale rows
def test_a_changed_agent_is_recomputed_not_served_from_the_csv(
    tmp_path: Path, ppo_zip: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Replace a committed agent's model.zip, then its seed, then the code version,
    and rerun into the same --out: each time the row is recomputed, and replaces the
    stale one."""
    agent_dir = tmp_path / "trained"
    folder = agent_dir / "mine"
    folder.mkdir(parents=True)
    shutil.copy2(ppo_zip, folder / "model.zip")
    meta = {"algo": "ppo", "config_hash": "abc", "seed": 0, "residual": None}
    (folder / "agent.json").write_text(json.dumps(meta))
    out = tmp_path / "lb"
    kw = {**QUICK, "controllers": ["agent:mine"], "agent_dir": agent_dir}
    calls = {"n": 0}
    real = lb.run_cell

    def counted(cell: Cell, agent_dir: Path = lb.AGENT_DIR) -> dict:
        calls["n"] += 1
        return real(cell, agent_dir)

    monkeypatch.setattr(lb, "run_cell", counted)

    def board() -> dict[str, str]:
        run_leaderboard(out, **kw)
        current = [
            r for r in read(out / "leaderboard.csv") if r["code_version"] == lb.code_version()
        ]
        return {r["config_hash"]: r["tracking_rms_mm_mean"] for r in current}

    first = board()
    assert calls["n"] == 1
    board()
    assert calls["n"] == 1  # unchanged agent: served from the CSV
    perturbed(folder / "model.zip", folder / "model.zip")
    second = board()
    assert calls["n"] == 2
    (h1, v1), (h2, v2) = (
        next(iter(first.items())),
        next(iter(set(second.items()) - set(first.items()))),
    )
    assert h1 != h2 and v1 != v2
    (folder / "agent.json").write_text(json.dumps({**meta, "seed": 1}))
    board()
    assert calls["n"] == 3
    monkeypatch.setattr(lb, "code_version", lambda: "9.9.9+other")
    board()
    assert calls["n"] == 4
    md = (out / "leaderboard.md").read_text()
    assert md.count("| agent:mine |") == 1  # the summary shows only the current row
    # ... and the CSV too: each rerun replaced the cell's stale row instead of adding one.
    rows = read(out / "leaderboard.csv")
    assert [r["code_version"] for r in rows] == ["9.9.9+other"]


def test_a_controller_that_never_moves_gets_nan_step_metrics_not_a_failed_cell(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write_module(tmp_path, "my_ctrl_d", P_CONTROLLER.replace("return P(0.2)", "return P(0.0)"))
    monkeypatch.chdir(tmp_path)
    row = run_cell(Cell("my_ctrl_d:make", Scenario(0, False, "step"), (20000, 20001), 1.5))
    assert math.isnan(row["rise_time_s_mean"])
    assert row["tracking_rms_mm_mean"] == pytest.approx(50.0, rel=0.05)  # never left 0


def test_agent_files_of_the_same_name_get_their_folders_in_the_name(tmp_path: Path) -> None:
    """The RL Zoo saves every model as <env>.zip: the rows are told apart by folder."""
    a = tmp_path / "ppo" / "TeleSurg-LeadScrew-v0_1" / "TeleSurg-LeadScrew-v0.zip"
    b = tmp_path / "td3" / "TeleSurg-LeadScrew-v0_1" / "TeleSurg-LeadScrew-v0.zip"
    c = tmp_path / "mine" / "model.zip"
    assert lb._agent_labels([a, b, c, tmp_path / "x.zip"]) == [
        "ppo/TeleSurg-LeadScrew-v0_1/TeleSurg-LeadScrew-v0",
        "td3/TeleSurg-LeadScrew-v0_1/TeleSurg-LeadScrew-v0",
        "mine",
        "x",
    ]
