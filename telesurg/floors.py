"""The limits of the tracking task: rows for the board that are not controllers.

For a scenario (reference, command latency, IR noise, axis) and evaluation seeds,
three floors of the tracking RMS against the surgeon's true position (mm, the mean
over the seeds with a 95 % Student-t interval, like the leaderboard's cells):

* :func:`floor_hold` (``floor:hold``): no prediction. The last received sample taken
  as the surgeon's position now; its error is the motion during the latency plus
  the camera's noise (on a ramp of speed ``v``, exactly ``v L``).
* :func:`floor_prediction` (``floor:prediction``): the best *linear* predictor
  alone: the ridge (Wiener) predictor of :mod:`baselines.ridge`, fitted on training
  seeds (< 10 000) and never on the evaluation seeds (checked). A controller fed it
  cannot track better than it predicts, unless it predicts better itself.
* :func:`floor_oracle` (``floor:oracle``): the best classic controller given the true
  motion at the arm, with no latency (ideal sensing: no camera, no link); the rest of
  the scenario (the plant, its single-channel encoder) is as in the cell. What the
  arm can do when prediction is perfect.

Only the command channel is drawn for the first two (:func:`~baselines.ridge.
received_traces`, the same trace as ``reset(seed=s)``); the oracle runs the env.
:func:`floor_rows` returns the three as leaderboard-like dicts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from baselines.registry import make_controller
from baselines.ridge import RidgePredictor, load_predictor, received_traces
from telesurg_env.config import AxisConfig

__all__ = [
    "FLOOR_NAMES",
    "ORACLE_CANDIDATES",
    "Floor",
    "floor_hold",
    "floor_oracle",
    "floor_prediction",
    "floor_rows",
    "scenario_env",
]

FLOOR_NAMES = ("floor:oracle", "floor:prediction", "floor:hold")
#: Classic controllers the oracle floor takes the best of (registry names). With no
#: latency the predictive ones reduce to their inner controllers.
ORACLE_CANDIDATES = ("pi_ff_brake", "predictive_brake", "pi_ff", "tuned_pi", "lqi", "paper_pi")


@dataclass(frozen=True)
class Floor:
    """One floor in one scenario.

    Attributes
    ----------
    name : str
        ``"floor:hold"``, ``"floor:prediction"`` or ``"floor:oracle"``.
    rms_mm : tuple of float
        Tracking RMS against the surgeon's true position, per evaluation seed (mm).
    seeds : tuple of int
        The evaluation seeds.
    detail : str
        What produced it (the predictor's fit, the oracle's controller).
    terminated : bool
        Whether any oracle episode hit an end stop (always False for the others).
    """

    name: str
    rms_mm: tuple[float, ...]
    seeds: tuple[int, ...]
    detail: str = ""
    terminated: bool = False

    @property
    def mean_mm(self) -> float:
        """Mean over the seeds (mm)."""
        return float(np.mean(self.rms_mm))

    @property
    def ci95_mm(self) -> float:
        """Half-width of the 95 % Student-t interval of the mean (mm; 0 for one seed)."""
        v = np.asarray(self.rms_mm)
        if v.size < 2:
            return 0.0
        return float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def scenario_env(
    *,
    reference: Any = "surgeon",
    latency_ms: float = 0.0,
    ir_noise: bool = True,
    axis: str = "z",
    **extra: Any,
) -> dict[str, Any]:
    """The env keyword arguments of a scenario (the leaderboard's: the paper's
    single-channel encoder and IR camera, the command latency)."""
    if not 0 <= latency_ms <= 10_000:
        raise ValueError(f"latency_ms must be in [0, 10000], got {latency_ms!r}")
    kw = {
        "axis": axis,
        "encoder": "single_channel",
        "reference": reference,
        "command_latency_s": latency_ms / 1000.0,
        "ir_noise": ir_noise,
        **extra,
    }
    AxisConfig(**kw)  # validate now, naming the bad argument
    return kw


def _seeds(seeds: Sequence[int]) -> tuple[int, ...]:
    out = tuple(int(s) for s in seeds)
    if not out:
        raise ValueError("seeds must not be empty")
    return out


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e * e)))


def floor_hold(seeds: Sequence[int], *, duration_s: float = 10.0, **scenario: Any) -> Floor:
    """RMS of ``x(t_k) - r(t_k)``: the true position minus the newest received sample,
    at the instants the env scores (``k = 1 .. n``).

    Parameters
    ----------
    seeds : sequence of int
        Evaluation seeds.
    duration_s : float
        Episode length (s).
    **scenario
        :func:`scenario_env` arguments (``reference``, ``latency_ms``, ``ir_noise``,
        ``axis``, other env keyword arguments).
    """
    kw = scenario_env(**scenario)
    s = _seeds(seeds)
    rec, true, _ = received_traces(s, duration_s, **kw)
    rms = tuple(_rms(x[1:] - r[1:]) for r, x in zip(rec, true, strict=True))
    return Floor("floor:hold", rms, s, "the newest received sample, no prediction")


def floor_prediction(
    seeds: Sequence[int],
    *,
    duration_s: float = 10.0,
    predictor: RidgePredictor | None = None,
    **scenario: Any,
) -> Floor:
    """RMS of ``x(t_k) - x_hat(t_k)``, the ridge predictor's own error (``k = 1 .. n``).

    ``predictor`` defaults to the committed one for the scenario's reference and
    latency (:func:`baselines.ridge.load_predictor`); a predictor whose fit saw any of
    ``seeds`` is refused.
    """
    kw = scenario_env(**scenario)
    s = _seeds(seeds)
    if predictor is None:
        ref = kw["reference"]
        if not isinstance(ref, str):
            raise ValueError(
                "floor_prediction needs predictor= for a reference given as a dict or "
                f"object, got reference={ref!r}"
            )
        predictor = load_predictor(kw["command_latency_s"] * 1e3, ref)
    seen = predictor.fitted_seeds & set(s)
    if seen:
        raise ValueError(f"seeds must not include the predictor's fit seeds, got e.g. {min(seen)}")
    rec, true, _ = received_traces(s, duration_s, **kw)
    rms = tuple(_rms(x[1:] - predictor.predict(r)[1:]) for r, x in zip(rec, true, strict=True))
    fit = predictor.fit_
    detail = f"ridge, {len(predictor.lags)} taps over {predictor.max_lag} periods" + (
        f", fitted on {fit.reference} at {fit.latency_ms:g} ms" if fit else ""
    )
    return Floor("floor:prediction", rms, s, detail)


def floor_oracle(
    seeds: Sequence[int],
    *,
    duration_s: float = 10.0,
    controllers: Sequence[str] = ORACLE_CANDIDATES,
    **scenario: Any,
) -> Floor:
    """The best of ``controllers`` (lowest mean RMS) given the true motion at the arm:
    the scenario with no command latency and ideal sensing (``ir_camera="ideal"``).
    Latencies inside the loop (``actuation_latency_s``, ``sensor_latency_s``) stay, and
    the controllers are told them, as on the board.

    The tracking RMS is against the surgeon's true position at the end of each
    control period, as on the board.
    """
    from telesurg.evaluate import rollout
    from telesurg.metrics import tracking_metrics

    kw = scenario_env(**{**scenario, "latency_ms": 0.0})
    kw["ir_camera"] = "ideal"
    s = _seeds(seeds)
    if not controllers:
        raise ValueError("controllers must name at least one registry controller")
    cfg = AxisConfig(**kw)
    best: Floor | None = None
    for name in controllers:
        rms, hit = [], False
        for seed in s:
            ctrl = make_controller(
                name,
                cfg.axis_params,
                dt=cfg.dt,
                loop_latency_s=cfg.actuation_latency_s + cfg.sensor_latency_s,
            )
            tr = rollout(ctrl, seed=seed, duration_s=duration_s, **kw)
            rms.append(
                tracking_metrics(tr["surgeon_position_m"], tr["true_position_m"]).rms_m * 1e3
            )
            hit = hit or tr.terminated
        cand = Floor("floor:oracle", tuple(rms), s, f"{name}, true motion, no latency", hit)
        if best is None or cand.mean_mm < best.mean_mm:
            best = cand
    assert best is not None
    return best


def floor_rows(
    seeds: Sequence[int], *, duration_s: float = 10.0, **scenario: Any
) -> list[dict[str, Any]]:
    """The three floors of a scenario as rows: ``controller`` (the floor's name),
    ``tracking_rms_mm_mean``, ``tracking_rms_mm_ci95``, ``n_seeds``, ``seeds``,
    ``detail``, ``terminated``, plus the scenario's ``latency_ms``, ``ir_noise`` and
    ``reference``."""
    kw = scenario_env(**scenario)
    floors = (
        floor_oracle(seeds, duration_s=duration_s, **scenario),
        floor_prediction(seeds, duration_s=duration_s, **scenario),
        floor_hold(seeds, duration_s=duration_s, **scenario),
    )
    ref = kw["reference"]
    return [
        {
            "controller": f.name,
            "latency_ms": kw["command_latency_s"] * 1e3,
            "ir_noise": kw["ir_noise"],
            "reference": ref if isinstance(ref, str) else repr(ref),
            "n_seeds": len(f.seeds),
            "tracking_rms_mm_mean": f.mean_mm,
            "tracking_rms_mm_ci95": f.ci95_mm,
            "seeds": " ".join(map(str, f.seeds)),
            "detail": f.detail,
            "terminated": f.terminated,
        }
        for f in floors
    ]
