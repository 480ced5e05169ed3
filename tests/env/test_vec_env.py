"""SB3's VecEnv adapter over the batched env (agents.vec_env) and the batched env's
same-step autoreset, against SB3's own DummyVecEnv over single envs."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from helpers import ENV_ID
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from agents.vec_env import TeleSurgVecEnv
from telesurg_env.envs.vector import INFO_KEYS, LeadScrewVectorEnv
from telesurg_env.params import paper_axis

SHORT = paper_axis("z").with_(travel_min_m=-0.03, travel_max_m=0.03, home_switch_m=-0.025)
HORIZON = 40


def _actions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Strong voltages one way for the first copies (end stops), weak ones for the
    others (the time limit): both kinds of episode end occur."""
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    scale = np.where(np.arange(n) < n // 2, 1.0, 0.05)
    return (sign * scale * rng.uniform(0.0, 1.0, n)).reshape(n, 1).astype(np.float32)


def test_adapter_steps_like_sb3s_dummy_vec_env_over_single_envs() -> None:
    """Same seeds and actions: the same observations, rewards, dones, terminal
    observations, TimeLimit.truncated flags and infos as SB3's DummyVecEnv."""
    n, kwargs = 4, {"params": SHORT, "reference": "sine"}
    ours = TeleSurgVecEnv(n, max_episode_steps=HORIZON, **kwargs)
    theirs = DummyVecEnv(
        [lambda: gym.make(ENV_ID, max_episode_steps=HORIZON, **kwargs) for _ in range(n)]
    )
    assert isinstance(ours, VecEnv)
    ours.seed(5)
    theirs.seed(5)
    np.testing.assert_allclose(ours.reset(), theirs.reset(), rtol=0, atol=1e-4)
    for i in range(n):
        for k in INFO_KEYS:
            assert ours.reset_infos[i][k] == pytest.approx(theirs.reset_infos[i][k], abs=1e-9)
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(3 * HORIZON):
        a = _actions(rng, n)
        o1, r1, d1, i1 = ours.step(a)
        o2, r2, d2, i2 = theirs.step(a)
        assert r1.dtype == np.float32 and d1.dtype == np.bool_
        np.testing.assert_array_equal(d1, d2, err_msg=f"t={t}")
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-4, err_msg=f"t={t}")
        np.testing.assert_allclose(r1, r2, rtol=1e-6, atol=1e-9, err_msg=f"t={t}")
        for i in range(n):
            for k in INFO_KEYS:
                assert i1[i][k] == pytest.approx(i2[i][k], rel=1e-9, abs=1e-9), (k, t, i)
            if d1[i]:
                np.testing.assert_allclose(
                    i1[i]["terminal_observation"], i2[i]["terminal_observation"], atol=1e-4
                )
                assert i1[i]["TimeLimit.truncated"] == i2[i]["TimeLimit.truncated"]
                ends["truncated" if i1[i]["TimeLimit.truncated"] else "terminated"] += 1
            else:
                assert "terminal_observation" not in i1[i]
    assert ends["terminated"] > 0 and ends["truncated"] > 0, ends


def test_adapter_rewards_equal_the_batched_envs() -> None:
    """The adapter adds no reward shaping: its rewards are the batched env's (next-step
    mode; the adapter's same-step restarts line up with it until the first end)."""
    n = 3
    ours = TeleSurgVecEnv(n, max_episode_steps=HORIZON)
    plain = LeadScrewVectorEnv(n, max_episode_steps=HORIZON)
    ours.seed(2)
    ours.reset()
    plain.reset(seed=2)
    rng = np.random.default_rng(3)
    for _ in range(HORIZON - 1):  # before any episode ends
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        _, r1, d1, _ = ours.step(a)
        _, r2, te, tr, _ = plain.step(a)
        assert not d1.any() and not (te | tr).any()
        np.testing.assert_array_equal(r1, r2.astype(np.float32))


def test_ppo_learns_on_the_adapter() -> None:
    venv = TeleSurgVecEnv(4, max_episode_steps=50)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256


def test_adapter_attributes_methods_and_bad_input() -> None:
    venv = TeleSurgVecEnv(2, max_episode_steps=10)
    assert venv.get_attr("dt") == [0.01, 0.01]
    assert venv.get_attr("dt", indices=[1]) == [0.01]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    assert venv.seed(7) == [7, 8]
    venv.set_attr("dt", 0.01)
    with pytest.raises(ValueError, match="indices must be None"):
        venv.set_attr("dt", 0.01, indices=[0])
    with pytest.raises(ValueError, match="info_keys"):
        TeleSurgVecEnv(2, info_keys=["no_such_key"])
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 1), dtype=np.float32))
    light = TeleSurgVecEnv(2, max_episode_steps=3, info_keys=())
    light.reset()
    with pytest.raises(ValueError, match=r"one action per copy, shape \(2, 1\).*\(3, 1\)"):
        light.step(np.zeros((3, 1), dtype=np.float32))
    for _ in range(3):
        _, _, dones, infos = light.step(np.zeros((2, 1), dtype=np.float32))
    assert dones.all() and set(infos[0]) == {"terminal_observation", "TimeLimit.truncated"}


def test_batched_env_same_step_autoreset_matches_gymnasiums_sync_vector_env() -> None:
    """Gymnasium's SyncVectorEnv in same-step mode is the reference for the keys:
    final_obs / final_info and their masks on the step an episode ends."""
    kwargs: dict[str, Any] = {"num_envs": 2, "max_episode_steps": 3}
    ours = LeadScrewVectorEnv(autoreset_mode="SameStep", **kwargs)
    sync = gym.make_vec(
        ENV_ID,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
        **kwargs,
    )
    assert ours.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    ours.reset(seed=0)
    sync.reset(seed=0)
    a = np.full((2, 1), 0.5, dtype=np.float32)
    for t in range(3):
        o1, _, _, tr1, mine = ours.step(a)
        o2, _, _, tr2, theirs = sync.step(a)
        assert set(mine) == set(theirs), t
    assert tr1.all() and tr2.all()
    assert set(mine["final_info"]) == set(theirs["final_info"])
    for k in INFO_KEYS:
        np.testing.assert_allclose(mine["final_info"][k], theirs["final_info"][k], atol=1e-9)
        np.testing.assert_array_equal(mine["final_info"][f"_{k}"], theirs["final_info"][f"_{k}"])
        np.testing.assert_allclose(mine[k], theirs[k], atol=1e-9, err_msg=k)
    np.testing.assert_array_equal(mine["_final_obs"], theirs["_final_obs"])
    np.testing.assert_allclose(
        np.stack(mine["final_obs"]), np.stack(theirs["final_obs"]), atol=1e-4
    )
    np.testing.assert_allclose(o1, o2, atol=1e-4)  # already the next episode's start
    with pytest.raises(ValueError, match="autoreset_mode"):
        LeadScrewVectorEnv(2, autoreset_mode="Disabled")
