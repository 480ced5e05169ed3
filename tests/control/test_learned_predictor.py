"""The learned (supervised) predictor of the surgeon, its committed fits, and
``mlp_lqi_brake``: the same LQI + brake path as ``ridge_lqi_brake``, only the
predictor differs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import telesurg_env  # noqa: F401
from baselines.learned_predictor import (
    MLPPredictor,
    fit_mlp,
    load_mlp_predictor,
    main,
    mlp_path,
)
from baselines.registry import CONTROLLERS, LEARNED_SUPERVISED, lqi_brake_with, make_controller
from baselines.reversal import BrakeBeforeReversal
from baselines.ridge import (
    TRAINING_SEED_LIMIT,
    LagPredictiveController,
    RidgePredictiveController,
    load_predictor,
    received_traces,
)
from baselines.state_space import LQIController
from telesurg.leaderboard import EVAL_SEED_BASE, Cell, Scenario, available_controllers
from telesurg_env.params import paper_axis

ENV_ID = "TeleSurg/LeadScrew-v0"
LATENCIES_MS = (0, 100, 250, 500)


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


def _actions(ctrl: Any, seed: int, n: int, **kw: Any) -> np.ndarray:
    env = gym.make(ENV_ID, **kw)
    obs, _ = env.reset(seed=seed)
    start = np.array([True])
    out = []
    for _ in range(n):
        a, _ = ctrl.predict(obs, episode_start=start)
        start = np.array([False])
        out.append(np.asarray(a, dtype=np.float64).copy())
        obs, *_ = env.step(a)
    env.close()
    return np.array(out)


@pytest.mark.parametrize("latency_ms", LATENCIES_MS)
def test_committed_networks_load_and_were_fitted_on_training_seeds_only(latency_ms: int) -> None:
    path = mlp_path("surgeon", latency_ms)
    assert path.parent.name == "data" and path.parent.parent.name == "baselines"
    assert path.stat().st_size < 200_000  # small committed weights
    net = load_mlp_predictor(latency_ms)
    fit = net.fit_
    assert fit is not None and fit.latency_ms == latency_ms and fit.reference == "surgeon"
    assert fit.dt == 0.01 and fit.env_kwargs["axis"] == "z" and fit.env_kwargs["ir_noise"]
    # Fit data disjoint from every evaluation seed (leaderboard 20 000+, agents' 10 000+).
    assert net.fitted_seeds and max(net.fitted_seeds) < TRAINING_SEED_LIMIT < EVAL_SEED_BASE
    assert not set(fit.train_seeds) & set(fit.validation_seeds)
    assert "python -m baselines.learned_predictor --fit" in fit.command
    # Exactly the ridge's inputs.
    assert net.lags == load_predictor(latency_ms).lags
    assert net.hidden == (128, 128)


@pytest.mark.parametrize("latency_ms", [250, 500])
def test_the_network_predicts_better_than_the_ridge_on_evaluation_seeds(latency_ms: int) -> None:
    """The point of the learned predictor (benchmarks/predictor_headroom.py measures it
    on 40 seeds); here 5 evaluation seeds, never fitted on."""
    net, ridge = load_mlp_predictor(latency_ms), load_predictor(latency_ms)
    assert net.fit_ is not None
    rec, true, _ = received_traces(
        range(EVAL_SEED_BASE, EVAL_SEED_BASE + 5),
        10.0,
        reference="surgeon",
        command_latency_s=latency_ms / 1e3,
        **net.fit_.env_kwargs,
    )
    assert net.score(rec, true) < 0.9 * ridge.score(rec, true)
    assert net.fit_.validation_rms_mm < net.fit_.ridge_validation_rms_mm


def test_the_predictor_and_the_controller_are_deterministic() -> None:
    a, b = load_mlp_predictor(250), load_mlp_predictor(250)
    z = np.random.default_rng(0).normal(scale=20.0, size=(50, len(a.lags)))
    np.testing.assert_array_equal(a.offset(z), b.offset(z))
    kw = {"command_latency_s": 0.25}
    runs = [
        _actions(
            make_controller("mlp_lqi_brake", paper_axis("z"), dt=0.01, **kw), 20_003, 300, **kw
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0], runs[1])


def test_the_fit_is_deterministic_and_seeded() -> None:
    kw: dict[str, Any] = dict(
        latency_ms=250,
        train_seeds=range(0, 4),
        validation_seeds=range(4, 5),
        duration_s=3.0,
        hidden=(8,),
        epochs=2,
    )
    one, two, other = fit_mlp(**kw), fit_mlp(**kw), fit_mlp(**kw, torch_seed=1)
    assert one.weights_ is not None and two.weights_ is not None and other.weights_ is not None
    for w1, w2 in zip(one.weights_, two.weights_, strict=True):
        np.testing.assert_array_equal(w1, w2)
    assert not np.array_equal(one.weights_[0], other.weights_[0])
    assert one.fit_ is not None and one.fit_.train_seeds == (0, 1, 2, 3)


def test_with_the_ridge_linear_map_in_place_of_the_network_it_is_ridge_lqi_brake() -> None:
    """The controller's path (lag buffer, LQI, brake) is ridge_lqi_brake's: an
    MLPPredictor with no hidden layer holding the ridge's taps plays exactly the same
    actions, so the network is the only difference."""
    ridge = load_predictor(250)
    assert ridge.coef_ is not None and ridge.fit_ is not None
    linear = MLPPredictor(ridge.lags, hidden=()).set_weights(
        [ridge.coef_[:, None]], [np.zeros(1)], np.ones(len(ridge.lags)), 1.0
    )
    z = np.random.default_rng(1).normal(scale=30.0, size=(20, len(ridge.lags)))
    np.testing.assert_allclose(linear.offset(z), ridge.offset(z), rtol=1e-12, atol=1e-12)
    p, kw = paper_axis("z"), {"command_latency_s": 0.25}
    base = make_controller("ridge_lqi_brake", p, dt=0.01, **kw)
    as_mlp = lqi_brake_with(linear, p, 0.01)
    np.testing.assert_allclose(
        _actions(as_mlp, 20_001, 400, **kw), _actions(base, 20_001, 400, **kw), rtol=0, atol=1e-9
    )
    # mlp_lqi_brake is built by the same function, around the committed network.
    mlp = make_controller("mlp_lqi_brake", p, dt=0.01, **kw)
    assert isinstance(mlp, BrakeBeforeReversal) and isinstance(base, BrakeBeforeReversal)
    assert type(mlp.inner) is LagPredictiveController
    assert isinstance(base.inner, RidgePredictiveController)
    assert isinstance(mlp.inner.inner, LQIController) and isinstance(
        base.inner.inner, LQIController
    )
    assert isinstance(mlp.inner.predictor, MLPPredictor)
    # ... and the network does change the actions.
    assert not np.allclose(_actions(mlp, 20_001, 400, **kw), _actions(base, 20_001, 400, **kw))


def test_the_controller_shows_its_inner_controller_the_networks_prediction() -> None:
    net = load_mlp_predictor(500)
    kw: dict[str, Any] = {"command_latency_s": 0.5, "ref_history": 3}
    rec, _, _ = received_traces([21_000], 6.0, **kw)
    inner = Recorder()
    ctrl = LagPredictiveController(inner, net, dt=0.01)
    _actions(ctrl, 21_000, 600, **kw)
    shown = np.array(inner.seen)
    np.testing.assert_allclose(shown[:, 1], net.predict(rec[0])[:600], rtol=0, atol=1e-4)


def test_it_is_registered_as_learned_supervised_on_the_board() -> None:
    assert "mlp_lqi_brake" in CONTROLLERS and LEARNED_SUPERVISED == ("mlp_lqi_brake",)
    assert "mlp_lqi_brake" in available_controllers()
    s = Scenario(250, True, "surgeon")
    assert Cell("mlp_lqi_brake", s, (20_000,), 1.0).kind == "learned_supervised"
    assert Cell("ridge_lqi_brake", s, (20_000,), 1.0).kind == "controller"


def test_errors_name_the_argument(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="not fitted"):
        MLPPredictor((1, 2)).predict(np.zeros(5))
    with pytest.raises(ValueError, match="lags"):
        MLPPredictor((0, 1))
    with pytest.raises(ValueError, match="hidden"):
        MLPPredictor((1, 2), hidden=(0,))
    with pytest.raises(ValueError, match="layer 0"):
        MLPPredictor((1, 2), hidden=()).set_weights([np.zeros((3, 1))], [np.zeros(1)], [1, 1], 1.0)
    with pytest.raises(ValueError, match="train_seeds"):
        fit_mlp(latency_ms=250, train_seeds=[20_000], validation_seeds=[1])
    with pytest.raises(ValueError, match="disjoint"):
        fit_mlp(latency_ms=250, train_seeds=[1, 2], validation_seeds=[2])
    with pytest.raises(ValueError, match="epochs"):
        fit_mlp(latency_ms=250, train_seeds=[1], validation_seeds=[2], epochs=0)
    with pytest.raises(ValueError, match=r"no MLP predictor fitted.*--latency-ms 300"):
        load_mlp_predictor(300)
    with pytest.raises(ValueError, match="dt must be"):
        LagPredictiveController(Recorder(), load_mlp_predictor(100), dt=0.001)
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array('{"format": "other"}'))
    with pytest.raises(ValueError, match="not an MLP predictor file"):
        MLPPredictor.load(bad)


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
        main(["--fit", "--latency-ms", "300", "--out", str(tmp_path)])
    assert "no committed ridge predictor" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--fit", "--epochs", "0", "--out", str(tmp_path)])
    assert "--epochs must be >= 1" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing written on bad input
    args = ["--fit", "--latency-ms", "100", "--train-seeds", "0:3", "--validation-seeds", "3:4"]
    assert main([*args, "--epochs", "1", "--duration-s", "2", "--out", str(tmp_path)]) == 0
    net = MLPPredictor.load(tmp_path / "mlp_surgeon_L100.npz")
    assert net.fit_ is not None and net.fit_.train_seeds == (0, 1, 2)
    assert net.fit_.validation_seeds == (3,) and net.fit_.epochs == 1
    assert "--train-seeds 0:3" in net.fit_.command


@pytest.mark.slow
@pytest.mark.parametrize("latency_ms", LATENCIES_MS)
def test_committed_networks_are_reproduced_by_a_refit(latency_ms: int) -> None:
    stored = load_mlp_predictor(latency_ms)
    f = stored.fit_
    assert f is not None and stored.weights_ is not None
    again = fit_mlp(
        latency_ms=latency_ms,
        train_seeds=f.train_seeds,
        validation_seeds=f.validation_seeds,
        duration_s=f.duration_s,
        hidden=stored.hidden,
        epochs=f.epochs,
        batch_size=f.batch_size,
        learning_rate=f.learning_rate,
        torch_seed=f.torch_seed,
    )
    assert again.weights_ is not None
    for w1, w2 in zip(again.weights_, stored.weights_, strict=True):
        np.testing.assert_allclose(w1, w2, rtol=1e-5, atol=1e-6)
