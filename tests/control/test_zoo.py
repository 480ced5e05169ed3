"""The committed configs are RL Baselines3 Zoo configs: the Zoo's own loader builds the
model from them, and ``python -m rl_zoo3.train`` trains on them (slow test); the
project's loader reads the same files, the Zoo's policy_kwargs string by parsing it."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import pytest

import telesurg_env  # noqa: F401
from agents.config import ALGOS, CONFIG_DIR, ZOO_ALGO_NAMES, ConfigError, load_config

ENV_ID = "TeleSurg/LeadScrew-v0"
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _gymnasiums_own_time_limit() -> object:
    """Importing rl_zoo3 replaces gymnasium's ``TimeLimit`` with its own for the whole
    process (``rl_zoo3.gym_patches``: it adds ``info["TimeLimit.truncated"]``). Put
    gymnasium's back after each test here, so that the tests comparing the envs' info
    dicts (the batched env against single envs) see gymnasium's wrapper whatever ran
    before them in the same worker."""
    import gymnasium.wrappers
    import gymnasium.wrappers.common

    saved = (gymnasium.wrappers.TimeLimit, gymnasium.wrappers.common.TimeLimit)
    yield
    gymnasium.wrappers.TimeLimit, gymnasium.wrappers.common.TimeLimit = saved


@pytest.mark.parametrize(("algo", "name"), [*((a, a) for a in ALGOS), ("sac", "sac_ridge")])
def test_the_zoo_builds_the_model_from_the_committed_config(
    algo: str, name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The Zoo's ExperimentManager reads, preprocesses (schedules, policy_kwargs string,
    env_wrapper, action noise) and instantiates; the model matches the project loader."""
    pytest.importorskip("rl_zoo3")
    from rl_zoo3.exp_manager import ExperimentManager

    monkeypatch.chdir(ROOT)  # the Zoo imports agents.residual from the current folder
    exp = ExperimentManager(
        argparse.Namespace(),
        ZOO_ALGO_NAMES.get(algo, algo),
        ENV_ID,
        str(tmp_path),
        config=str(CONFIG_DIR / f"{name}.yml"),
        n_timesteps=64,
        eval_freq=-1,
        verbose=0,
    )
    built = exp.setup_experiment()
    assert built is not None
    model, _ = built
    cfg = load_config(algo, ENV_ID, path=Path(str(CONFIG_DIR / f"{name}.yml")))
    assert model.policy_kwargs["net_arch"] == list(cfg.policy_kwargs.net_arch)
    act = model.policy_kwargs["activation_fn"].__name__.lower()
    assert act == cfg.policy_kwargs.activation_fn.replace("_", "")
    assert model.gamma == cfg.hyperparams["gamma"]
    assert exp.n_envs == cfg.n_envs and exp.env_kwargs == cfg.env_kwargs
    env = model.get_env()
    assert env is not None
    if cfg.residual is not None:
        from agents.residual import ResidualWrapper

        wrapped = env.envs[0]
        while not isinstance(wrapped, ResidualWrapper) and hasattr(wrapped, "env"):
            wrapped = wrapped.env
        assert isinstance(wrapped, ResidualWrapper)
        assert wrapped.core.scale == cfg.residual_scale
        assert wrapped.core.taps == cfg.residual_taps
    if algo == "td3":
        assert model.action_noise is not None
        assert float(model.action_noise._sigma[0]) == cfg.action_noise_sigma
    env.close()


def test_the_zoo_policy_kwargs_string_is_parsed_never_evaluated(tmp_path: Path) -> None:
    path = tmp_path / "ppo.yml"
    path.write_text('default:\n  policy_kwargs: "dict(net_arch=[32, 16], activation_fn=nn.ELU)"\n')
    cfg = load_config("ppo", ENV_ID, path=path)
    assert cfg.policy_kwargs.net_arch == (32, 16) and cfg.policy_kwargs.activation_fn == "elu"
    for text, match in [
        ("dict(net_arch=__import__('os').getcwd())", "cannot use"),
        ("dict(activation_fn=nn.Sigmoid)", "cannot use"),
        ("print(1)", "must be dict"),
        ("dict(net_arch=[64", "not valid"),
        ("dict(log_std_init=-2)", "unknown policy_kwargs"),
    ]:
        path.write_text(f'default:\n  policy_kwargs: "{text}"\n')
        with pytest.raises(ConfigError, match=match):
            load_config("ppo", ENV_ID, path=path)


@pytest.mark.parametrize(
    ("block", "match"),
    [
        ("  env_wrapper: rl_zoo3.wrappers.TimeFeatureWrapper\n", "not supported"),
        ("  env_wrapper:\n    - agents.residual.ResidualWrapper: {scale: 0.1}\n", "takes base"),
        (
            "  env_wrapper:\n    - agents.residual.ResidualWrapper: {base: lqi, taps: 1}\n",
            "taps must be 0 or an int",
        ),
        (
            "  env_wrapper: agents.residual.ResidualWrapper\n  residual: pi_ff\n",
            "not both",
        ),
        ("  noise_type: ornstein-uhlenbeck\n  noise_std: 0.1\n", "noise_type"),
    ],
)
def test_bad_zoo_keys_are_rejected(tmp_path: Path, block: str, match: str) -> None:
    path = tmp_path / "td3.yml"
    path.write_text(f"default:\n{block}")
    with pytest.raises(ConfigError, match=match):
        load_config("td3", ENV_ID, path=path)


@pytest.mark.slow
def test_rl_zoo_train_runs_on_the_committed_ppo_config(tmp_path: Path) -> None:
    """The documented command, with a budget of one rollout (8 envs x 512 steps)."""
    pytest.importorskip("rl_zoo3")
    from stable_baselines3 import PPO

    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", ENV_ID]
    cmd += ["--gym-packages", "telesurg_env", "--conf-file", "configs/ppo.yml"]
    cmd += ["-n", "4096", "--eval-freq", "-1", "--log-folder", str(tmp_path), "--seed", "0"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    (zip_path,) = tmp_path.glob("ppo/TeleSurg-LeadScrew-v0_*/TeleSurg-LeadScrew-v0.zip")
    assert PPO.load(zip_path, device="cpu").num_timesteps == 4096
