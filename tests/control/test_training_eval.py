"""Training picks its best agent on the policy, not on noise: evaluations on the same
seeds every time, only after updates; the step count recorded is the one trained; a
folder of another algorithm is refused in one line."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import telesurg_env  # noqa: F401
from agents.config import load_config
from agents.train import SeededEvalCallback, make_training_env, planned_steps, train
from telesurg.cli import main

ENV_ID = "TeleSurg/LeadScrew-v0"


def tiny_ppo(tmp_path: Path, *, n_steps: int = 32, n_envs: int = 2, steps: int = 128) -> Path:
    path = tmp_path / "ppo.yml"
    path.write_text(
        f"default:\n  policy: MlpPolicy\n  n_timesteps: {steps}\n  n_envs: {n_envs}\n"
        f"  n_steps: {n_steps}\n  batch_size: 32\n  n_epochs: 1\n"
        "  policy_kwargs:\n    net_arch: [8]\n"
        f"{ENV_ID}:\n  env_kwargs:\n    episode_s: 0.5\n    ref_history: 2\n"
        "    reference: surgeon\n"
    )
    return path


def test_the_same_policy_scores_the_same_at_every_evaluation(tmp_path: Path) -> None:
    """SB3's plain EvalCallback on this env scores one policy differently each time
    (new surgeon motion and camera noise); the seeded one does not."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import EvalCallback

    cfg = load_config("ppo", ENV_ID, path=tiny_ppo(tmp_path))
    env = make_training_env(cfg, seed=0)
    model = PPO("MlpPolicy", env, n_steps=32, batch_size=32, seed=0, device="cpu")
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    plain = EvalCallback(
        make_training_env(cfg, seed=10_000, n_envs=1),
        n_eval_episodes=2,
        eval_freq=1,
        log_path=str(tmp_path / "plain"),
        verbose=0,
    )
    plain.init_callback(model)
    plain.on_step()
    plain.on_step()
    assert plain.evaluations_results[0] != plain.evaluations_results[1]  # the old problem
    seeded = SeededEvalCallback(
        make_training_env(cfg, seed=10_000, n_envs=1),
        eval_seed=10_000,
        eval_every=64,
        n_eval_episodes=2,
        log_path=str(tmp_path / "seeded"),
        verbose=0,
    )
    seeded.init_callback(model)
    seeded.evaluate()
    seeded.evaluate()
    assert seeded.evaluations_results[0] == seeded.evaluations_results[1]


def test_short_ppo_evaluates_after_updates_and_exports_a_trained_policy(tmp_path: Path) -> None:
    """eval_freq 16 < one rollout (32 x 2 = 64 steps): the evaluations come after the
    first and the last update, never before; model.zip has been updated."""
    from stable_baselines3 import PPO

    cfg = load_config("ppo", ENV_ID, path=tiny_ppo(tmp_path))
    out = tmp_path / "run"
    model = train(cfg, seed=0, out_dir=out, eval_freq=16, n_eval_episodes=1, progress_bar=False)
    ev = np.load(out / "eval" / "evaluations.npz")
    assert list(ev["timesteps"]) == [64, 128]
    best = PPO.load(model, device="cpu")
    assert best._n_updates > 0 and best.num_timesteps in (64, 128)


def test_the_recorded_steps_are_the_trained_steps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """PPO trains whole rollouts (48 x 2 = 96 steps): --steps 100 trains 192, says so,
    and records 192, the model's own count."""
    from stable_baselines3 import PPO

    config = tiny_ppo(tmp_path, n_steps=48)
    cfg = load_config("ppo", ENV_ID, path=config, n_timesteps=100)
    assert planned_steps(cfg) == 192
    out = tmp_path / "run"
    argv = ["train", "--algo", "ppo", "--config", str(config), "--steps", "100"]
    rc = main([*argv, "--out", str(out), "--no-progress", "--eval-freq", "96"])
    assert rc == 0
    assert "not a whole number of ppo rollouts" in capsys.readouterr().err
    meta = json.loads((out / "agent.json").read_text())
    last = PPO.load(out / "last_model.zip", device="cpu")
    assert meta["n_timesteps"] == last.num_timesteps == 192
    assert meta["config"]["n_timesteps"] == 192 and meta["n_timesteps_requested"] == 100


def test_resuming_another_algorithms_folder_is_one_clear_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tiny_ppo(tmp_path, steps=64)
    out = tmp_path / "run"
    base = ["--config", str(config), "--out", str(out), "--no-progress"]
    assert main(["train", "--algo", "ppo", *base]) == 0
    capsys.readouterr()
    sac = tmp_path / "sac.yml"
    sac.write_text(f"default:\n  n_timesteps: 64\n{ENV_ID}:\n  env_kwargs:\n    ref_history: 2\n")
    before = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert main(["train", "--algo", "sac", "--config", str(sac), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "holds a ppo run (rl_model_64_steps.zip), not sac" in err[0]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == before
    shutil.rmtree(out)
