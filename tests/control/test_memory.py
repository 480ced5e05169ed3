"""Memory for learned policies: a reference history of up to 600 samples, and
RecurrentPPO (sb3-contrib) as a training algorithm with a Zoo-layout config."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import telesurg_env  # noqa: F401
from agents.config import ConfigError, load_config
from agents.train import train
from telesurg.cli import main
from telesurg_env.config import MAX_REF_HISTORY

ENV_ID = "TeleSurg/LeadScrew-v0"


def test_a_reference_history_of_600_samples_is_the_received_past() -> None:
    assert MAX_REF_HISTORY == 600
    env = gym.make(ENV_ID, ref_history=600, command_latency_s=0.1, episode_s=8.0)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (604,) and env.observation_space.contains(obs)
    received = [float(obs[1])]
    for _ in range(700):
        obs, *_ = env.step(np.zeros(1, np.float32))
        received.append(float(obs[1]))
    # obs[3 + i] is the sample received i + 1 periods ago.
    np.testing.assert_array_equal(obs[3:603], np.array(received[-2:-602:-1], np.float32))
    with pytest.raises(ValueError, match=r"ref_history must be in \[0, 600\]"):
        gym.make(ENV_ID, ref_history=601)


def tiny_recurrent(tmp_path: Path) -> Path:
    path = tmp_path / "recurrentppo.yml"
    path.write_text(
        "default:\n  policy: MlpLstmPolicy\n  n_timesteps: 256\n  n_envs: 2\n"
        "  n_steps: 64\n  batch_size: 64\n  n_epochs: 1\n"
        '  policy_kwargs: "dict(net_arch=[8], lstm_hidden_size=8, n_lstm_layers=1)"\n'
        f"{ENV_ID}:\n  env_kwargs:\n    episode_s: 0.5\n    ref_history: 2\n"
    )
    return path


def test_recurrentppo_trains_and_goes_on_the_board(tmp_path: Path) -> None:
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import RecurrentPPO

    cfg = load_config("recurrentppo", ENV_ID, path=tiny_recurrent(tmp_path))
    assert cfg.policy_kwargs.lstm_hidden_size == 8
    model_path = train(cfg, seed=0, out_dir=tmp_path / "run", eval_freq=128, progress_bar=False)
    meta = json.loads((model_path.parent / "agent.json").read_text())
    assert meta["algo"] == "recurrentppo" and meta["n_timesteps"] == 256
    model = RecurrentPPO.load(model_path, device="cpu")
    assert model.policy.lstm_actor.hidden_size == 8
    # The leaderboard loads it as an agent and runs a cell (the LSTM state carried).
    import telesurg.leaderboard as lb

    entries, skipped = lb.check_controllers([], [model_path])
    assert skipped == [] and entries[0].name == "agent:run"
    row = lb.run_cell(
        lb.Cell(
            entries[0].name,
            lb.Scenario(100, True, "surgeon"),
            (20000, 20001),
            1.0,
            entries[0].source,
            entries[0].env_overrides,
            entries[0].fingerprint,
        )
    )
    assert row["kind"] == "agent" and row["tracking_rms_mm_mean"] > 0


def test_the_committed_recurrent_config_and_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = load_config("recurrentppo", ENV_ID)
    assert cfg.policy == "MlpLstmPolicy" and cfg.policy_kwargs.lstm_hidden_size == 64
    with pytest.raises(ConfigError, match="unknown policy_kwargs"):
        bad = tmp_path / "ppo.yml"
        bad.write_text('default:\n  policy_kwargs: "dict(lstm_hidden_size=8)"\n')
        load_config("ppo", ENV_ID, path=bad)
    assert main(["train", "--algo", "nope", "--out", str(tmp_path)]) == 2
    assert "recurrentppo" in capsys.readouterr().err
