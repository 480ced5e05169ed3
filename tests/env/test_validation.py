"""Input validation: every bad argument raises ValueError/TypeError naming it, a
rejected action leaves the env untouched, out-of-range actions are clipped."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from helpers import ARM_ID, ENV_ID, make_env

BAD_ACTION_VALUES = [np.nan, np.inf, -np.inf]


def arm_env(**kw: Any) -> gym.Env:
    return gym.make(ARM_ID, reference="step", ir_camera="ideal", **kw)


# -------------------------------------------------------------------- actions
@pytest.mark.parametrize("bad", BAD_ACTION_VALUES)
def test_non_finite_action_single(bad: float) -> None:
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([bad]))


@pytest.mark.parametrize("bad", BAD_ACTION_VALUES)
def test_non_finite_action_arm(bad: float) -> None:
    env = arm_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([0.0, bad, 0.0, 0.0]))


@pytest.mark.parametrize("bad", BAD_ACTION_VALUES)
def test_non_finite_action_vector(bad: float) -> None:
    venv = gym.make_vec(ENV_ID, num_envs=3, max_episode_steps=60)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be finite"):
        venv.step(np.array([[0.0], [bad], [0.0]]))


@pytest.mark.parametrize(
    "bad",
    [np.array([0.1, 0.2]), np.array([]), np.array(0.5), 0.5, None, np.array([[0.5]])],
    ids=["two", "empty", "0d", "float", "None", "2d"],
)
def test_wrong_shape_action_single(bad: Any) -> None:
    env = make_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(1,\)"):
        env.step(bad)


def test_string_action_is_rejected() -> None:
    env = make_env()
    env.reset(seed=0)
    with pytest.raises((ValueError, TypeError), match="action"):
        env.unwrapped.step("5")


@pytest.mark.parametrize("shape", [(3,), (4, 1), (1, 4), (5,)])
def test_wrong_shape_action_arm(shape: tuple[int, ...]) -> None:
    env = arm_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(4,\)"):
        env.step(np.zeros(shape))


@pytest.mark.parametrize("shape", [(2, 1), (3, 2), (4,), (1, 3)])
def test_wrong_shape_action_vector(shape: tuple[int, ...]) -> None:
    venv = gym.make_vec(ENV_ID, num_envs=3, max_episode_steps=60)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 1\)"):
        venv.step(np.zeros(shape))


def test_step_before_reset() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        gym.make(ENV_ID).unwrapped.step(np.array([0.0]))
    with pytest.raises(RuntimeError, match="reset"):
        gym.make(ARM_ID).unwrapped.step(np.zeros(4))


# ------------------------------------------------ state unchanged after reject
NOISY: dict[str, Any] = {
    "command_latency_s": 0.05,
    "command_jitter_s": 0.02,
    "loop_jitter_s": 0.004,
    "loop_loss_prob": 0.1,
    "effects": ["coulomb_friction"],
}


def _as_arrays(out: tuple[Any, ...]) -> list[np.ndarray]:
    obs, r, te, tr, info = out
    return [np.asarray(obs), np.asarray([r, te, tr], dtype=float)] + [
        np.asarray(info[k], dtype=float) for k in sorted(info)
    ]


@pytest.mark.parametrize(
    "bad", [np.array([np.nan]), np.array([0.1, 0.2]), np.array([np.inf]), None]
)
def test_rejected_action_leaves_single_env_unchanged(bad: Any) -> None:
    a, b = gym.make(ENV_ID, **NOISY), gym.make(ENV_ID, **NOISY)
    a.reset(seed=4)
    b.reset(seed=4)
    for act in (0.9, -0.4, 0.7):
        a.step(np.array([act], dtype=np.float32))
        b.step(np.array([act], dtype=np.float32))
    with pytest.raises(ValueError):
        a.step(bad)
    for act in (0.6, -1.0, 0.3, 0.8):
        for x, y in zip(
            _as_arrays(a.step(np.array([act], dtype=np.float32))),
            _as_arrays(b.step(np.array([act], dtype=np.float32))),
            strict=True,
        ):
            np.testing.assert_array_equal(x, y)


def test_rejected_action_leaves_arm_unchanged() -> None:
    a, b = gym.make(ARM_ID, **NOISY), gym.make(ARM_ID, **NOISY)
    a.reset(seed=4)
    b.reset(seed=4)
    good = np.array([0.9, -0.8, 0.7, 0.5])
    a.step(good)
    b.step(good)
    for bad in (np.array([np.nan, 0, 0, 0]), np.zeros(3)):
        with pytest.raises(ValueError):
            a.step(bad)
    for _ in range(5):
        for x, y in zip(_as_arrays(a.step(good)), _as_arrays(b.step(good)), strict=True):
            np.testing.assert_array_equal(x, y)


def test_rejected_action_leaves_vector_env_unchanged() -> None:
    a = gym.make_vec(ENV_ID, num_envs=2, max_episode_steps=60, **NOISY)
    b = gym.make_vec(ENV_ID, num_envs=2, max_episode_steps=60, **NOISY)
    a.reset(seed=4)
    b.reset(seed=4)
    good = np.array([[0.9], [-0.7]], dtype=np.float32)
    a.step(good)
    b.step(good)
    for bad in (np.array([[np.nan], [0.0]]), np.zeros((3, 1))):
        with pytest.raises(ValueError):
            a.step(bad)
    for _ in range(5):
        oa, ra, _, _, ia = a.step(good)
        ob, rb, _, _, ib = b.step(good)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ia["true_position_m"], ib["true_position_m"])


# ------------------------------------------------------------------- clipping
@pytest.mark.parametrize(("wild", "clipped"), [(5.0, 1.0), (-7.0, -1.0), (1.0001, 1.0)])
def test_out_of_range_action_is_clipped_single(wild: float, clipped: float) -> None:
    a, b = make_env(), make_env()
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        ra = _as_arrays(a.unwrapped.step(np.array([wild])))
        rb = _as_arrays(b.unwrapped.step(np.array([clipped])))
        for x, y in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(x, y)
    assert ra[0][-1] == clipped  # the "previous action" entry holds the clipped value


def test_out_of_range_action_is_clipped_arm() -> None:
    a, b = arm_env(), arm_env()
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        ra = _as_arrays(a.unwrapped.step(np.array([5.0, -5.0, 2.0, 3.0])))
        rb = _as_arrays(b.unwrapped.step(np.array([1.0, -1.0, 1.0, 1.0])))
        for x, y in zip(ra, rb, strict=True):
            np.testing.assert_array_equal(x, y)


def test_out_of_range_action_is_clipped_vector() -> None:
    a = gym.make_vec(ENV_ID, num_envs=2, max_episode_steps=60)
    b = gym.make_vec(ENV_ID, num_envs=2, max_episode_steps=60)
    a.reset(seed=0)
    b.reset(seed=0)
    for _ in range(5):
        oa = a.step(np.array([[5.0], [-3.0]]))[0]
        ob = b.step(np.array([[1.0], [-1.0]]))[0]
        np.testing.assert_array_equal(oa, ob)


# ----------------------------------------------------------- constructor args
@pytest.mark.parametrize("env_id", [ENV_ID, ARM_ID])
@pytest.mark.parametrize(
    "name",
    [
        "command_latency_s",
        "actuation_latency_s",
        "sensor_latency_s",
        "command_jitter_s",
        "loop_jitter_s",
    ],
)
@pytest.mark.parametrize("value", [-0.01, 10.5, float("nan"), float("inf")])
def test_bad_latency_names_the_argument(env_id: str, name: str, value: float) -> None:
    with pytest.raises(ValueError, match=name):
        gym.make(env_id, **{name: value})


@pytest.mark.parametrize("name", ["command_latency_s", "loop_jitter_s"])
def test_non_numeric_latency_is_a_type_error(name: str) -> None:
    with pytest.raises(TypeError, match=name):
        gym.make(ENV_ID, **{name: "0.1"})
    with pytest.raises(TypeError, match=name):
        gym.make(ENV_ID, **{name: True})


def test_latency_of_exactly_ten_seconds_is_accepted() -> None:
    env = gym.make(ENV_ID, command_latency_s=10.0)
    env.reset(seed=0)


def test_combined_actuation_delay_above_ten_seconds_is_rejected_not_capped() -> None:
    """A 6 s actuation latency plus a 6 s transport delay (12 s) is refused, naming
    both; the cap is 10 s of combined dead time, and 10 s itself really holds the
    carriage for 10 s (no silent shortening)."""
    delay = {"name": "transport_delay", "delay_s": 6.0}
    with pytest.raises(ValueError, match=r"actuation latency \+ transport_delay must be <= 10 s"):
        make_env(dt=0.5, actuation_latency_s=6.0, effects=[delay])
    env = make_env(dt=0.5, actuation_latency_s=4.0, effects=[delay])  # exactly 10 s
    env.reset(seed=0)
    positions = [env.step(np.array([1.0]))[4]["true_position_m"] for _ in range(22)]
    assert positions[:20] == [0.0] * 20  # t = 0.5 .. 10 s: the command is still in flight
    assert positions[20] > 0.0  # t = 10.5 s: it has arrived


@pytest.mark.parametrize("value", [0, 0.0, -0.01, float("nan"), float("inf"), 1.5])
def test_bad_dt_names_the_argument(value: float) -> None:
    with pytest.raises(ValueError, match="dt"):
        gym.make(ENV_ID, dt=value)
    with pytest.raises(ValueError, match="dt"):
        gym.make(ARM_ID, dt=value)


def test_unknown_axis_names_the_argument() -> None:
    for bad in ("w", "X", "", "theta"):
        with pytest.raises(ValueError, match="axis"):
            gym.make(ENV_ID, axis=bad)


@pytest.mark.parametrize("env_id", [ENV_ID, ARM_ID])
def test_unknown_keyword_names_the_keyword(env_id: str) -> None:
    with pytest.raises(TypeError, match="latency_ms"):
        gym.make(env_id, latency_ms=5)


def test_unknown_keyword_vector_env() -> None:
    with pytest.raises(TypeError, match="latency_ms"):
        gym.make_vec(ENV_ID, num_envs=2, latency_ms=5)


def test_arm_rejects_single_axis_arguments() -> None:
    with pytest.raises(TypeError, match="axis"):
        gym.make(ARM_ID, axis="x")
    with pytest.raises(TypeError, match="params"):
        gym.make(ARM_ID, params=None)
    with pytest.raises(TypeError, match="arm"):
        gym.make(ARM_ID, arm="paper")
    with pytest.raises(ValueError, match="missed_step_prob"):
        gym.make(ARM_ID, missed_step_prob=1.5)


@pytest.mark.parametrize(
    ("spec", "exc", "word"),
    [
        (["nope"], ValueError, "nope"),
        ([{"name": "coulomb_friction", "bogus": 1}], TypeError, "bogus"),
        ([{"name": "coulomb_friction", "level_v": -1.0}], ValueError, "level_v"),
        ([{"name": "current_limit", "limit_a": 0.0}], ValueError, "limit_a"),
        ([{"level_v": 1.0}], TypeError, "name"),
        ("coulomb_friction", TypeError, "effects"),
        ([42], TypeError, "effects"),
    ],
)
def test_bad_effects(spec: Any, exc: type[Exception], word: str) -> None:
    with pytest.raises(exc, match=word):
        gym.make(ENV_ID, effects=spec)


@pytest.mark.parametrize(
    ("kw", "exc", "word"),
    [
        ({"encoder": "optical"}, ValueError, "encoder"),
        ({"reference": "square"}, ValueError, "reference"),
        ({"reference": {"kind": "step", "bogus": 1}}, TypeError, "bogus"),
        ({"ir_camera": "wii"}, ValueError, "ir_camera"),
        ({"ir_camera": {"bogus": 1}}, TypeError, "bogus"),
        ({"ir_camera": {"noise_px": -1.0}}, ValueError, "noise_px"),
        ({"command_loss_prob": 1.0}, ValueError, "command_loss_prob"),
        ({"loop_loss_prob": -0.1}, ValueError, "loop_loss_prob"),
        ({"reward_target": "carriage"}, ValueError, "reward_target"),
        ({"ref_history": -1}, ValueError, "ref_history"),
        ({"ref_history": 2.0}, TypeError, "ref_history"),
        ({"error_scale_m": 0.0}, ValueError, "error_scale_m"),
        ({"episode_s": 0.0}, ValueError, "episode_s"),
        ({"substep_s": 0.0}, ValueError, "substep_s"),
        ({"params": "z"}, TypeError, "params"),
        ({"render_mode": "ascii"}, ValueError, "render_mode"),
    ],
)
@pytest.mark.filterwarnings("ignore")  # gym.make warns about an unknown render_mode first
def test_bad_config_names_the_argument(kw: dict[str, Any], exc: type[Exception], word: str) -> None:
    with pytest.raises(exc, match=word):
        gym.make(ENV_ID, **kw)


# -------------------------------------------------------------- reset options
def test_bad_reset_options_single() -> None:
    env = make_env()
    with pytest.raises(TypeError, match="bogus"):
        env.reset(seed=0, options={"bogus": 1})
    with pytest.raises(TypeError, match="options"):
        env.reset(seed=0, options=["reference"])  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reference"):
        env.reset(seed=0, options={"reference": "square"})
    # A failed reset leaves a usable env.
    obs, _ = env.reset(seed=0, options={"reference": "sine"})
    assert env.observation_space.contains(obs)


def test_bad_reset_options_arm_and_vector() -> None:
    arm = gym.make(ARM_ID)
    with pytest.raises(ValueError, match="options"):
        arm.reset(seed=0, options={"reference": "sine"})
    venv = gym.make_vec(ENV_ID, num_envs=2)
    with pytest.raises(ValueError, match="options"):
        venv.reset(seed=0, options={"reference": "sine"})
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])


# --------------------------------------------------------- observation bounds
def test_observation_stays_in_the_observation_space_for_large_references() -> None:
    spec = {"kind": "step", "amplitude_m": 2.0, "start_s": 0.0}
    try:
        env = gym.make(ENV_ID, ir_camera="ideal", reference=spec).unwrapped
    except ValueError:
        return  # rejecting an unreachable reference would also be correct
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, *_ = env.step(np.array([0.0], dtype=np.float32))
    assert env.observation_space.contains(obs)
