"""Controllers by name, for the command line, the leaderboard and the tests."""

from __future__ import annotations

from collections.abc import Callable

from baselines.base import Controller
from baselines.feedforward import DeadzoneCompensatedPI
from baselines.learned_predictor import load_mlp_predictor
from baselines.pi import PaperPI
from baselines.predictive import PredictiveController
from baselines.reversal import BrakeBeforeReversal
from baselines.ridge import (
    LagPredictiveController,
    LagPredictor,
    RidgePredictiveController,
    RidgePredictor,
    load_predictor,
)
from baselines.smith import SmithPredictor
from baselines.state_space import LQIController
from baselines.tuned import tuned_pi
from telesurg_env.params import PAPER_PI, AxisParams

__all__ = ["CONTROLLERS", "LEARNED_SUPERVISED", "lqi_brake_with", "make_controller"]

#: Registry controllers with a part learned offline by supervised regression (not RL):
#: the leaderboard gives them the kind ``learned_supervised``.
LEARNED_SUPERVISED: tuple[str, ...] = ("mlp_lqi_brake",)


def _paper_pi(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return PaperPI(dt=dt)


def _pi_ff(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return DeadzoneCompensatedPI(p, dt=dt)


def _tuned(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return tuned_pi(p, dt)


def _predictive(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return PredictiveController(LQIController(p, dt=dt), latency_s=cmd, dt=dt)


def _smith(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return SmithPredictor(tuned_pi(p, dt), p, loop_latency_s=loop, dt=dt)


def _lqi(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return LQIController(p, dt=dt)


def _pi_ff_brake(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return BrakeBeforeReversal(_pi_ff(p, dt, cmd, loop))


def _predictive_brake(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return BrakeBeforeReversal(_predictive(p, dt, cmd, loop))


def _ridge_pi_ff_brake(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    ridge = RidgePredictiveController(_pi_ff(p, dt, cmd, loop), load_predictor(cmd * 1e3), dt=dt)
    return BrakeBeforeReversal(ridge)


def lqi_brake_with(predictor: LagPredictor, p: AxisParams, dt: float) -> Controller:
    """LQI + the reversal brake fed ``predictor``'s estimate of the surgeon now: the one
    code path of ``ridge_lqi_brake`` and ``mlp_lqi_brake`` (only the predictor differs)."""
    stage = (
        RidgePredictiveController
        if isinstance(predictor, RidgePredictor)
        else LagPredictiveController
    )
    return BrakeBeforeReversal(stage(LQIController(p, dt=dt), predictor, dt=dt))


def _ridge_lqi_brake(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return lqi_brake_with(load_predictor(cmd * 1e3), p, dt)


def _mlp_lqi_brake(p: AxisParams, dt: float, cmd: float, loop: float) -> Controller:
    return lqi_brake_with(load_mlp_predictor(cmd * 1e3), p, dt)


#: name -> (factory, one-line description)
CONTROLLERS: dict[str, tuple[Callable[[AxisParams, float, float, float], Controller], str]] = {
    "paper_pi": (
        _paper_pi,
        f"the paper's PI as published (Kp={PAPER_PI.kp_v_m:g} V/m, "
        f"Ki={PAPER_PI.ki_v_m_s:g} V/(m.s))",
    ),
    "pi_ff": (_pi_ff, "paper PI + the plant's inverse deadzone as feedforward"),
    "tuned_pi": (
        _tuned,
        "PI designed on the model (paper's phase margin, Kp at the voltage limit) + FF",
    ),
    "lqi": (_lqi, "LQI state feedback + Kalman observer on the linear model + FF"),
    "predictive": (
        _predictive,
        "LQI fed the surgeon's motion predicted across the command latency",
    ),
    "smith_pi": (_smith, "tuned PI with a Smith predictor for the control-loop latency"),
    "pi_ff_brake": (_pi_ff_brake, "pi_ff braking one period at 0 V before each reversal"),
    "predictive_brake": (
        _predictive_brake,
        "predictive braking one period at 0 V before each reversal",
    ),
    "ridge_pi_ff_brake": (
        _ridge_pi_ff_brake,
        "pi_ff_brake fed a ridge (Wiener) predictor of the surgeon across the latency, "
        "fitted offline on training seeds (baselines/data)",
    ),
    "ridge_lqi_brake": (
        _ridge_lqi_brake,
        "LQI + brake fed the same ridge predictor (predictive_brake with ridge, not a line)",
    ),
    "mlp_lqi_brake": (
        _mlp_lqi_brake,
        "learned (supervised): ridge_lqi_brake with an MLP in place of the ridge's linear "
        "map, same features, fitted offline by regression on training seeds (baselines/data)",
    ),
}


def make_controller(
    name: str,
    params: AxisParams,
    *,
    dt: float,
    command_latency_s: float = 0.0,
    loop_latency_s: float = 0.0,
) -> Controller:
    """Build controller ``name`` for an axis; the latencies are what the arm side has
    measured (the predictive and Smith designs use them)."""
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; known: {sorted(CONTROLLERS)}")
    return CONTROLLERS[name][0](params, dt, command_latency_s, loop_latency_s)
