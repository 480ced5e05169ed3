"""Property tests: long random action sequences under random links, effects, dt and
seeds keep the state finite and inside the travel, and the energy books close."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from helpers import energy_residual, make_env
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from telesurg_env.channels import newest_arrived, piecewise_schedule
from telesurg_env.params import paper_axis

EFFECT_CHOICES: list[Any] = [
    "coulomb_friction",
    "coasting_driver",
    "stribeck_friction",
    "asymmetric_friction",
    "position_dependent_friction",
    {"name": "current_limit", "limit_a": 10.0},
    {"name": "transport_delay", "delay_s": 0.02},
    "encoder_direction_error",
]

N_STEPS = 200

configs = st.fixed_dictionaries(
    {
        "axis": st.sampled_from(["x", "y", "z"]),
        "dt": st.sampled_from([0.001, 0.01]),
        "command_latency_s": st.sampled_from([0.0, 0.05, 0.25]),
        "command_jitter_s": st.sampled_from([0.0, 0.02]),
        "command_loss_prob": st.sampled_from([0.0, 0.2]),
        "actuation_latency_s": st.sampled_from([0.0, 0.0025, 0.013, 0.05]),
        "sensor_latency_s": st.sampled_from([0.0, 0.01]),
        "loop_jitter_s": st.sampled_from([0.0, 0.004]),
        "loop_loss_prob": st.sampled_from([0.0, 0.1]),
        "encoder": st.sampled_from(["quadrature", "single_channel"]),
        "ir_camera": st.sampled_from(["ideal", "paper"]),
        "reference": st.sampled_from(["surgeon", "sine", "step"]),
        "effects": st.lists(
            st.sampled_from(range(len(EFFECT_CHOICES))), max_size=3, unique=True
        ).map(lambda idx: [EFFECT_CHOICES[i] for i in idx]),
    }
)


def all_finite(values: Any) -> bool:
    return bool(np.all(np.isfinite(np.asarray(values, dtype=float))))


@settings(
    max_examples=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(
    cfg=configs,
    seed=st.integers(0, 2**16),
    actions=st.lists(
        st.floats(-1.5, 1.5, allow_nan=False, allow_infinity=False),
        min_size=N_STEPS,
        max_size=N_STEPS,
    ),
    bias=st.sampled_from([0.0, 0.0, 0.9, -0.9]),  # a bias drives some runs into a stop
)
def test_random_rollouts_are_finite_bounded_and_conserve_energy(
    cfg: dict[str, Any], seed: int, actions: list[float], bias: float
) -> None:
    p = paper_axis(cfg["axis"])
    env = make_env(**cfg)
    obs, _ = env.reset(seed=seed)
    assert all_finite(obs)
    infos = []
    terminated = False
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a + bias], dtype=np.float32))
        assert not trunc
        assert all_finite(obs) and math.isfinite(r)
        assert all(all_finite(v) for v in info.values())
        x = info["true_position_m"]
        assert p.travel_min_m <= x <= p.travel_max_m
        assert abs(info["true_velocity_m_s"]) <= 1.01 * (p.supply_v + p.gravity_v) / p.k1_v_s_m
        if term:
            # The carriage met a stop inside this period (it stops dead there; a later
            # piece of the same period may drive it back off): it is within one
            # period's travel of the stop, and at it if it ended there.
            dt = env.unwrapped.dt
            reach = 1.01 * (p.supply_v + p.gravity_v) / p.k1_v_s_m * dt
            gap = min(x - p.travel_min_m, p.travel_max_m - x)
            assert gap <= reach
            if gap == 0.0:
                assert info["true_velocity_m_s"] == 0.0 or x * info["true_velocity_m_s"] < 0
            terminated = True
            break
        infos.append(info)
    event(f"terminated={terminated}")
    event(f"effects={len(cfg['effects'])}")
    resid, scale = energy_residual(p, infos)
    # Exact closed forms per (sub)step: only round-off accumulates over the 200 steps.
    assert abs(resid) <= 1e-8 * scale, (resid, scale, terminated)


@settings(max_examples=50, deadline=None)
@given(
    dt=st.sampled_from([0.001, 0.01, 0.02]),
    latency_periods=st.floats(0.0, 5.0),
    jitter_periods=st.floats(0.0, 3.0),
    loss=st.floats(0.0, 0.6),
    seed=st.integers(0, 2**16),
)
def test_piecewise_schedule_properties(
    dt: float, latency_periods: float, jitter_periods: float, loss: float, seed: int
) -> None:
    n = 60
    rng = np.random.default_rng(seed)
    sends = np.arange(n) * dt
    arrivals = sends + latency_periods * dt + rng.uniform(0, jitter_periods * dt, n)
    arrivals = np.where(rng.random(n) < loss, np.inf, arrivals)
    durations, sources = piecewise_schedule(arrivals, dt, n)
    # Each period is split into pieces that exactly tile it.
    np.testing.assert_allclose(durations.sum(axis=1), dt, rtol=0, atol=1e-12 * dt + 1e-15)
    assert np.all(durations >= 0)
    prev = -1
    for k in range(n):
        t = k * dt
        for d, s in zip(durations[k], sources[k], strict=True):
            if d <= 0:
                continue
            # The piece holds the newest packet arrived at its middle: never a packet
            # from the future, never older than the one held before.
            assert s == newest_arrived(arrivals, np.array([t + 0.5 * d]), 0.0)[0]
            assert s <= k
            assert s >= prev
            prev = s
            t += d
