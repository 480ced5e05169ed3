"""The ridge (Wiener) predictor of the surgeon across the latency, its committed fits,
and the controllers it feeds."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import telesurg_env  # noqa: F401
from baselines.registry import CONTROLLERS, make_controller
from baselines.ridge import (
    TRAINING_SEED_LIMIT,
    RidgePredictiveController,
    RidgePredictor,
    fit_ridge,
    geometric_lags,
    load_predictor,
    main,
    predictor_path,
    received_traces,
)
from telesurg_env.command import episode_command_trace
from telesurg_env.config import AxisConfig
from telesurg_env.params import paper_axis

ENV_ID = "TeleSurg/LeadScrew-v0"
LATENCIES_MS = (0, 100, 250, 500)


def test_offline_traces_are_the_envs_own() -> None:
    """received_traces draws exactly what reset(seed) gives the controller (obs entry
    1) and what the env scores against (the surgeon's true position)."""
    kw: dict[str, Any] = {"command_latency_s": 0.25, "command_jitter_s": 0.01}
    rec, true, dt = received_traces([7], 3.0, **kw)
    env = gym.make(ENV_ID, **kw)
    obs, _ = env.reset(seed=7)
    seen, surgeon = [float(obs[1])], []
    for _ in range(300):
        obs, *_, info = env.step(np.zeros(1))
        seen.append(float(obs[1]))
        surgeon.append(info["surgeon_position_m"] * 1e3)
    assert dt == 0.01
    np.testing.assert_array_equal(rec[0], seen)
    np.testing.assert_allclose(true[0][1:], surgeon, rtol=0, atol=1e-12)
    tr = episode_command_trace(AxisConfig(**kw), 7, 300)
    np.testing.assert_array_equal(tr.surgeon_m * 1e3, true[0])


def test_geometric_lags_are_dense_recently_and_reach_the_window() -> None:
    lags = geometric_lags(6.0, 50, 0.01)
    assert lags[0] == 1 and lags[-1] == 600 and len(lags) <= 50
    assert np.all(np.diff(lags) >= 1) and np.diff(lags)[-1] > 10 * np.diff(lags)[0]
    with pytest.raises(ValueError, match="window_s"):
        geometric_lags(0.01, 10, 0.01)


def test_ridge_recovers_a_known_linear_filter() -> None:
    """Targets made by a known filter of the features are fitted back exactly."""
    g = np.random.default_rng(0)
    lags = (1, 2, 5, 9)
    w = np.array([0.5, -1.0, 0.25, 2.0])
    rec = [np.cumsum(g.normal(size=400)) for _ in range(5)]
    pred = RidgePredictor(lags)
    true = [r + pred.features(r) @ w for r in rec]
    pred.fit(rec, true)
    assert pred.coef_ is not None
    np.testing.assert_allclose(pred.coef_, w, atol=1e-9)
    assert pred.score(rec, true) < 1e-9
    # A penalty shrinks the taps.
    shrunk = RidgePredictor(lags, alpha=1e3).fit(rec, true)
    assert np.linalg.norm(shrunk.coef_) < 0.5 * np.linalg.norm(w)


def test_predictor_errors() -> None:
    with pytest.raises(RuntimeError, match="not fitted"):
        RidgePredictor((1, 2)).predict(np.zeros(5))
    with pytest.raises(ValueError, match="lags"):
        RidgePredictor((0, 1))
    with pytest.raises(ValueError, match="alpha"):
        RidgePredictor((1,), alpha=-1.0)
    with pytest.raises(ValueError, match="train_seeds"):
        fit_ridge(latency_ms=100, train_seeds=[20_000], validation_seeds=[1])
    with pytest.raises(ValueError, match="disjoint"):
        fit_ridge(latency_ms=100, train_seeds=[1, 2], validation_seeds=[2])
    with pytest.raises(ValueError, match="latency_ms"):
        fit_ridge(latency_ms=-5)
    with pytest.raises(ValueError, match=r"no ridge predictor fitted.*--latency-ms 300"):
        load_predictor(300)


class Recorder:
    """An inner controller that remembers what it was shown and outputs 0 V."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        self.seen.append(np.array(observation, dtype=np.float64))
        return np.zeros(1, dtype=np.float32), state


def test_the_controller_predicts_online_what_the_predictor_predicts_offline() -> None:
    pred = load_predictor(250)
    kw: dict[str, Any] = {"command_latency_s": 0.25, "ref_history": 3}
    rec, _, _ = received_traces([21_000, 21_001], 8.0, **kw)
    inner = Recorder()
    ctrl = RidgePredictiveController(inner, pred, dt=0.01)
    env = gym.make(ENV_ID, **kw)
    for i, seed in enumerate((21_000, 21_001)):
        obs, _ = env.reset(seed=seed)
        start = np.array([True])
        inner.seen.clear()
        for _ in range(800):
            a, _ = ctrl.predict(obs, episode_start=start)
            start = np.array([False])
            obs, *_ = env.step(a)
        shown = np.array(inner.seen)
        expected = pred.predict(rec[i])[:800]
        np.testing.assert_allclose(shown[:, 1], expected, rtol=0, atol=1e-4)  # float32 obs
        np.testing.assert_allclose(shown[:, 2] - shown[:, 1], -shown[:, 0], atol=1e-4)


@pytest.mark.parametrize("reference", ["surgeon", "surgeon_sines"])
@pytest.mark.parametrize("latency_ms", LATENCIES_MS)
def test_committed_predictors_say_what_they_were_fitted_on(reference: str, latency_ms: int) -> None:
    path = predictor_path(reference, latency_ms)
    assert path.parent.name == "data" and path.parent.parent.name == "baselines"
    pred = load_predictor(latency_ms, reference)
    fit = pred.fit_
    assert fit is not None and fit.reference == reference and fit.latency_ms == latency_ms
    assert fit.dt == 0.01 and fit.env_kwargs["axis"] == "z" and fit.env_kwargs["ir_noise"]
    assert max(pred.fitted_seeds) < TRAINING_SEED_LIMIT
    assert not set(fit.train_seeds) & set(fit.validation_seeds)
    assert 1.5 <= pred.max_lag * fit.dt <= 6.0 and 30 <= len(pred.lags) <= 60
    # On evaluation seeds it predicts far better than holding the newest sample.
    if latency_ms:
        rec, true, _ = received_traces(
            range(20_000, 20_005),
            10.0,
            reference=reference,
            command_latency_s=latency_ms / 1e3,
            **fit.env_kwargs,
        )
        hold = np.sqrt(
            np.mean(np.concatenate([x - r for r, x in zip(rec, true, strict=True)]) ** 2)
        )
        assert pred.score(rec, true) < 0.75 * hold


def test_cli_refits_into_a_folder_and_validates_its_arguments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "--latency-ms" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--fit", "--train-seeds", "0:20000"])
    assert "--train-seeds" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--fit", "--latency-ms", "-1", "--out", str(tmp_path)])
    assert "--latency-ms must be in" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written on bad input
    args = ["--fit", "--latency-ms", "100", "--train-seeds", "0:6", "--validation-seeds", "6:8"]
    # An output that cannot be written fails before the fit (a file where the folder
    # should be), in one line naming --out.
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit):
        main([*args, "--out", str(blocker / "sub")])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m baselines.ridge: error: --out")
    blocker.unlink()
    assert main([*args, "--duration-s", "4", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "ridge_surgeon_L100.json").read_text())
    assert data["fit"]["train_seeds"] == list(range(6))
    assert data["fit"]["validation_seeds"] == [6, 7]
    assert data["fit"]["latency_ms"] == 100 and data["fit"]["reference"] == "surgeon"
    assert RidgePredictor.from_json(data).coef_ is not None


@pytest.mark.slow
@pytest.mark.parametrize("latency_ms", LATENCIES_MS)
def test_committed_predictors_are_reproduced_by_a_refit(latency_ms: int) -> None:
    stored = load_predictor(latency_ms)
    assert stored.fit_ is not None
    again = fit_ridge(
        latency_ms=latency_ms,
        train_seeds=stored.fit_.train_seeds,
        validation_seeds=stored.fit_.validation_seeds,
        duration_s=stored.fit_.duration_s,
    )
    assert again.lags == stored.lags
    np.testing.assert_allclose(again.coef_, stored.coef_, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("name", ["ridge_pi_ff_brake", "ridge_lqi_brake"])
def test_ridge_controllers_are_registered_and_need_a_fitted_latency(name: str) -> None:
    assert name in CONTROLLERS
    ctrl = make_controller(name, paper_axis("z"), dt=0.01, command_latency_s=0.25)
    assert isinstance(ctrl.inner, RidgePredictiveController)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="no ridge predictor fitted"):
        make_controller(name, paper_axis("z"), dt=0.01, command_latency_s=0.3)
    with pytest.raises(ValueError, match="dt must be"):
        RidgePredictiveController(Recorder(), load_predictor(100), dt=0.001)
