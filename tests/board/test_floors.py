"""The floors of the tracking task: hold, prediction and oracle."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.registry import make_controller
from baselines.ridge import load_predictor
from telesurg.evaluate import rollout
from telesurg.floors import floor_hold, floor_oracle, floor_prediction, floor_rows
from telesurg.metrics import tracking_metrics
from telesurg_env.params import paper_axis

EVAL = range(20_000, 20_005)


@pytest.mark.parametrize("latency_ms", [100, 250, 500])
def test_hold_floor_on_a_ramp_is_speed_times_latency(latency_ms: int) -> None:
    """Ideal sensing, no noise: the newest sample is the ramp ``L`` ago, so the error
    is ``v t`` until the first sample arrives and ``v L`` after it."""
    v, dt, duration = 0.05, 0.01, 2.5
    ramp = {"kind": "ramp", "slope_m_s": v, "start_s": 0.0, "max_m": 0.5}
    f = floor_hold(
        [20_000], duration_s=duration, reference=ramp, latency_ms=latency_ms, ir_camera="ideal"
    )
    t = np.arange(1, int(round(duration / dt)) + 1) * dt
    err_mm = v * np.minimum(t, latency_ms / 1e3) * 1e3
    assert f.rms_mm[0] == pytest.approx(np.sqrt(np.mean(err_mm**2)), rel=1e-9)
    long = floor_hold([1], duration_s=9.0, reference=ramp, latency_ms=latency_ms, ir_camera="ideal")
    assert long.mean_mm == pytest.approx(v * latency_ms, rel=0.05)  # -> v L (mm)
    assert f.name == "floor:hold" and f.ci95_mm == 0.0


def test_prediction_floor_is_below_the_hold_floor_on_the_surgeon() -> None:
    hold = floor_hold(EVAL, latency_ms=250)
    pred = floor_prediction(EVAL, latency_ms=250)
    assert pred.mean_mm < 0.7 * hold.mean_mm
    assert all(p < h for p, h in zip(pred.rms_mm, hold.rms_mm, strict=True))
    assert pred.ci95_mm > 0 and "surgeon at 250 ms" in pred.detail


def test_prediction_floor_refuses_the_fit_seeds() -> None:
    fit_seed = min(load_predictor(250).fitted_seeds)
    with pytest.raises(ValueError, match="fit seeds"):
        floor_prediction([fit_seed, 20_000], latency_ms=250)
    with pytest.raises(ValueError, match="latency_ms"):
        floor_prediction(EVAL, latency_ms=-1)
    with pytest.raises(ValueError, match="no ridge predictor fitted"):
        floor_prediction(EVAL, latency_ms=300)


def test_oracle_is_the_best_candidate_with_the_true_motion_and_no_latency() -> None:
    seeds, duration = (20_000, 20_001), 3.0
    names = ("pi_ff_brake", "paper_pi")
    oracle = floor_oracle(seeds, duration_s=duration, controllers=names, latency_ms=500)
    own = {}
    for name in names:
        rms = []
        for s in seeds:
            ctrl = make_controller(name, paper_axis("z"), dt=0.01)
            tr = rollout(
                ctrl,
                seed=s,
                duration_s=duration,
                axis="z",
                encoder="single_channel",
                reference="surgeon",
                ir_camera="ideal",
            )
            rms.append(tracking_metrics(tr["surgeon_position_m"], tr["true_position_m"]).rms_m)
        own[name] = np.mean(rms) * 1e3
    best = min(own, key=own.__getitem__)
    assert oracle.mean_mm == pytest.approx(own[best], rel=1e-12)
    assert oracle.detail.startswith(best) and not oracle.terminated


def test_floor_rows_name_the_three_floors() -> None:
    rows = floor_rows([20_000], duration_s=2.0, latency_ms=100, reference="surgeon")
    assert [r["controller"] for r in rows] == ["floor:oracle", "floor:prediction", "floor:hold"]
    assert all(r["latency_ms"] == 100 and r["reference"] == "surgeon" for r in rows)
    oracle, pred, hold = (r["tracking_rms_mm_mean"] for r in rows)
    assert pred < hold and oracle > 0
