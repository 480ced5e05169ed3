"""The registered environments: API conformance, seeding, the batched env's equivalence
with N single envs, info contents, rendering."""

from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from helpers import ARM_ID, ENV_ID, EXACT_M, make_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from telesurg_env.params import paper_axis

ENV_IDS = [ENV_ID, ARM_ID]
INFO_KEYS = ("true_position_m", "true_velocity_m_s", "true_error_m", "power_w", "current_a")
#: Every key of the single-axis env's ``info`` (step and reset).
STEP_INFO_KEYS = (
    "true_position_m",
    "true_velocity_m_s",
    "true_error_m",
    "received_error_m",
    "surgeon_position_m",
    "received_reference_m",
    "voltage_v",
    "current_a",
    "power_w",
    "peak_power_w",
    "energy_j",
    "copper_loss_j",
    "friction_loss_j",
    "time_s",
)


# ---------------------------------------------------------------- conformance
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_env_checker(env_id: str, render_mode: str | None) -> None:
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_sb3_env_checker(env_id: str, render_mode: str | None) -> None:
    env = gym.make(env_id, render_mode=render_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_checkers_with_every_nuisance_switched_on(env_id: str) -> None:
    kw = {
        "command_latency_s": 0.1,
        "command_jitter_s": 0.02,
        "command_loss_prob": 0.1,
        "actuation_latency_s": 0.015,
        "sensor_latency_s": 0.01,
        "loop_jitter_s": 0.005,
        "loop_loss_prob": 0.05,
        "effects": ["coulomb_friction", "current_limit"],
        "ir_camera": {"outlier_prob": 0.02},
    }
    env = gym.make(env_id, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
        sb3_check_env(gym.make(env_id, **kw).unwrapped)


# ------------------------------------------------------------------- seeding
NOISY: dict[str, Any] = {
    "command_latency_s": 0.05,
    "command_jitter_s": 0.02,
    "command_loss_prob": 0.1,
    "loop_jitter_s": 0.004,
    "loop_loss_prob": 0.05,
    "ir_camera": {"outlier_prob": 0.02},
}


def rollout(env: gym.Env, seed: int, n: int, action_seed: int = 0) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(action_seed)
    for _ in range(n):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        flat = [obs.ravel(), [r, term, trunc]]
        flat += [np.ravel(info[k]) for k in INFO_KEYS]
        out.append(np.concatenate([np.asarray(f, dtype=np.float64) for f in flat]))
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_same_seed_same_rollout(env_id: str) -> None:
    a = rollout(gym.make(env_id, **NOISY), seed=7, n=150)
    b = rollout(gym.make(env_id, **NOISY), seed=7, n=150)
    c = rollout(gym.make(env_id, **NOISY), seed=8, n=150)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(a, c, strict=False))


def test_reseeding_the_same_env_replays_the_episode() -> None:
    env = gym.make(ENV_ID, **NOISY)
    a = rollout(env, seed=3, n=80)
    b = rollout(env, seed=3, n=80)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_extending_past_the_planned_episode_changes_nothing(env_id: str) -> None:
    """``episode_s`` only sizes the pre-drawn schedules: a run longer than it extends
    the random streams without touching the past. (Up to round-off: the surgeon
    model's matrix product over a longer time grid may differ in the last bit.)"""
    kw = {**NOISY, "reference": "surgeon", "effects": ["coulomb_friction"]}
    short = rollout(gym.make(env_id, episode_s=0.37, max_episode_steps=400, **kw), 5, 300)
    long = rollout(gym.make(env_id, episode_s=10.0, max_episode_steps=400, **kw), 5, 300)
    assert len(short) == len(long) > 100
    for x, y in zip(short, long, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_reset_option_reference_applies_to_one_episode() -> None:
    env = make_env(reference="step")
    env.reset(seed=0, options={"reference": {"kind": "sine", "amplitude_m": 0.1}})
    infos = [env.step(np.array([0.0]))[4] for _ in range(100)]
    assert infos[-1]["surgeon_position_m"] == pytest.approx(0.1 * math.sin(2 * math.pi * 0.25))
    env.reset(seed=0)
    infos = [env.step(np.array([0.0]))[4] for _ in range(100)]
    assert infos[-1]["surgeon_position_m"] == pytest.approx(0.05)  # back to the step


# --------------------------------------------------------- batched vs single
def compare_vector_with_singles(
    kwargs: dict[str, Any],
    n_envs: int = 3,
    n_steps: int = 200,
    seed: int = 3,
    info_keys: tuple[str, ...] = STEP_INFO_KEYS,
    action_fn: Any = None,
) -> dict[str, Any]:
    """Step ``gym.make_vec`` and N ``gym.make`` envs (seeds ``seed + i``) with the same
    actions, through Gymnasium's next-step autoreset; everything must agree to
    round-off (1e-9 in SI units; observations are float32 mm, compared exactly up to
    one float32 ulp of 1e3 mm). Returns counts of autoresets seen (``"terminated"``,
    ``"truncated"``) and, under ``"seen"``, each compared info key's values (all envs,
    all compared steps), so that a caller can check the comparison was not vacuous."""
    venv = gym.make_vec(ENV_ID, num_envs=n_envs, max_episode_steps=60, **kwargs)
    envs = [gym.make(ENV_ID, max_episode_steps=60, **kwargs) for _ in range(n_envs)]
    obs_v, info_v = venv.reset(seed=seed)
    for i, e in enumerate(envs):
        o, info = e.reset(seed=seed + i)
        np.testing.assert_allclose(obs_v[i], o, rtol=0, atol=1e-4)
        _assert_vector_info_matches(info_v, i, info, info_keys, "reset")
    rng = np.random.default_rng(1)
    done = np.zeros(n_envs, dtype=bool)
    stats: dict[str, Any] = {"terminated": 0, "truncated": 0}
    seen: dict[str, list[float]] = {k: [] for k in info_keys}
    for t in range(n_steps):
        a = (
            rng.uniform(-1, 1, (n_envs, 1)).astype(np.float32)
            if action_fn is None
            else action_fn(t, rng, n_envs)
        )
        obs_v, r_v, te_v, tr_v, info_v = venv.step(a)
        for i, e in enumerate(envs):
            if done[i]:
                o, info = e.reset()  # next-step autoreset: the vector env returns reset obs
                np.testing.assert_allclose(obs_v[i], o, rtol=0, atol=1e-4, err_msg=f"t={t} i={i}")
                assert r_v[i] == 0.0 and not te_v[i] and not tr_v[i]
                _assert_vector_info_matches(info_v, i, info, info_keys, f"autoreset t={t}")
                continue
            o, r, te, tr, info = e.step(a[i])
            assert (bool(te_v[i]), bool(tr_v[i])) == (te, tr), f"t={t} i={i}"
            np.testing.assert_allclose(obs_v[i], o, rtol=0, atol=1e-4, err_msg=f"t={t} i={i}")
            assert r_v[i] == pytest.approx(r, rel=1e-9, abs=1e-9), f"t={t} i={i}"
            _assert_vector_info_matches(info_v, i, info, info_keys, f"t={t}")
            for k in info_keys:
                seen[k].append(float(info[k]))
            stats["terminated"] += te
            stats["truncated"] += tr
        done = te_v | tr_v
    venv.close()
    stats["seen"] = {k: np.asarray(v) for k, v in seen.items()}
    return stats


def _assert_vector_info_matches(
    info_v: dict[str, Any], i: int, info: dict[str, Any], keys: Any, when: str
) -> None:
    """Copy ``i`` of a vector ``info`` holds the single env's ``info`` (reset or step:
    the same keys), each key with Gymnasium's ``_key`` mask set for that copy."""
    assert set(info) == set(STEP_INFO_KEYS), (when, sorted(set(STEP_INFO_KEYS) ^ set(info)))
    assert {k for k in info_v if not k.startswith("_")} == set(info), when
    for k in keys:
        assert info_v[k][i] == pytest.approx(info[k], rel=1e-9, abs=1e-9), (k, when, i)
        mask = info_v[f"_{k}"]
        assert mask.dtype == np.bool_ and mask.shape == (len(info_v[k]),) and mask[i], (k, when)


SHORT_TRAVEL = paper_axis("z").with_(travel_min_m=-0.03, travel_max_m=0.03, home_switch_m=-0.025)
BACK_DRIVABLE = paper_axis("z").with_(thread_friction_coefficient=0.01)


def biased_actions(t: int, rng: np.random.Generator, n: int) -> np.ndarray:
    """Mostly full voltage one way per copy, so copies hit end stops at different times."""
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return (
        (sign * rng.uniform(0.4, 1.0, n) * (rng.random(n) < 0.9)).reshape(n, 1).astype(np.float32)
    )


VECTOR_CASES: list[tuple[str, dict[str, Any], Any]] = [
    (
        "command_link_and_camera",
        {
            "reference": "sine",
            "command_latency_s": 0.25,
            "command_jitter_s": 0.02,
            "command_loss_prob": 0.1,
            "ir_camera": {"outlier_prob": 0.01},
        },
        None,
    ),
    (
        "effects_quadrature",
        {
            "effects": ["coulomb_friction", {"name": "current_limit", "limit_a": 6}],
            "encoder": "quadrature",
        },
        None,
    ),
    (
        "fixed_loop_latency_single_channel",
        {"actuation_latency_s": 0.015, "sensor_latency_s": 0.02, "encoder": "single_channel"},
        None,
    ),
    (
        "effects_fixed_latency_terminations",
        {
            "params": SHORT_TRAVEL,
            "effects": ["stribeck_friction", "transport_delay"],
            "actuation_latency_s": 0.005,
            "ir_camera": "ideal",
        },
        biased_actions,
    ),
    # Copies that end at their own times restart from next episodes drawn ahead
    # (the spare traces); with drawn links, their links come from those streams too.
    (
        "terminations_drawn_links_spares",
        {
            "params": SHORT_TRAVEL,
            "loop_jitter_s": 0.004,
            "loop_loss_prob": 0.05,
            "command_jitter_s": 0.01,
            "command_latency_s": 0.05,
        },
        biased_actions,
    ),
    (
        "terminations_auto_home_surgeon",
        {"params": SHORT_TRAVEL, "auto_home": True, "reference": "surgeon"},
        biased_actions,
    ),
    # A screw that does not self-lock: a restarted copy's 0 V period lets the carriage
    # fall; it must still report its reset (at rest), also when no other copy ends in
    # that step (the batched env once reported the fall's velocity there).
    ("back_drivable_screw", {"params": BACK_DRIVABLE, "reference": "sine"}, None),
    ("dt_1ms", {"dt": 0.001, "command_latency_s": 0.025, "actuation_latency_s": 0.0025}, None),
    ("no_reference_history", {"ref_history": 0, "command_latency_s": 0.05}, None),
    ("long_reference_history", {"ref_history": 12, "reference": "triangle"}, None),
]


@pytest.mark.parametrize(
    ("label", "kwargs", "action_fn"), VECTOR_CASES, ids=[c[0] for c in VECTOR_CASES]
)
def test_vector_env_equals_single_envs(label: str, kwargs: dict[str, Any], action_fn: Any) -> None:
    stats = compare_vector_with_singles(kwargs, action_fn=action_fn)
    # The comparison went through autoresets (time limit, or end stops when biased).
    assert stats["terminated" if action_fn is biased_actions else "truncated"] >= 3


def test_vector_env_equals_single_envs_with_loop_jitter_and_loss() -> None:
    """Jittery, lossy loop links (the cmp.py case): every info entry, current and peak
    power included, agrees with the single envs."""
    kwargs = {
        "reference": "sine",
        "command_latency_s": 0.25,
        "actuation_latency_s": 0.015,
        "loop_jitter_s": 0.01,
        "loop_loss_prob": 0.1,
        "command_jitter_s": 0.02,
        "ir_camera": {"outlier_prob": 0.01},
    }
    stats = compare_vector_with_singles(kwargs)
    assert stats["truncated"] > 0


def test_vector_env_current_and_peak_power_with_loop_jitter() -> None:
    """Regression (the batched back-end once ran the zero-length padding pieces of a
    jittered period with the period's first command: current and peak power off by up
    to ~130 A / ~740 W). The comparison must see the jitter at work: the currents
    differ from the same run without jitter and loss, and they are not trivially 0."""
    keys = ("current_a", "peak_power_w")
    link = {"actuation_latency_s": 0.015}
    jittered = compare_vector_with_singles(
        {**link, "loop_jitter_s": 0.01, "loop_loss_prob": 0.1}, info_keys=keys
    )["seen"]
    steady = compare_vector_with_singles(link, info_keys=keys)["seen"]
    assert np.mean(np.abs(jittered["current_a"]) > 1.0) > 0.5  # driven most of the time
    assert np.all(jittered["peak_power_w"] >= 0.0) and np.max(jittered["peak_power_w"]) > 10.0
    assert np.max(np.abs(jittered["current_a"] - steady["current_a"])) > 1.0


def test_vector_env_with_effects_and_loop_jitter() -> None:
    """Regression (the batched back-end once took the substep count from the longest
    piece over all copies: with effects and loop jitter a copy integrated differently
    from its single env, 0.1 mm in position). The friction effect must be at work:
    friction loss beyond the viscous one, and positions that differ from the same run
    without the effect."""
    keys = ("true_position_m", "true_velocity_m_s", "friction_loss_j")
    link = {"actuation_latency_s": 0.015, "loop_jitter_s": 0.01, "loop_loss_prob": 0.1}
    coulomb = compare_vector_with_singles({**link, "effects": ["coulomb_friction"]}, info_keys=keys)
    nominal = compare_vector_with_singles(link, info_keys=keys)
    with_effect, without = coulomb["seen"], nominal["seen"]
    assert np.sum(with_effect["friction_loss_j"]) > 2.0 * np.sum(without["friction_loss_j"])
    assert np.max(np.abs(with_effect["true_position_m"] - without["true_position_m"])) > 1e-3


def test_vector_env_info_of_a_terminal_step_is_not_mutated_later() -> None:
    venv = gym.make_vec(ENV_ID, num_envs=2, max_episode_steps=60, params=SHORT_TRAVEL)
    venv.reset(seed=0)
    stored = []
    for _ in range(40):
        _, _, term, _, info = venv.step(np.array([[1.0], [0.0]], dtype=np.float32))
        stored.append((bool(term[0]), info["true_position_m"], info["true_position_m"].copy()))
    assert any(t for t, _, _ in stored)
    for _, live, snapshot in stored:
        np.testing.assert_array_equal(live, snapshot)


def test_vector_env_seed_list_and_shapes() -> None:
    venv = gym.make_vec(ENV_ID, num_envs=4, max_episode_steps=60)
    obs, info = venv.reset(seed=[10, 11, 12, 13])
    assert obs.shape == (4, 8) and obs.dtype == np.float32
    obs2, _ = venv.reset(seed=10)
    np.testing.assert_array_equal(obs, obs2)
    obs, r, te, tr, info = venv.step(np.zeros((4, 1), dtype=np.float32))
    assert r.shape == te.shape == tr.shape == (4,)
    for k in INFO_KEYS:
        assert np.shape(info[k]) == (4,)


# --------------------------------------------------------------------- info
def test_single_env_info_keys_and_reward() -> None:
    env = gym.make(ENV_ID)
    _, info0 = env.reset(seed=0)
    assert info0["true_position_m"] == 0.0
    _, r, _, _, info = env.step(np.array([0.8], dtype=np.float32))
    for k in INFO_KEYS:
        assert k in info
        assert isinstance(info[k], float)
        assert math.isfinite(info[k])
    assert info["true_error_m"] == pytest.approx(
        info["surgeon_position_m"] - info["true_position_m"], abs=1e-15
    )
    # r = -(e / 10 mm)^2 - 0.01 max(P, 0) / 100 W
    expected = -((info["true_error_m"] / 0.01) ** 2) - 0.01 * max(info["power_w"], 0.0) / 100.0
    assert r == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("kw", "err_key", "scale", "penalty", "p_scale"),
    [
        (
            {"reward_target": "received", "command_latency_s": 0.1},
            "received_error_m",
            0.01,
            0.01,
            100,
        ),
        (
            {"error_scale_m": 0.002, "power_penalty": 0.5, "power_scale_w": 10.0},
            "true_error_m",
            0.002,
            0.5,
            10.0,
        ),
    ],
)
def test_reward_formula_options(
    kw: dict[str, Any], err_key: str, scale: float, penalty: float, p_scale: float
) -> None:
    env = gym.make(ENV_ID, reference="sine", **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        _, r, _, _, info = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        expected = -((info[err_key] / scale) ** 2) - penalty * max(info["power_w"], 0.0) / p_scale
        assert r == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_arm_info_keys_are_arrays_of_three() -> None:
    env = gym.make(ARM_ID)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5, -0.5, 0.7, 0.2], dtype=np.float32))
    for k in INFO_KEYS:
        assert np.shape(info[k]) == (3,), k
        assert np.all(np.isfinite(info[k]))
    assert info["arm_power_w"] == pytest.approx(float(np.sum(info["power_w"])), rel=1e-12)


def test_arm_axes_are_the_single_axis_plants() -> None:
    """With deterministic sensing, axis i of the arm is ``LeadScrew-v0(axis=i)``."""
    kw = {"reference": "step", "ir_camera": "ideal", "encoder": "quadrature"}
    arm = gym.make(ARM_ID, **kw)
    arm.reset(seed=0)
    singles = [gym.make(ENV_ID, axis=ax, **kw) for ax in "xyz"]
    for s in singles:
        s.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(100):
        a = rng.uniform(-1, 1, 4)
        obs, _, _, _, info = arm.step(a)
        for i, s in enumerate(singles):
            o1, _, _, _, i1 = s.step(a[i : i + 1])
            assert info["true_position_m"][i] == pytest.approx(i1["true_position_m"], abs=EXACT_M)
            np.testing.assert_array_equal(obs[8 * i : 8 * i + 3], o1[:3])


def test_arm_theta_stepper_counts_whole_steps() -> None:
    """125 steps/s at dt = 10 ms is 1.25 steps per period: 40 periods give 50 steps
    of 1.5 deg = 75 deg; then -0.3 for 40 periods gives -15 steps."""
    env = gym.make(ARM_ID, reference="step", ir_camera="ideal")
    env.reset(seed=0)
    for _ in range(40):
        obs, _, _, _, info = env.step(np.array([0, 0, 0, 1.0]))
    assert math.degrees(info["theta_rad"]) == pytest.approx(75.0, abs=1e-9)
    assert obs[24] == pytest.approx(75.0, abs=1e-4)  # theta "encoder": commanded steps
    for _ in range(40):
        _, _, _, _, info = env.step(np.array([0, 0, 0, -0.3]))
    assert math.degrees(info["theta_rad"]) == pytest.approx(52.5, abs=1e-9)
    for _ in range(100):  # clipped at the +90 deg travel
        _, _, _, _, info = env.step(np.array([0, 0, 0, 1.0]))
    assert math.degrees(info["theta_rad"]) == pytest.approx(90.0, abs=1e-9)


def test_arm_missed_steps_are_not_seen_by_the_open_loop_count() -> None:
    env = gym.make(ARM_ID, reference="step", ir_camera="ideal", missed_step_prob=0.2)
    env.reset(seed=1)
    for _ in range(40):  # 50 commanded steps
        _, _, _, _, info = env.step(np.array([0, 0, 0, 1.0]))
    commanded = info["theta_commanded_rad"]
    assert math.degrees(commanded) == pytest.approx(75.0, abs=1e-9)
    missed = round(math.degrees(commanded - info["theta_rad"]) / 1.5)
    assert math.degrees(commanded - info["theta_rad"]) == pytest.approx(1.5 * missed, abs=1e-9)
    assert missed in range(1, 26)  # Binomial(50, 0.2): mean 10, sd 2.8


# ----------------------------------------------------------------- rendering
@pytest.mark.parametrize(
    ("env_id", "n_bands", "act"), [(ENV_ID, 1, [1.0]), (ARM_ID, 4, [1, 1, 1, 1])]
)
def test_rgb_array_frames(env_id: str, n_bands: int, act: list[float]) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray)
    assert f0.dtype == np.uint8
    assert f0.ndim == 3 and f0.shape[2] == 3
    assert f0.shape[0] == 72 * n_bands and f0.shape[1] == 480
    for _ in range(30):
        env.step(np.array(act, dtype=np.float32))
    f1 = env.render()
    assert f1.shape == f0.shape
    assert np.count_nonzero(np.any(f1 != f0, axis=2)) > 50  # the carriage moved
    env.close()


def test_rgb_array_frame_is_static_when_nothing_moves() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", reference="step", ir_camera="ideal")
    env.reset(seed=0)
    f0 = env.render()
    env.step(np.array([0.0], dtype=np.float32))  # 0 V, step at 0.1 s: nothing changes
    np.testing.assert_array_equal(env.render(), f0)


def test_human_render_mode_with_dummy_video_driver() -> None:
    pytest.importorskip("pygame")
    env = gym.make(ENV_ID, render_mode="human")
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.array([0.5], dtype=np.float32))
    assert env.unwrapped._window is not None
    env.close()
    assert env.unwrapped._window is None


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is None, reason="moviepy not installed")
def test_record_video(tmp_path: Path) -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", max_episode_steps=30)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, te, tr, _ = env.step(np.array([1.0], dtype=np.float32))
        done = te or tr
    env.close()
    assert list((tmp_path / "videos").glob("*.mp4"))


# ------------------------------------------------------- the observation layout, once
@pytest.mark.parametrize("ref_history", [0, 3])
def test_every_env_builds_its_observation_from_the_one_layout(ref_history: int) -> None:
    """The single, batched and 4-DOF envs put each entry where
    :mod:`telesurg_env.observation` says, and their bounds are the layout's."""
    from telesurg_env.envs.vector import LeadScrewVectorEnv
    from telesurg_env.observation import (
        ENCODER,
        ERROR,
        M_PER_MM,
        REFERENCE,
        ObservationLayout,
    )

    lay = ObservationLayout(ref_history)
    assert lay.size == 4 + ref_history
    single = make_env(reference="sine", ref_history=ref_history)
    vec = LeadScrewVectorEnv(2, reference="sine", ref_history=ref_history)
    arm = gym.make(ARM_ID, ref_history=ref_history)
    low, high = lay.bounds()
    np.testing.assert_array_equal(single.observation_space.high, high)
    np.testing.assert_array_equal(vec.single_observation_space.low, low)
    np.testing.assert_array_equal(arm.observation_space.high, np.tile(high, 4))
    single.reset(seed=1)
    vec.reset(seed=1)
    arm.reset(seed=1)
    received, vreceived = [], []
    for k in range(6):
        a = np.array([0.3 * (-1) ** k], dtype=np.float32)
        obs, *_, info = single.step(a)
        vobs, *_ = vec.step(np.repeat(a[None], 2, axis=0))
        aobs, *_ = arm.step(np.array([0.1, 0.1, 0.1, 0.0], dtype=np.float32))
        received.append(obs[REFERENCE])
        vreceived.append(vobs[0, REFERENCE])
        assert obs[REFERENCE] * M_PER_MM == pytest.approx(info["received_reference_m"], abs=1e-6)
        for o in (obs, vobs[0], aobs[: lay.size], aobs[lay.index(0, axis=2) :][: lay.size]):
            assert o[ERROR] == pytest.approx(o[REFERENCE] - o[ENCODER], abs=1e-4)
        assert obs[lay.previous_action] == pytest.approx(a[0])
        assert aobs[lay.index(lay.previous_action, axis=1)] == pytest.approx(0.1)
        past = received[-2::-1][:ref_history]
        if len(past) == ref_history:
            np.testing.assert_array_equal(obs[lay.history], past)
            np.testing.assert_array_equal(vobs[0, lay.history], vreceived[-2::-1][:ref_history])
        assert vobs[0, lay.previous_action] == pytest.approx(a[0])


def test_controllers_read_the_layouts_indices() -> None:
    from baselines.pi import ERROR_INDEX
    from telesurg_env.observation import ERROR, ObservationLayout

    assert ERROR_INDEX == ERROR
    assert ObservationLayout.from_size(8) == ObservationLayout(4)
    with pytest.raises(ValueError, match="ref_history"):
        ObservationLayout(-1)


def test_vector_env_info_has_the_keys_and_masks_of_gymnasiums_sync_vector_env() -> None:
    """Gymnasium's own ``SyncVectorEnv`` over the single env is the reference for the
    ``info`` layout: the same keys, each with its boolean ``_key`` mask, at reset, on
    a step, and on the step where a copy autoresets."""
    kwargs = {"num_envs": 2, "max_episode_steps": 3}
    ours = gym.make_vec(ENV_ID, **kwargs)
    sync = gym.make_vec(ENV_ID, vectorization_mode="sync", **kwargs)
    assert type(sync).__name__ == "SyncVectorEnv" and type(ours).__name__ != "SyncVectorEnv"
    pairs = [(ours.reset(seed=0)[1], sync.reset(seed=0)[1])]
    for _ in range(4):  # 3 steps, then the autoreset step
        a = np.full((2, 1), 0.5, dtype=np.float32)
        pairs.append((ours.step(a)[4], sync.step(a)[4]))
    for mine, theirs in pairs:
        assert set(mine) == set(theirs)
        for key in theirs:
            if key.startswith("_"):
                assert mine[key].dtype == np.bool_
                np.testing.assert_array_equal(mine[key], theirs[key])


@pytest.mark.parametrize(
    ("kwargs", "biased"),
    [
        ({}, False),
        ({"actuation_latency_s": 0.013, "sensor_latency_s": 0.02}, False),
        ({"loop_jitter_s": 0.004, "loop_loss_prob": 0.05}, False),
        ({"params": SHORT_TRAVEL}, True),
        ({"params": SHORT_TRAVEL, "autoreset_mode": "SameStep"}, True),
    ],
    ids=[
        "fixed_links_ring_kernel",
        "fixed_links_with_latencies",
        "random_links_table_kernel",
        "end_stops_next_step",
        "end_stops_same_step",
    ],
)
def test_batched_env_steps_the_same_on_one_thread_or_two(
    kwargs: dict[str, Any], biased: bool
) -> None:
    """The compiled step, the bookkeeping pass and the reset wave split the copies over
    threads (``num_threads``): the copies are independent, so the rollout is the same
    to the bit, every ``info`` entry and autoresets included (a whole wave, and copies
    that end at their own times at the end stops, restarted in parts that are not one
    slice), and numba's own thread setting is left as it was."""
    import numba

    from telesurg_env.envs.vector import LeadScrewVectorEnv

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here (NUMBA_NUM_THREADS=1): nothing to compare")
    before = numba.get_num_threads()
    runs, ended = [], []
    for threads in (1, 2):
        venv = LeadScrewVectorEnv(7, max_episode_steps=40, num_threads=threads, **kwargs)
        obs, _ = venv.reset(seed=9)
        rng = np.random.default_rng(2)
        seen, positions, terminated_steps = [obs], [], 0
        for t in range(90):
            action = (
                biased_actions(t, rng, 7)
                if biased
                else rng.uniform(-1, 1, (7, 1)).astype(np.float32)
            )
            obs, reward, terminated, truncated, info = venv.step(action)
            seen += [obs, reward, terminated, truncated, *(info[k] for k in STEP_INFO_KEYS)]
            positions.append(info["true_position_m"])
            terminated_steps += int(0 < terminated.sum() < 7)
        runs.append(seen)
        ended.append(terminated_steps)
        assert numba.get_num_threads() == before
    for mine, theirs in zip(*runs, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    assert np.ptp(np.concatenate(positions)) > 1e-3  # the copies moved
    if biased:
        assert ended[0] >= 3  # some copies, not all, ended in several steps
    with pytest.raises(ValueError, match="num_threads must be an int in"):
        LeadScrewVectorEnv(2, num_threads=0)


FUSED_LINKS = {
    "latencies": {"actuation_latency_s": 0.015, "sensor_latency_s": 0.02},
    # No sensor lag: the report reads the ring row the period has just written.
    "no_sensor_lag_effects": {
        "actuation_latency_s": 0.0105,
        "effects": ["coulomb_friction", {"name": "current_limit", "limit_a": 12}],
    },
}


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
@pytest.mark.parametrize("links", list(FUSED_LINKS))
def test_fused_step_is_the_step_in_its_parts(threads: int, mode: str, links: str) -> None:
    """With fixed links a step is one compiled call (the actions, every copy's period,
    its report); restarting steps and drawn links take the step in its parts. Both
    give the same rollout to the bit, through end stops, truncations and autoresets,
    and a bad action changes nothing on either."""
    import numba

    from telesurg_env.envs.vector import LeadScrewVectorEnv

    if threads > numba.config.NUMBA_NUM_THREADS:
        pytest.skip("numba has one thread here (NUMBA_NUM_THREADS=1)")
    runs = []
    for fused in (True, False):
        venv = LeadScrewVectorEnv(
            5,
            max_episode_steps=25,
            num_threads=threads,
            autoreset_mode=mode,
            params=SHORT_TRAVEL,
            **FUSED_LINKS[links],
        )
        assert venv._fused
        venv._fused = fused
        obs, _ = venv.reset(seed=4)
        rng = np.random.default_rng(3)
        seen, ended, cut = [obs], 0, 0
        for t in range(90):
            action = biased_actions(t, rng, 5) if t % 40 < 25 else rng.uniform(-1, 1, (5, 1))
            obs, reward, terminated, truncated, info = venv.step(action)
            seen += [obs, reward, terminated, truncated, *(info[k] for k in STEP_INFO_KEYS)]
            ended += int(terminated.any())
            cut += int(truncated.any())
            if t in (20, 41):
                state = [
                    venv.sim.x.copy(),
                    venv.sim.v.copy(),
                    venv.sim.k.copy(),
                    venv.sim._cmd_ring.copy(),
                    venv.sim._enc_ring.copy(),
                    venv._k.copy(),
                    venv._last_action.copy(),
                    venv._autoreset.copy(),
                ]
                g = venv.sim._g
                with pytest.raises(ValueError, match="finite"):
                    venv.step(np.full((5, 1), np.nan))
                after = [
                    venv.sim.x,
                    venv.sim.v,
                    venv.sim.k,
                    venv.sim._cmd_ring,
                    venv.sim._enc_ring,
                    venv._k,
                    venv._last_action,
                    venv._autoreset,
                ]
                for before, now in zip(state, after, strict=True):
                    np.testing.assert_array_equal(now, before)
                assert venv.sim._g == g
        assert ended >= 2 and cut >= 2  # through end stops and truncations
        runs.append(seen)
    for mine, theirs in zip(*runs, strict=True):
        np.testing.assert_array_equal(mine, theirs)


# ------------------------------------------------- video timing and the legend
@pytest.mark.parametrize(("dt", "fps"), [(0.01, 100.0), (0.013, 1 / 0.013)])
def test_batched_env_has_the_frame_rate_and_refuses_a_render_mode(dt: float, fps: float) -> None:
    """The batched env does not render: its metadata still has the single env's
    frame rate (1 / dt), and a render mode asked for is an error, not ignored."""
    envs = gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=2, dt=dt)
    assert envs.metadata["render_fps"] == pytest.approx(fps)
    assert envs.metadata["render_modes"] == []
    with pytest.raises(ValueError, match="render_mode must be None"):
        gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=2, render_mode="rgb_array")


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize(("dt", "fps"), [(0.01, 100.0), (0.001, 1000.0)])
def test_render_fps_is_one_frame_per_period(env_id: str, dt: float, fps: float) -> None:
    """2 s of simulation make 2 s of video: render_fps = 1 / dt, per instance."""
    env = gym.make(env_id, render_mode="rgb_array", dt=dt)
    assert env.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    assert env.unwrapped.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    other = gym.make(env_id, dt=0.002)
    assert other.metadata["render_fps"] == pytest.approx(500.0)
    assert env.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)  # not shared
    assert env.metadata["render_modes"] == ["human", "rgb_array"]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_frames_carry_a_legend_and_axis_names(env_id: str) -> None:
    from telesurg_env.rendering import BAND_HEIGHT_PX, LEGEND, draw_text

    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    strip = frame[BAND_HEIGHT_PX - 8 : BAND_HEIGHT_PX - 1]  # under the first band's markers
    for label, color in LEGEND:
        n = np.count_nonzero(np.all(strip == np.array(color, dtype=np.uint8), axis=2))
        assert n >= 20 + 2 * len(label), label  # its swatch and its letters
    corner = frame[:10, -40:]  # the axis's name
    assert np.count_nonzero(np.all(corner == 0, axis=2)) >= 5
    with pytest.raises(ValueError, match="glyph"):
        draw_text(np.zeros((8, 40, 3), dtype=np.uint8), "x?", 0, 0)
