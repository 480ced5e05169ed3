"""Training: typed YAML configs, smoke training, resume, seeding, the residual policy."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import telesurg_env  # noqa: F401
from agents.config import ALGOS, ConfigError, load_config
from agents.policy import AgentLoadError, load_agent
from agents.residual import ResidualCore, ResidualWrapper, base_for_env
from agents.train import latest_checkpoint, train
from telesurg.cli import main

ENV_ID = "TeleSurg/LeadScrew-v0"
FAST_ENV = {"reference": "surgeon", "ref_history": 4, "episode_s": 1.0}


def write_yaml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def tiny_sac(tmp_path: Path, residual: str | None = "pi_ff") -> Path:
    res = f"  residual: {residual}\n  residual_scale: 0.2\n" if residual else ""
    return write_yaml(
        tmp_path / "sac.yml",
        "default:\n  policy: MlpPolicy\n  n_timesteps: 300\n  learning_starts: 100\n"
        "  batch_size: 32\n  buffer_size: 1000\n  policy_kwargs:\n    net_arch: [16, 16]\n"
        f"{ENV_ID}:\n{res}  env_kwargs:\n    reference: surgeon\n    ref_history: 4\n",
    )


# ------------------------------------------------------------------ configs
@pytest.mark.parametrize("algo", ALGOS)
def test_the_committed_configs_load_and_validate(algo: str) -> None:
    cfg = load_config(algo, ENV_ID)
    assert cfg.algo == algo and cfg.env_id == ENV_ID
    assert cfg.n_timesteps > 0
    gym.make(ENV_ID, **cfg.env_kwargs).close()  # the env kwargs are valid


def test_env_block_overrides_default_and_cli_overrides_env_block(tmp_path: Path) -> None:
    cfg = load_config("sac", ENV_ID, path=tiny_sac(tmp_path), env_kwargs={"ref_history": 7})
    assert cfg.env_kwargs == {"reference": "surgeon", "ref_history": 7}
    assert cfg.hyperparams["batch_size"] == 32
    assert cfg.policy_kwargs.net_arch == (16, 16)
    assert cfg.residual == "pi_ff"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("default:\n  learning_rat: 0.1\n", "unknown key 'learning_rat'"),
        ("default:\n  batch_size: '256'\n", "batch_size must be int"),
        ("default:\n  batch_size: true\n", "batch_size must be int"),
        ("default:\n  learning_rate: \"__import__('os').getcwd()\"\n", "learning_rate must be"),
        ("default:\n  policy_kwargs:\n    activation_fn: sigmoid\n", "activation_fn"),
        ("default:\n  policy_kwargs:\n    net_arch: [64, -1]\n", "net_arch"),
        ("default:\n  residual: best_pi\n", "residual"),
        ("TeleSurg/Nope-v0:\n  n_envs: 1\ndefault: {}\n", "not a registered env id"),
        ("nodefault:\n  n_envs: 1\n", "default"),
        # one line, with where (the parser's own message has the line and a caret)
        ("default: [1, 2\n", r"not valid YAML: expected ',' or '\]', but got .* at line 2, "),
    ],
)
def test_bad_configs_are_rejected_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        load_config("sac", ENV_ID, path=write_yaml(tmp_path / "c.yml", text))


def test_unknown_algorithm_and_env_id() -> None:
    with pytest.raises(ConfigError, match="unknown algorithm 'a2c'"):
        load_config("a2c", ENV_ID)
    with pytest.raises(ConfigError, match="unknown env id"):
        load_config("sac", "TeleSurg/Nope-v0")


def test_ppo_keys_are_not_accepted_for_sac(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown key 'n_epochs' for sac"):
        load_config("sac", ENV_ID, path=write_yaml(tmp_path / "c.yml", "default:\n  n_epochs: 3\n"))


# --------------------------------------------------------- residual policy
def test_residual_with_zero_correction_is_the_base_controller() -> None:
    """The residual policy starts at the base controller's performance: with a zero
    correction, the wrapped env sees exactly the base controller's actions (through the
    residual's brake-before-reversal safety layer)."""
    from baselines.reversal import BrakeBeforeReversal

    env_a = gym.make(ENV_ID, **FAST_ENV)
    env_b = ResidualWrapper(gym.make(ENV_ID, **FAST_ENV), "pi_ff", scale=0.2)
    raw = base_for_env("pi_ff", env_a)
    base = BrakeBeforeReversal(base_for_env("pi_ff", env_a))
    obs_a, _ = env_a.reset(seed=3)
    obs_b, _ = env_b.reset(seed=3)
    assert obs_b.shape == (obs_a.shape[0] + 1,)
    start = np.array([True])
    for _ in range(100):
        a_raw, _ = raw.predict(obs_a, episode_start=start)
        a, _ = base.predict(obs_a, episode_start=start)
        start = np.array([False])
        np.testing.assert_allclose(obs_b[-1], a_raw[0], rtol=0, atol=1e-7)  # the base action
        obs_a, r_a, *_ = env_a.step(a)
        obs_b, r_b, *_ = env_b.step(np.zeros(1, np.float32))
        np.testing.assert_allclose(obs_b[:-1], obs_a, atol=1e-5)
        assert r_b == pytest.approx(r_a, rel=1e-9, abs=1e-12)


def test_residual_taps_observe_shift_invariant_history_and_start_at_the_base() -> None:
    """With ``taps`` the agent observes the history as ``(r[k - lag] - r[k]) / 10 mm`` at
    geometric lags over the whole ``ref_history``, plus encoder, error, previous and base
    action; a zero correction still plays exactly the base controller (ridge_lqi_brake)."""
    from agents.residual import FEATURE_SCALE_MM, history_lags

    kw = {**FAST_ENV, "ref_history": 120, "command_latency_s": 0.25}
    env_a = gym.make(ENV_ID, **kw)
    env_b = ResidualWrapper(gym.make(ENV_ID, **kw), "ridge_lqi_brake", scale=0.5, taps=12)
    base = base_for_env("ridge_lqi_brake", env_a)
    lags = history_lags(120, 12)
    assert lags[0] == 1 and lags[-1] == 120 and np.all(np.diff(lags) > 0)
    assert env_b.observation_space.shape == (4 + lags.size,)
    obs_a, _ = env_a.reset(seed=5)
    obs_b, _ = env_b.reset(seed=5)
    start = np.array([True])
    for _ in range(100):
        a, _ = base.predict(obs_a, episode_start=start)
        start = np.array([False])
        want = (obs_a[3 + lags - 1] - obs_a[1]) / FEATURE_SCALE_MM
        np.testing.assert_allclose(obs_b[4:], want, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(obs_b[1], obs_a[2] / FEATURE_SCALE_MM, rtol=1e-6)
        np.testing.assert_allclose(obs_b[3], a[0], atol=1e-7)  # the base action
        obs_a, r_a, *_ = env_a.step(a)
        obs_b, r_b, *_ = env_b.step(np.zeros(1, np.float32))
        assert r_b == pytest.approx(r_a, rel=1e-9, abs=1e-12)
    assert np.ptp(obs_b[4:]) > 0  # the surgeon moved: the features are not all zero
    for bad in (1, 201, 2.5, True):
        with pytest.raises(ValueError, match="taps must be an int in"):
            ResidualWrapper(gym.make(ENV_ID, **kw), "pi_ff", taps=bad)  # type: ignore[arg-type]


def test_a_prediction_residual_shifts_the_reference_lqi_tracks_after_the_ridge() -> None:
    """``correct="prediction"``: the innermost controller (LQI) tracks the ridge
    prediction plus ``scale x 10 mm x action``; the agent observes the ridge's own
    ``x_hat - r``; a zero correction is exactly ridge_lqi_brake."""
    from agents.residual import FEATURE_SCALE_MM, ResidualCore

    kw = {**FAST_ENV, "ref_history": 600, "command_latency_s": 0.25, "episode_s": 3.0}
    env_a = gym.make(ENV_ID, **kw)
    env_b = ResidualWrapper(
        gym.make(ENV_ID, **kw), "ridge_lqi_brake", scale=1.0, taps=20, correct="prediction"
    )
    base = base_for_env("ridge_lqi_brake", env_a)
    obs_a, _ = env_a.reset(seed=2)
    obs_b, _ = env_b.reset(seed=2)
    start = np.array([True])
    for _ in range(250):
        a, _ = base.predict(obs_a, episode_start=start)
        start = np.array([False])
        obs_a, r_a, *_ = env_a.step(a)
        obs_b, r_b, *_ = env_b.step(np.zeros(1, np.float32))
        assert r_b == pytest.approx(r_a, rel=1e-9, abs=1e-12)
    # What the innermost controller sees: the ridge's prediction plus the correction.
    core = env_b.core
    lqi = core.offset.inner  # type: ignore[union-attr]
    seen: list[float] = []
    real_predict = lqi.predict

    def spy(obs: np.ndarray, *args: object, **kwargs: object) -> tuple[np.ndarray, object]:
        seen.append(float(np.asarray(obs).reshape(-1, obs.shape[-1])[0, 1]))
        return real_predict(obs, *args, **kwargs)

    lqi.predict = spy  # type: ignore[method-assign]
    # The next period, as the wrapper runs it (obs_a is env_b's raw observation too).
    ridge_ahead = float(core.ridge_offset_mm(obs_a))
    assert abs(ridge_ahead) > 0.1  # the surgeon is moving: a real prediction
    aug, _ = core.augment(obs_a, np.array([False]))
    np.testing.assert_allclose(aug, obs_b, rtol=1e-6)
    assert aug[3] == pytest.approx(ridge_ahead / FEATURE_SCALE_MM, rel=1e-5)
    core.combine(None, np.array([0.3], np.float32))
    assert seen[-1] == pytest.approx(obs_a[1] + ridge_ahead + 3.0, rel=1e-6, abs=1e-4)
    for bad_base in ("lqi", "pi_ff_brake"):
        with pytest.raises(ValueError, match="needs a base with a ridge predictor"):
            ResidualCore(
                base_for_env(bad_base, env_a), 1.0, taps=20, ref_history=600, correct="prediction"
            )
    with pytest.raises(ValueError, match="ref_history >= the ridge"):
        ResidualCore(base, 1.0, taps=20, ref_history=100, correct="prediction")
    with pytest.raises(ValueError, match="correct must be one of"):
        ResidualCore(base, 1.0, correct="voltage")


def test_a_residual_agent_with_taps_trains_exports_and_loads(tmp_path: Path) -> None:
    """``env_wrapper`` taps reach the training env, agent.json and the deployed agent."""
    cfg_path = write_yaml(
        tmp_path / "sac.yml",
        "default:\n  policy: MlpPolicy\n  n_timesteps: 200\n  learning_starts: 100\n"
        "  batch_size: 32\n  buffer_size: 1000\n  policy_kwargs:\n    net_arch: [8]\n"
        f"{ENV_ID}:\n  env_wrapper:\n    - agents.residual.ResidualWrapper:\n"
        "        base: pi_ff\n        scale: 0.2\n        taps: 6\n"
        "  env_kwargs:\n    reference: surgeon\n    ref_history: 30\n    episode_s: 1.0\n",
    )
    cfg = load_config("sac", ENV_ID, path=cfg_path)
    assert (cfg.residual, cfg.residual_taps) == ("pi_ff", 6)
    assert "residual_taps" not in cfg.hyperparams
    model = train(cfg, seed=0, out_dir=tmp_path / "run", eval_freq=100, progress_bar=False)
    meta = json.loads((model.parent / "agent.json").read_text())
    assert meta["residual_taps"] == 6
    env = gym.make(ENV_ID, **cfg.env_kwargs)
    agent = load_agent(model.parent, env)
    assert agent.core is not None and agent.core.taps == 6
    obs, _ = env.reset(seed=1)
    action, _ = agent.predict(obs, episode_start=np.array([True]))
    assert action.shape == (1,) and -1 <= float(action[0]) <= 1
    with pytest.raises(AgentLoadError, match="observation shape"):
        load_agent(model.parent, gym.make(ENV_ID, **{**cfg.env_kwargs, "ref_history": 4}))


def test_residual_core_brakes_before_a_reversal() -> None:
    class Constant:
        def __init__(self) -> None:
            self.value = 0.5

        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
            return np.array([self.value], np.float32), state

    base = Constant()
    core = ResidualCore(base, 1.0)
    obs = np.zeros(8, np.float32)
    _, a_base = core.augment(obs, np.array([True]))
    assert core.combine(a_base, np.array([0.0]))[0] == pytest.approx(0.5)
    base.value = -0.5
    _, a_base = core.augment(obs, np.array([False]))
    assert core.combine(a_base, np.array([0.0]))[0] == 0.0  # one braking period at 0 V
    _, a_base = core.augment(obs, np.array([False]))
    assert core.combine(a_base, np.array([0.0]))[0] == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="residual_scale"):
        ResidualCore(base, 0.0)


def test_residual_core_brakes_each_env_of_a_batch_on_its_own() -> None:
    """The residual agents use the same brake as ``BrakeBeforeReversal``, per env: an
    episode starting in env 0 does not clear env 1's memory, so env 1's reversal in
    that same period is still braked (the old copy forgot every env's last action
    whenever any episode started)."""
    from baselines.reversal import BrakeBeforeReversal, ReversalBrake

    class Table:
        def __init__(self) -> None:
            self.value = np.array([[0.5], [0.5]], np.float32)

        def predict(self, obs, state=None, episode_start=None, deterministic=True):  # type: ignore[no-untyped-def]
            return self.value.copy(), state

    base = Table()
    core = ResidualCore(base, 1.0)
    assert isinstance(core.brake, ReversalBrake)
    wrapped = BrakeBeforeReversal(base)  # the classic wrapper, for the same sequence
    obs = np.zeros((2, 8), np.float32)
    zero = np.zeros((2, 1), np.float32)
    steps = [
        (np.array([True, True]), [[0.5], [0.5]], [[0.5], [0.5]]),
        (np.array([True, False]), [[-0.5], [-0.5]], [[-0.5], [0.0]]),  # env 1 brakes
        (np.array([False, False]), [[-0.5], [-0.5]], [[-0.5], [-0.5]]),
    ]
    for starts, value, expected in steps:
        base.value = np.array(value, np.float32)
        _, a_base = core.augment(obs, starts)
        np.testing.assert_array_equal(core.combine(a_base, zero), expected)
        np.testing.assert_array_equal(wrapped.predict(obs, episode_start=starts)[0], expected)
    assert ResidualCore(base, 1.0, brake=False).brake is None


# ------------------------------------------------------------------ training
@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("train")
    cfg = load_config("sac", ENV_ID, path=tiny_sac(tmp), env_kwargs={"episode_s": 1.0})
    out = tmp / "run"
    model = train(
        cfg,
        seed=0,
        out_dir=out,
        eval_freq=150,
        checkpoint_freq=100,
        progress_bar=False,
        n_eval_episodes=1,
    )
    return out, model


def test_smoke_training_writes_the_agent_logs_checkpoints_and_evaluations(
    trained: tuple[Path, Path],
) -> None:
    out, model = trained
    assert model == out / "model.zip" and model.is_file()
    meta = json.loads((out / "agent.json").read_text())
    assert meta["algo"] == "sac" and meta["residual"] == "pi_ff" and meta["seed"] == 0
    assert len(meta["config_hash"]) == 12
    assert latest_checkpoint(out / "checkpoints") == (
        out / "checkpoints" / "rl_model_300_steps.zip",
        300,
    )
    assert (out / "checkpoints" / "rl_model_replay_buffer_300_steps.pkl").is_file()
    progress = list((out / "logs").glob("*/progress.csv"))
    assert progress and progress[0].stat().st_size > 0
    assert list((out / "logs").glob("*/events.out.tfevents.*"))
    ev = np.load(out / "eval" / "evaluations.npz")
    assert list(ev["timesteps"]) == [150, 300]


def test_a_trained_agent_loads_and_acts_in_the_action_space(trained: tuple[Path, Path]) -> None:
    out, _ = trained
    env = gym.make(ENV_ID, **FAST_ENV)
    agent = load_agent(out, env)
    obs, _ = env.reset(seed=1)
    for k in range(20):
        a, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        assert env.action_space.contains(a)
        obs, *_ = env.step(a)


def test_training_resumes_from_the_last_checkpoint(
    trained: tuple[Path, Path], tmp_path: Path
) -> None:
    """A run stopped at 300 steps, started again with a 500-step budget, continues from
    its last checkpoint (300) instead of starting over."""
    import shutil

    from stable_baselines3 import SAC

    out, _ = trained
    run = tmp_path / "run"
    shutil.copytree(out, run)
    cfg = load_config(
        "sac", ENV_ID, path=tiny_sac(tmp_path), env_kwargs={"episode_s": 1.0}, n_timesteps=500
    )
    train(cfg, seed=0, out_dir=run, eval_freq=10_000, checkpoint_freq=100, progress_bar=False)
    assert latest_checkpoint(run / "checkpoints") == (
        run / "checkpoints" / "rl_model_500_steps.zip",
        500,
    )
    assert SAC.load(run / "last_model.zip").num_timesteps == 500


def test_same_seed_same_agent(tmp_path: Path) -> None:
    text = (
        "default:\n  n_timesteps: 128\n  n_envs: 2\n  n_steps: 32\n  batch_size: 32\n"
        "  n_epochs: 1\n  policy_kwargs:\n    net_arch: [8]\n"
        f"{ENV_ID}:\n  env_kwargs:\n    episode_s: 1.0\n    ref_history: 2\n"
    )
    cfg = load_config("ppo", ENV_ID, path=write_yaml(tmp_path / "ppo.yml", text))
    params = []
    for name in ("a", "b"):
        model = train(cfg, seed=5, out_dir=tmp_path / name, eval_freq=10_000, progress_bar=False)
        from stable_baselines3 import PPO

        params.append(PPO.load(model).policy.parameters_to_vector())
    np.testing.assert_array_equal(params[0], params[1])


def test_bad_seed_is_rejected_before_anything_is_written(tmp_path: Path) -> None:
    cfg = load_config("sac", ENV_ID, path=tiny_sac(tmp_path))
    with pytest.raises(ValueError, match="seed"):
        train(cfg, seed=-1, out_dir=tmp_path / "x")
    with pytest.raises(ValueError, match="held out"):
        train(cfg, seed=10_000, out_dir=tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


# ---------------------------------------------------------------- bad agents
def test_missing_or_corrupt_agent_files_are_named(
    trained: tuple[Path, Path], tmp_path: Path
) -> None:
    import shutil

    out, _ = trained
    env = gym.make(ENV_ID, **FAST_ENV)
    with pytest.raises(AgentLoadError, match="trained agent file missing"):
        load_agent(tmp_path, env)
    bad = tmp_path / "bad"
    bad.mkdir()
    shutil.copy2(out / "agent.json", bad / "agent.json")
    (bad / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(AgentLoadError, match="cannot be loaded"):
        load_agent(bad, env)
    (bad / "agent.json").write_text("{not json")
    with pytest.raises(AgentLoadError, match=r"agent\.json"):
        load_agent(bad, env)
    other = gym.make(ENV_ID, reference="surgeon", ref_history=9)
    with pytest.raises(AgentLoadError, match="observation"):
        load_agent(out, other)


def test_cli_train_rejects_bad_env_kwargs_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "run"
    rc = main(
        [
            "train",
            "--algo",
            "sac",
            "--env-kwarg",
            "command_latency_s=11",
            "--out",
            str(out),
            "--steps",
            "10",
        ]
    )
    assert rc == 2
    assert not out.exists()
    assert main(["train", "--algo", "sac", "--env-kwarg", "novalue", "--out", str(out)]) == 2


# ---------------------------------------------------------- the batched env
def test_batched_training_envs_step_as_sb3s_single_envs() -> None:
    """``make_training_env(..., batched=True)`` (the batched env through SB3's
    ``VecEnv`` adapter and ``VecMonitor``) gives SB3 the observations and rewards of
    ``make_vec_env``'s single envs, copy for copy, under the same actions."""
    from agents.train import make_training_env

    cfg = load_config("ppo", ENV_ID, env_kwargs={"reference": "surgeon", "ref_history": 4})
    single = make_training_env(cfg, seed=11, n_envs=3)
    batched = make_training_env(cfg, seed=11, n_envs=3, batched=True)
    np.testing.assert_array_equal(batched.reset(), single.reset())
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-1, 1, size=(3, 1)).astype(np.float32)
        obs_b, rew_b, done_b, _ = batched.step(a)
        obs_s, rew_s, done_s, _ = single.step(a)
        np.testing.assert_array_equal(obs_b, obs_s)
        np.testing.assert_allclose(rew_b, rew_s, rtol=1e-6)
        np.testing.assert_array_equal(done_b, done_s)
    batched.close()
    single.close()


def test_cli_trains_on_the_batched_env(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cfg = tiny_sac(tmp_path, residual=None)
    rc = main(
        [
            *("train", "--algo", "sac", "--config", str(cfg), "--out", str(out), "--batched"),
            *("--steps", "200", "--eval-freq", "200", "--no-progress"),
        ]
    )
    assert rc == 0 and (out / "model.zip").is_file()
    meta = json.loads((out / "agent.json").read_text())
    assert meta["batched"] is True and meta["n_timesteps"] == 200


def test_cli_batched_training_refuses_a_residual_agent_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    rc = main(
        [
            *("train", "--algo", "sac", "--config", str(tiny_sac(tmp_path)), "--out", str(out)),
            *("--batched", "--steps", "10"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--batched does not take a residual agent" in err[0]
    assert not out.exists()
    rc = main(
        ["train", "--algo", "sac", "--env", "TeleSurg/Arm4DOF-v0", "--out", str(out), "--batched"]
    )
    assert rc == 2 and "--batched trains on TeleSurg/LeadScrew-v0" in capsys.readouterr().err
    assert not out.exists()


def test_cli_train_refuses_an_empty_out_and_an_empty_env_kwarg_key(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--out ""`` would be the current folder (it was: the run landed there), and
    ``=3`` has no key; a bad value's message ends with the argument's range, without
    gymnasium's list of every keyword argument."""
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--algo", "ppo", "--out", "", "--steps", "10"]) == 2
    assert "--out must not be empty" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo", "--env-kwarg", "=3", "--out", "run"]) == 2
    assert "--env-kwarg must be KEY=VALUE, got '=3'" in capsys.readouterr().err
    bad = ["train", "--algo", "ppo", "--env-kwarg", "command_latency_s=abc", "--out", "run"]
    assert main(bad) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith("got 'abc'")
    assert list(tmp_path.iterdir()) == []


def test_a_resumed_run_keeps_its_settings_and_records_its_envs(tmp_path: Path) -> None:
    """Resuming with another config or seed would describe another run in agent.json
    (it was accepted: the env kwargs recorded were the new ones, the model trained on
    the old): refused before anything is written. A bigger budget continues it, and a
    part trained on the batched env is recorded as such."""
    out = tmp_path / "run"
    path = tiny_sac(tmp_path, residual=None)
    cfg = load_config("sac", ENV_ID, path=path, n_timesteps=200)
    quick = {"eval_freq": 10**6, "n_eval_episodes": 1, "progress_bar": False}
    train(cfg, seed=0, out_dir=out, **quick)
    meta = (out / "agent.json").read_text()
    assert json.loads(meta)["batched"] is False
    longer = replace(cfg, n_timesteps=400)
    other = load_config("sac", ENV_ID, path=path, n_timesteps=400, env_kwargs={"ref_history": 7})
    for run, seed in ((other, 0), (longer, 3)):
        with pytest.raises(ValueError, match="holds a run made with"):
            train(run, seed=seed, out_dir=out, **quick)
        assert (out / "agent.json").read_text() == meta
    train(longer, seed=0, out_dir=out, batched=True, **quick)
    assert json.loads((out / "agent.json").read_text())["batched"] == [[0, False], [200, True]]
    # Started again when it is done, it trains nothing and its record stays.
    train(longer, seed=0, out_dir=out, **quick)
    assert json.loads((out / "agent.json").read_text())["batched"] == [[0, False], [200, True]]
