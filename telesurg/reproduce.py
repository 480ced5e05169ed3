"""``telesurg reproduce``: the paper's Tables 1 and 2 as measured data.

[1]'s Tables 1 and 2 are the only measurements of the real arm. This module runs the
paper's PI on each simulated axis through the paper's protocols, under several model
*variants* (the published model, a calibrated loop gain, the driver coasting inside
the deadzone, kinetic friction, encoder-edge chatter, and combinations), and treats
the tables as data, with the discipline of the identification workflow:

* **One score.** For a variant, a table's score is the median over the table's
  figures of ``|ln(simulated / paper)|`` (0.69 = a median within a factor of 2). A
  figure that could not be measured (its run hit an end stop, the step never
  settled, a zero overshoot) is a miss: it enters the median as ``+inf``, so a
  variant cannot improve its score by running into a stop.
* **Calibrate on one table, predict the other.** Each variant's unknowns are fitted
  on Table 1 only (a coarse grid, then bounded Nelder-Mead) and the variant is
  scored on Table 2 (the held-out table); and the reverse.

Protocol choices (the paper does not state them):

* The test signals are generated on the arm's side (no IR camera, no latency): [1]
  "applied" the waveforms. The arm has the paper's single-channel encoder.
* Step: ``step_mm`` at t = 0.1 s, 5 s long; rise time (10-90 %), overshoot and 2 %
  settling from python-control's ``step_info`` on the true position; steady-state
  error = |target - mean encoder reading over the last 0.5 s| (the encoder is what
  the paper's rig recorded: its y value, 0.313 mm, is exactly one count). The step
  amplitude is unstated: an unknown, fitted with the others on Table 1.
* Deadzone time: the 0.1 m, 0.25 Hz sine for 20 s, the mean stationary time at the
  reversals (:func:`telesurg.metrics.deadzone_time`).
* Drift ([1] Table 2): ``0.1 sin(2 pi 0.25 t)`` for 68 s and ``0.1 tri(2 pi 0.375
  t)`` for 41 s; offset = |true position - encoder reading| at the end, the
  displacement the carriage's total travel, the offset in % of it.
* What is random: only the encoder-edge chatter (vibration, the
  ``encoder_chatter`` effect). A variant with chatter is run on ``n_seeds`` seeds
  and each figure is their mean (with its standard deviation); a variant without it
  is deterministic (a test checks that two seeds give the same figures) and is run
  once.
* Peak power: the arm's simultaneous peak. The three axes run the same protocol on
  the same time grid; per control period the per-axis peaks ``peak_power_w`` are
  summed, and the figure is the largest sum over time and protocols (the paper's
  360 W).
* Not scored: the encoder and camera resolutions (the model's own inputs) and the
  peak power (a sentence in [1]'s text, not a table).

References
----------
.. [1] Dinger, Dickens, Pantanowitz, "Robotic Arm for Remote Surgery", 2012.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

from baselines.pi import PaperPI, PIController
from telesurg.evaluate import Trajectory, rollout
from telesurg.metrics import deadzone_time, drift_metrics, step_metrics
from telesurg_env.io import atomic_write_csv, atomic_write_text
from telesurg_env.params import AXIS_NAMES, IRCameraParams, paper_axis

__all__ = [
    "PAPER",
    "PAPER_PEAK_POWER_W",
    "SINE_PATH_M",
    "TABLE1",
    "TABLE2",
    "UNKNOWNS",
    "VARIANTS",
    "Evaluation",
    "FigureValue",
    "ReproductionResult",
    "Settings",
    "Unknown",
    "Variant",
    "calibrate",
    "evaluate",
    "log_error",
    "reproduce",
    "table_score",
]

#: [1] Table 1 and Table 2, per axis (x, y, z).
PAPER: dict[str, tuple[float, ...]] = {
    "steady_state_error_mm": (0.9, 0.313, 0.9),
    "rise_time_s": (0.35, 0.28, 0.41),
    "overshoot_pct": (16.0, 16.3, 11.9),
    "settling_time_2pct_s": (1.31, 0.95, 1.21),
    "deadzone_time_s": (0.33, 0.35, 0.33),
    "encoder_resolution_mm": (0.375, 0.313, 0.313),
    "camera_resolution_mm_per_px": (0.586, 0.586, 0.576),
    "drift_sine_offset_mm": (0.938, 3.73, 2.5),
    "drift_sine_displacement_m": (6.8, 6.8, 6.8),
    "drift_sine_offset_pct": (0.0138, 0.0549, 0.0368),
    "drift_triangle_offset_mm": (11.6, 7.34, 24.1),
    "drift_triangle_displacement_m": (4.4, 4.3, 4.4),
    "drift_triangle_offset_pct": (0.264, 0.171, 0.548),
}
#: [1]: "Maximum instantaneous power consumption of 360 W" (the text, not a table).
PAPER_PEAK_POWER_W = 360.0
#: Table 1's scored figures (the resolutions are the model's own inputs: not scored).
TABLE1: tuple[str, ...] = (
    "steady_state_error_mm",
    "rise_time_s",
    "overshoot_pct",
    "settling_time_2pct_s",
    "deadzone_time_s",
)
MODEL_INPUTS: tuple[str, ...] = ("encoder_resolution_mm", "camera_resolution_mm_per_px")
#: Table 2: the drift figures.
TABLE2: tuple[str, ...] = tuple(k for k in PAPER if k.startswith("drift_"))
#: The drift sine's own path, 4 A f T = 4 x 0.1 m x 0.25 Hz x 68 s: the paper's 6.8 m
#: displacement says the real arm tracked the sine.
SINE_PATH_M = 4 * 0.1 * 0.25 * 68.0
#: A variant tracks the sine when every axis's sine displacement is within this
#: fraction of :data:`SINE_PATH_M` and no drift run hit an end stop.
SINE_TOLERANCE = 0.10
_BASE = {"ir_camera": "ideal", "encoder": "single_channel"}
_STEP_START_S = 0.1
_PROTOCOLS: dict[str, tuple[str, float]] = {
    # name: (table, duration in s)
    "step": ("table1", 5.0),
    "sine": ("table1", 20.0),
    "drift_sine": ("table2", 68.0),
    "drift_triangle": ("table2", 41.0),
}


# ------------------------------------------------------------------ the models
@dataclass(frozen=True)
class Unknown:
    """A model parameter the paper does not give, fitted on one table.

    Parameters
    ----------
    name : str
        Column name in ``scores.csv`` (unit in the name).
    lo, hi : float
        Search range.
    log : bool
        Searched on a log scale.
    default : float
        Its value where a variant does not fit it.
    table1_only : bool
        Only Table 1 depends on it (the step amplitude): not fitted on Table 2.
    """

    name: str
    lo: float
    hi: float
    log: bool
    default: float
    table1_only: bool = False

    def from_unit(self, u: float) -> float:
        """The value at ``u`` in [0, 1] of the search range."""
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return float(math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo))))
        return float(self.lo + u * (self.hi - self.lo))


UNKNOWNS: dict[str, Unknown] = {
    u.name: u
    for u in (
        # Both PI gains times one factor: the effective loop gain (the rig's scaling
        # from encoder counts and PWM duty to volts is not stated).
        Unknown("gain_factor", 0.5, 20.0, log=True, default=1.0),
        # Kinetic (Coulomb) friction, V of armature-voltage equivalent.
        Unknown("coulomb_v", 0.05, 4.0, log=True, default=0.0),
        # Encoder-edge chatter, bounces per second at rest with the PWM on.
        Unknown("chatter_hz", 0.1, 200.0, log=True, default=0.0),
        # The driver's current limit (A; the unlimited motor draws up to 67 A at stall).
        Unknown("current_limit_a", 2.0, 60.0, log=True, default=0.0),
        # The unstated step amplitude (mm).
        Unknown("step_mm", 10.0, 150.0, log=True, default=50.0, table1_only=True),
    )
}


@dataclass(frozen=True)
class Variant:
    """A model variant: the paper's PI on the paper's plant, plus named changes.

    Parameters
    ----------
    name : str
        The variant's name (a column of ``reproduction.csv``).
    unknowns : tuple of str
        Its parameters (names in :data:`UNKNOWNS`), fitted on one table; the step
        amplitude is fitted too whenever the table is Table 1.
    coasting : bool
        The driver leaves the motor open inside the deadzone (the effect
        :class:`~telesurg_env.effects.CoastingDriver`).
    fast_decay : bool
        A fast-decay bridge: current only in the commanded direction, the motor
        floating at 0 V and wherever the back-EMF exceeds the command (the effect
        :class:`~telesurg_env.effects.FastDecayDriver`).
    description : str
        One line for the docs.
    """

    name: str
    unknowns: tuple[str, ...] = ()
    coasting: bool = False
    description: str = ""
    fast_decay: bool = False

    @property
    def random(self) -> bool:
        """Whether a run of this variant depends on the seed (the chatter is random)."""
        return "chatter_hz" in self.unknowns

    def effects(self, p: Mapping[str, float]) -> list[dict[str, Any]]:
        """The env's ``effects`` for parameters ``p``."""
        out: list[dict[str, Any]] = []
        if self.coasting:
            out.append({"name": "coasting_driver"})
        if self.fast_decay:
            out.append({"name": "fast_decay_driver"})
        if p.get("coulomb_v", 0.0) > 0:
            out.append({"name": "coulomb_friction", "level_v": float(p["coulomb_v"])})
        if p.get("current_limit_a", 0.0) > 0:
            out.append({"name": "current_limit", "limit_a": float(p["current_limit_a"])})
        if p.get("chatter_hz", 0.0) > 0:
            out.append({"name": "encoder_chatter", "rate_hz": float(p["chatter_hz"])})
        return out

    def controller(self, p: Mapping[str, float]) -> PIController:
        """The paper's PI with both gains times ``p["gain_factor"]`` (default 1)."""
        g = float(p.get("gain_factor", 1.0))
        if g == 1.0:
            return PaperPI(dt=0.01)
        return PIController(PaperPI.KP_V_M * g, PaperPI.KI_V_M_S * g, dt=0.01)


#: The variants compared, in the order of the tables.
VARIANTS: tuple[Variant, ...] = (
    Variant("nominal", (), description="the published model and gains (Kp 55 V/m, Ki 150)"),
    Variant("gain", ("gain_factor",), description="both PI gains times a calibrated factor"),
    Variant("coasting_driver", (), True, "motor open inside the deadzone (coasting)"),
    Variant(
        "fast_decay_driver",
        (),
        description="a fast-decay bridge: floating at 0 V and against the back-EMF",
        fast_decay=True,
    ),
    Variant("coulomb", ("coulomb_v",), description="kinetic friction of a calibrated level"),
    Variant("chatter", ("chatter_hz",), description="encoder-edge chatter at a calibrated rate"),
    Variant("gain+coasting", ("gain_factor",), True, "calibrated gain, coasting driver"),
    Variant(
        "gain+fast_decay",
        ("gain_factor",),
        description="calibrated gain, fast-decay bridge",
        fast_decay=True,
    ),
    Variant("gain+coulomb", ("gain_factor", "coulomb_v"), description="gain, kinetic friction"),
    Variant("gain+chatter", ("gain_factor", "chatter_hz"), description="gain, chatter"),
    Variant(
        "gain+coulomb+coasting",
        ("gain_factor", "coulomb_v"),
        True,
        "gain, kinetic friction, coasting driver",
    ),
    Variant(
        "gain+coasting+chatter",
        ("gain_factor", "chatter_hz"),
        True,
        "gain, coasting driver, chatter",
    ),
    Variant(
        "gain+current_limit",
        ("gain_factor", "current_limit_a"),
        description="gain, the driver's current limit (the paper's 360 W)",
    ),
    Variant(
        "gain+current_limit+chatter",
        ("gain_factor", "current_limit_a", "chatter_hz"),
        description="gain, current limit, chatter",
    ),
)


@dataclass(frozen=True)
class Settings:
    """How hard the reproduction works.

    Parameters
    ----------
    n_seeds : int
        Seeds per figure of a random variant in the reported figures (>= 5 in full).
    calibration_seeds : int
        Seeds per objective evaluation of a random variant while calibrating (the
        same seeds for every evaluation: common random numbers).
    grid_points : int
        Grid points per unknown of the coarse search.
    nelder_mead_evals : int
        Objective evaluations of the bounded Nelder-Mead refinement.
    """

    n_seeds: int = 5
    calibration_seeds: int = 2
    grid_points: int = 3
    nelder_mead_evals: int = 16

    @classmethod
    def quick(cls) -> Settings:
        """For tests: fewer seeds, a coarser calibration."""
        return cls(n_seeds=2, calibration_seeds=1, grid_points=3, nelder_mead_evals=4)


# ------------------------------------------------------------------- figures
@dataclass(frozen=True)
class FigureValue:
    """One figure of one variant: the mean over seeds, its spread, and the stop flag."""

    mean: float
    std: float
    hit_end_stop: bool
    n_seeds: int


@dataclass
class Evaluation:
    """A variant with its parameters, its figures and its scores."""

    variant: Variant
    calibrated_on: str
    params: dict[str, float]
    fitted: tuple[str, ...]
    values: dict[tuple[str, str], FigureValue] = field(default_factory=dict)
    #: Runs of the first seed, by protocol and axis (z only, except for the nominal).
    runs: dict[str, dict[str, Trajectory]] = field(default_factory=dict)
    objective_evals: int = 0

    @property
    def label(self) -> str:
        """``model@calibrated_on``, the variant's column name in ``reproduction.csv``."""
        return f"{self.variant.name}@{self.calibrated_on}"

    def score(self, table: str) -> float:
        """The table's score (:func:`table_score`)."""
        return table_score(self.values, table)

    @property
    def sine_displacement_m(self) -> tuple[float, ...]:
        """The sine drift test's displacement per axis (NaN: the run hit a stop)."""
        return tuple(self.values[("drift_sine_displacement_m", a)].mean for a in AXIS_NAMES)

    @property
    def tracks_sine(self) -> bool:
        """Every axis's sine displacement within 10 % of the sine's own path (6.8 m),
        no end stop: the real arm did that (the anchor of Table 2)."""
        d = np.array(self.sine_displacement_m)
        return bool(
            np.all(np.isfinite(d)) and np.all(np.abs(d / SINE_PATH_M - 1) <= SINE_TOLERANCE)
        )

    @property
    def hit_end_stop(self) -> bool:
        """Whether any run of the variant hit an end stop."""
        return any(v.hit_end_stop for v in self.values.values())

    def within_factor_2(self, table: str) -> tuple[int, int]:
        """(figures within a factor of 2 of the paper's, figures) of ``table``."""
        errs = _table_errors(self.values, table)
        return int(np.sum(errs <= math.log(2.0))), int(errs.size)


def log_error(simulated: float, paper: float) -> float:
    """``|ln(simulated / paper)|``; ``inf`` for a figure that is NaN or <= 0 (a miss)."""
    if not (math.isfinite(simulated) and simulated > 0 and paper > 0):
        return math.inf
    return abs(math.log(simulated / paper))


def _table_figures(table: str) -> tuple[str, ...]:
    if table == "table1":
        return TABLE1
    if table == "table2":
        return TABLE2
    raise ValueError(f"table must be 'table1' or 'table2', got {table!r}")


def _table_errors(values: Mapping[tuple[str, str], FigureValue], table: str) -> np.ndarray:
    return np.array(
        [
            log_error(values[(fig, a)].mean, PAPER[fig][i])
            for fig in _table_figures(table)
            for i, a in enumerate(AXIS_NAMES)
            if (fig, a) in values
        ]
    )


def table_score(values: Mapping[tuple[str, str], FigureValue], table: str) -> float:
    """Median over the table's figures (every axis) of ``|ln(simulated / paper)|``.

    A figure from a run that hit an end stop is NaN: it counts as ``+inf`` (a miss),
    never as a number. NaN when the table was not run.
    """
    errs = _table_errors(values, table)
    return float(np.median(errs)) if errs.size else math.nan


def _run(
    axis: str, variant: Variant, p: Mapping[str, float], protocol: str, seed: int
) -> Trajectory:
    step_m = float(p.get("step_mm", UNKNOWNS["step_mm"].default)) * 1e-3
    reference: dict[str, Any] = {
        "step": {"kind": "step", "amplitude_m": step_m, "start_s": _STEP_START_S},
        "sine": {"kind": "sine"},
        "drift_sine": {"kind": "sine"},
        "drift_triangle": {"kind": "triangle"},
    }[protocol]
    return rollout(
        variant.controller(p),
        seed=seed,
        duration_s=_PROTOCOLS[protocol][1],
        axis=axis,
        reference=reference,
        effects=variant.effects(p),
        **_BASE,
    )


def _figures_of_run(protocol: str, tr: Trajectory, axis: str, step_m: float) -> dict[str, float]:
    """The figures a protocol's run gives (all NaN when it hit an end stop)."""
    names = {
        "step": ("steady_state_error_mm", "rise_time_s", "overshoot_pct", "settling_time_2pct_s"),
        "sine": ("deadzone_time_s",),
        "drift_sine": tuple(f for f in TABLE2 if f.startswith("drift_sine")),
        "drift_triangle": tuple(f for f in TABLE2 if f.startswith("drift_triangle")),
    }[protocol]
    if tr.terminated:
        return dict.fromkeys(names, math.nan)
    if protocol == "step":
        tail = tr.t_s >= tr.t_s[-1] - 0.5
        # Rounded to the nanometre: an encoder at rest on the target reads 0, not the
        # round-off of summing counts.
        sse_m = round(abs(step_m - float(np.mean(tr.encoder_m[tail]))), 9)
        try:
            m = step_metrics(
                tr.t_s, tr["true_position_m"], target_m=step_m, step_time_s=_STEP_START_S
            )
        except IndexError:  # python-control: the response never reaches 90 % of the step
            return {**dict.fromkeys(names, math.nan), "steady_state_error_mm": sse_m * 1e3}
        return {
            "steady_state_error_mm": sse_m * 1e3,
            "rise_time_s": m.rise_time_s,
            "overshoot_pct": m.overshoot_pct,
            "settling_time_2pct_s": m.settling_time_s,
        }
    if protocol == "sine":
        return {
            "deadzone_time_s": deadzone_time(
                tr.t_s, tr["surgeon_position_m"], tr["true_position_m"]
            )
        }
    d = drift_metrics(tr["true_position_m"], tr.encoder_m)
    kind = protocol.removeprefix("drift_")
    return {
        f"drift_{kind}_offset_mm": abs(d.offset_m) * 1e3,
        f"drift_{kind}_displacement_m": d.distance_m,
        f"drift_{kind}_offset_pct": d.offset_pct,
    }


def arm_peak_power_w(runs_by_axis: Mapping[str, Trajectory]) -> float:
    """The arm's simultaneous peak power of one protocol: the largest, over the common
    time grid, of the per-period sum of the axes' ``peak_power_w`` (a run cut short by
    an end stop contributes nothing after its stop)."""
    n = max(len(tr.t_s) for tr in runs_by_axis.values())
    total = np.zeros(n)
    for tr in runs_by_axis.values():
        p = tr["peak_power_w"]
        total[: p.size] += p
    return float(np.max(total))


def evaluate(
    variant: Variant,
    params: Mapping[str, float],
    tables: Sequence[str] = ("table1", "table2"),
    seeds: Sequence[int] = (0,),
    *,
    keep_runs: bool = False,
) -> tuple[dict[tuple[str, str], FigureValue], dict[str, dict[str, Trajectory]]]:
    """Run ``variant`` with ``params`` through the protocols of ``tables``.

    Returns the figures (mean over ``seeds`` and standard deviation, NaN with the stop
    flag set when any seed's run hit an end stop), including ``("peak_power_w",
    "arm")``, and, with ``keep_runs``, the first seed's runs by protocol and axis.
    """
    for t in tables:
        _table_figures(t)
    step_m = float(params.get("step_mm", UNKNOWNS["step_mm"].default)) * 1e-3
    samples: dict[tuple[str, str], list[float]] = {}
    hits: dict[tuple[str, str], bool] = {}
    power: list[float] = []
    power_hit = False
    kept: dict[str, dict[str, Trajectory]] = {}
    for k, seed in enumerate(seeds):
        peak = 0.0
        for protocol, (table, _) in _PROTOCOLS.items():
            if table not in tables:
                continue
            by_axis = {a: _run(a, variant, params, protocol, seed) for a in AXIS_NAMES}
            if keep_runs and k == 0:
                kept[protocol] = by_axis
            peak = max(peak, arm_peak_power_w(by_axis))
            power_hit |= any(tr.terminated for tr in by_axis.values())
            for a, tr in by_axis.items():
                for fig, value in _figures_of_run(protocol, tr, a, step_m).items():
                    samples.setdefault((fig, a), []).append(value)
                    hits[(fig, a)] = hits.get((fig, a), False) or tr.terminated
        power.append(peak)
    values: dict[tuple[str, str], FigureValue] = {}
    for key, xs in samples.items():
        arr = np.array(xs)
        n = arr.size
        if hits[key] or not np.all(np.isfinite(arr)):
            values[key] = FigureValue(math.nan, math.nan, hits[key], n)
        else:
            values[key] = FigureValue(float(arr.mean()), float(arr.std()), False, n)
    if "table1" in tables:
        for fig in MODEL_INPUTS:
            for a in AXIS_NAMES:
                v = (
                    paper_axis(a).encoder_resolution_m * 1e3
                    if fig == "encoder_resolution_mm"
                    else IRCameraParams.for_axis(a).resolution_mm_per_px
                )
                values[(fig, a)] = FigureValue(v, 0.0, False, 1)
    if power:
        values[("peak_power_w", "arm")] = FigureValue(
            float(np.mean(power)), float(np.std(power)), power_hit, len(power)
        )
    return values, kept


# --------------------------------------------------------------- calibration
def _objective(values: Mapping[tuple[str, str], FigureValue], table: str) -> float:
    """The table's score plus a small tiebreak: the median is flat between figures, so
    0.05 x the mean of the errors (each capped at 3) orders equal medians."""
    errs = _table_errors(values, table)
    return float(np.median(errs) + 0.05 * np.mean(np.minimum(errs, 3.0)))


def calibrate(
    variant: Variant,
    table: str,
    settings: Settings,
    *,
    seeds: Sequence[int] = (0,),
    on_eval: Callable[[], None] | None = None,
) -> tuple[dict[str, float], tuple[str, ...], int]:
    """Fit ``variant``'s unknowns on ``table`` alone.

    A coarse grid (``settings.grid_points`` per unknown, on each unknown's search
    range, log-spaced where it says so), then bounded Nelder-Mead from the best grid
    point for ``settings.nelder_mead_evals`` evaluations; each evaluation runs the
    table's protocol on every axis. Returns ``(parameters, fitted names, number of
    evaluations)``.
    """
    names = [n for n in variant.unknowns if not (table == "table2" and UNKNOWNS[n].table1_only)]
    if table == "table1":
        names.append("step_mm")
    params = {n: UNKNOWNS[n].default for n in variant.unknowns}
    params.setdefault("step_mm", UNKNOWNS["step_mm"].default)
    if not names:
        return params, (), 0
    cache: dict[tuple[float, ...], float] = {}

    def at(u: Iterable[float]) -> dict[str, float]:
        p = dict(params)
        for n, ui in zip(names, u, strict=True):
            p[n] = UNKNOWNS[n].from_unit(ui)
        return p

    def f(u: np.ndarray) -> float:
        key = tuple(round(float(min(max(x, 0.0), 1.0)), 6) for x in u)
        if key not in cache:
            values, _ = evaluate(variant, at(key), (table,), seeds)
            cache[key] = _objective(values, table)
            if on_eval is not None:
                on_eval()
        return cache[key]

    g = settings.grid_points
    levels = [(i + 0.5) / g for i in range(g)]
    for u in itertools.product(levels, repeat=len(names)):
        f(np.array(u))
    best = np.array(min(cache, key=cache.__getitem__))
    if settings.nelder_mead_evals > 0:
        d = len(names)
        simplex = np.array([best] + [best + np.eye(d)[i] * (0.5 / g) for i in range(d)])
        simplex = np.clip(simplex, 0.0, 1.0)
        for i in range(1, d + 1):  # a vertex clipped onto the start: step the other way
            if np.allclose(simplex[i], best):
                simplex[i] = best - np.eye(d)[i - 1] * (0.5 / g)
        minimize(
            f,
            best,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * d,
            options={
                "maxfev": settings.nelder_mead_evals,
                "initial_simplex": simplex,
                "xatol": 1e-3,
                "fatol": 1e-4,
            },
        )
        best = np.array(min(cache, key=cache.__getitem__))
    return at(best), tuple(names), len(cache)


# ------------------------------------------------------------------ the run
@dataclass(frozen=True)
class ReproductionResult:
    """What :func:`reproduce` computed and where it was written."""

    rows: list[list[Any]]
    header: list[str]
    evaluations: list[Evaluation]
    csv_path: Path
    scores_path: Path
    markdown_path: Path
    figures: list[Path]

    def evaluation(self, label: str) -> Evaluation:
        """The evaluation ``model@calibrated_on``."""
        for e in self.evaluations:
            if e.label == label:
                return e
        raise KeyError(f"no evaluation {label!r}; have {[e.label for e in self.evaluations]}")


def _check_args(step_m: float, seed: int, variants: Sequence[str] | None) -> list[Variant]:
    if not (isinstance(step_m, (int, float)) and 0 < step_m <= 0.15):
        raise ValueError(f"step_m must be in (0, 0.15] m (inside the travel), got {step_m!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0 (a Gymnasium seed), got {seed!r}")
    known = {v.name: v for v in VARIANTS}
    if variants is None:
        return list(VARIANTS)
    bad = [v for v in variants if v not in known]
    if bad or not variants:
        raise ValueError(
            f"variants must be a non-empty subset of {sorted(known)}, got {variants!r}"
        )
    if "nominal" not in variants:
        variants = ["nominal", *variants]
    return [known[v] for v in dict.fromkeys(variants)]


def _jobs(variants: Sequence[Variant]) -> list[tuple[Variant, str]]:
    jobs = []
    for v in variants:
        if not v.unknowns:
            jobs.append((v, "none"))
        jobs.append((v, "table1"))  # the step amplitude is always an unknown of Table 1
        if any(not UNKNOWNS[n].table1_only for n in v.unknowns):
            jobs.append((v, "table2"))
    return jobs


def reproduce(
    out_dir: Path,
    *,
    step_m: float = 0.05,
    seed: int = 0,
    quick: bool = False,
    variants: Sequence[str] | None = None,
    progress: bool = True,
) -> ReproductionResult:
    """Run the reproduction; write ``reproduction.csv``, ``scores.csv``,
    ``reproduction.md`` and the plots to ``out_dir``.

    Parameters
    ----------
    out_dir : Path
        Output folder (created).
    step_m : float
        Step amplitude (m) of the uncalibrated rows, in (0, 0.15]; default 50 mm.
    seed : int
        First seed (>= 0). Calibration uses ``seed, seed + 1, ...``; the reported
        figures use the seeds from ``seed + 1000`` (held out from the calibration).
    quick : bool
        :meth:`Settings.quick`: fewer seeds, a coarser calibration (for tests).
    variants : sequence of str, optional
        Names from :data:`VARIANTS` (default all; ``nominal`` is always included).
    progress : bool
        Show a progress bar (tqdm, on stderr).
    """
    chosen = _check_args(step_m, seed, variants)
    settings = Settings.quick() if quick else Settings()
    from tqdm.auto import tqdm

    jobs = _jobs(chosen)
    evaluations: list[Evaluation] = []
    with tqdm(total=len(jobs), desc="reproduce", unit="model", disable=not progress) as bar:
        for variant, cal in jobs:
            bar.set_postfix_str(f"{variant.name}@{cal}")
            cal_seeds = list(
                range(seed, seed + (settings.calibration_seeds if variant.random else 1))
            )
            if cal == "none":
                params: dict[str, float] = {"step_mm": step_m * 1e3}
                fitted: tuple[str, ...] = ()
                n_evals = 0
            else:
                params, fitted, n_evals = calibrate(
                    variant, cal, settings, seeds=cal_seeds, on_eval=bar.refresh
                )
                if cal == "table2":
                    params["step_mm"] = step_m * 1e3
            seeds = list(
                range(seed + 1000, seed + 1000 + (settings.n_seeds if variant.random else 1))
            )
            values, runs = evaluate(variant, params, seeds=seeds, keep_runs=True)
            evaluations.append(
                Evaluation(
                    variant,
                    cal,
                    params,
                    fitted,
                    values,
                    # Every axis of the nominal (the tests recompute its figures);
                    # z only of the others (the plots), to keep the memory small.
                    runs
                    if cal == "none" and variant.name == "nominal"
                    else {k: {"z": r["z"]} for k, r in runs.items()},
                    n_evals,
                )
            )
            bar.update()
            # What is done so far, written as it finishes (an interrupted run keeps its
            # finished models); the plots once, at the end.
            _write(out_dir, evaluations, plots=False)
    return _write(out_dir, evaluations)


# ------------------------------------------------------------------- outputs
def _fmt(v: Any) -> Any:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return v


def _pct(sim: float, paper: float) -> float:
    return 100.0 * (sim - paper) / paper if paper and math.isfinite(sim) else math.nan


def _kind(fig: str) -> str:
    if fig in TABLE1:
        return "table1"
    if fig in TABLE2:
        return "table2"
    return "model_input" if fig in MODEL_INPUTS else "text"


def _write(
    out_dir: Path, evaluations: list[Evaluation], *, plots: bool = True
) -> ReproductionResult:
    nominal = next(e for e in evaluations if e.label == "nominal@none")
    header = ["figure", "axis", "paper", "simulation", "difference_pct", "hit_end_stop"]
    header += ["simulation_std", "scored_in"]
    for e in evaluations:
        header += [e.label, f"{e.label}_std", f"{e.label}_hit_end_stop"]
    keys = [(fig, a) for fig in PAPER for a in AXIS_NAMES] + [("peak_power_w", "arm")]
    rows: list[list[Any]] = []
    for fig, a in keys:
        paper = PAPER_PEAK_POWER_W if fig == "peak_power_w" else PAPER[fig][AXIS_NAMES.index(a)]
        nv = nominal.values[(fig, a)]
        kind = _kind(fig)
        row: list[Any] = [fig, a, paper, nv.mean, _pct(nv.mean, paper), nv.hit_end_stop]
        row += [nv.std, kind if kind in ("table1", "table2") else ""]
        for e in evaluations:
            v = e.values[(fig, a)]
            row += [v.mean, v.std, v.hit_end_stop]
        rows.append(row)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "reproduction.csv"
    atomic_write_csv(csv_path, header, [[_fmt(v) for v in r] for r in rows])
    scores_header = [
        "model",
        "calibrated_on",
        "score_table1",
        "score_table2",
        "table1_within_factor_2",
        "table2_within_factor_2",
        "tracks_sine",
        "sine_displacement_x_m",
        "sine_displacement_y_m",
        "sine_displacement_z_m",
        "hit_end_stop",
        "n_seeds",
        "objective_evals",
        "fitted",
        *UNKNOWNS,
    ]
    score_rows = []
    for e in evaluations:
        w1, n1 = e.within_factor_2("table1")
        w2, n2 = e.within_factor_2("table2")
        n_seeds = max(v.n_seeds for k, v in e.values.items() if k[0] in TABLE2)
        score_rows.append(
            [
                e.variant.name,
                e.calibrated_on,
                e.score("table1"),
                e.score("table2"),
                f"{w1}/{n1}",
                f"{w2}/{n2}",
                e.tracks_sine,
                *e.sine_displacement_m,
                e.hit_end_stop,
                n_seeds,
                e.objective_evals,
                " ".join(e.fitted),
                *[e.params.get(n, "") for n in UNKNOWNS],
            ]
        )
    scores_path = out_dir / "scores.csv"
    atomic_write_csv(scores_path, scores_header, [[_fmt(v) for v in r] for r in score_rows])
    md_path = out_dir / "reproduction.md"
    best = _best(evaluations)
    atomic_write_text(md_path, _markdown(evaluations, best))
    figures = _plots(out_dir, best) if plots else []
    return ReproductionResult(rows, header, evaluations, csv_path, scores_path, md_path, figures)


def _best(evaluations: list[Evaluation]) -> list[Evaluation]:
    """The nominal, the best Table-1-calibrated variant on the held-out Table 2 among
    those that track the sine (else overall), and the best Table-2-calibrated one."""
    nominal = next(e for e in evaluations if e.label == "nominal@none")
    out = [nominal]
    for cal in ("table1", "table2"):
        cands = [e for e in evaluations if e.calibrated_on == cal]
        tracking = [e for e in cands if e.tracks_sine] or cands
        if tracking:
            out.append(
                min(
                    tracking,
                    key=lambda e: (e.score("table2" if cal == "table1" else "table1"), e.label),
                )
            )
    return list({e.label: e for e in out}.values())


def _markdown(evaluations: list[Evaluation], best: list[Evaluation]) -> str:
    lines = [
        "# The paper's Tables 1 and 2 as measured data",
        "",
        "Written by `telesurg reproduce`. Score = median over a table's figures of "
        "|ln(simulated / paper)| (0.69 = within a factor of 2); a figure from a run that "
        "hit an end stop is a miss (+inf).",
        "",
        "| model | calibrated on | score Table 1 | score Table 2 | Table 2 within x2 "
        "| tracks the sine | end stop | fitted parameters |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in evaluations:
        w2, n2 = e.within_factor_2("table2")
        params = ", ".join(f"{n} = {e.params[n]:.3g}" for n in e.fitted) or "-"
        lines.append(
            f"| {e.variant.name} | {e.calibrated_on} | {e.score('table1'):.3f} "
            f"| {e.score('table2'):.3f} | {w2}/{n2} | {'yes' if e.tracks_sine else 'no'} "
            f"| {'yes' if e.hit_end_stop else 'no'} | {params} |"
        )
    lines += ["", "## Figures of the nominal and the best variants", ""]
    lines.append("| figure | axis | paper | " + " | ".join(e.label for e in best) + " |")
    lines.append("|---|---|---|" + "---|" * len(best))
    for fig in (*TABLE1, *TABLE2, "peak_power_w"):
        for i, a in enumerate(AXIS_NAMES if fig != "peak_power_w" else ("arm",)):
            paper = PAPER_PEAK_POWER_W if fig == "peak_power_w" else PAPER[fig][i]
            cells = []
            for e in best:
                v = e.values[(fig, a)]
                s = "stop" if v.hit_end_stop else f"{v.mean:.4g}"
                if v.n_seeds > 1 and math.isfinite(v.std) and v.std > 0:
                    s += f" ± {v.std:.2g}"
                cells.append(s)
            lines.append(f"| {fig} | {a} | {paper:.4g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _plots(out_dir: Path, best: list[Evaluation]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, axes = plt.subplots(1, len(best), figsize=(4.6 * len(best), 4.6), squeeze=False)
    markers = {"x": "o", "y": "s", "z": "^"}
    lo, hi = 1e-4, 1e2
    for ax, e in zip(axes[0], best, strict=True):
        missed = 0
        for table, color in (("table1", "tab:blue"), ("table2", "tab:red")):
            for f in _table_figures(table):
                for i, a in enumerate(AXIS_NAMES):
                    sim, paper = e.values[(f, a)].mean, PAPER[f][i]
                    if not (math.isfinite(sim) and sim > 0):
                        missed += 1
                        continue
                    ax.loglog(paper, sim, markers[a], color=color, ms=5, alpha=0.8)
        line = np.array([lo, hi])
        ax.loglog(line, line, "k-", lw=1)
        ax.loglog(line, 2 * line, "k:", lw=0.8)
        ax.loglog(line, line / 2, "k:", lw=0.8)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        ax.set_xlabel("paper")
        ax.set_title(
            f"{e.label}\nscore T1 {e.score('table1'):.2f}, T2 {e.score('table2'):.2f}"
            + (f", {missed} missed" if missed else ""),
            fontsize=9,
        )
        ax.grid(alpha=0.3, which="both")
    axes[0][0].set_ylabel("simulated")
    for table, color in (("Table 1", "tab:blue"), ("Table 2", "tab:red")):
        axes[0][0].plot([], [], "o", color=color, label=table)
    for a, m in markers.items():
        axes[0][0].plot([], [], m, color="gray", label=f"{a} axis")
    axes[0][0].plot([], [], "k:", label="factor 2")
    axes[0][0].legend(fontsize=7, loc="upper left")
    fig.suptitle("The paper's figures vs. the simulated ones (y = x: agreement)")
    fig.tight_layout()
    path = out_dir / "paper_vs_simulated.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    for protocol, title in (("step", "Step"), ("drift_sine", "Sinusoidal (drift test)")):
        fig, ax = plt.subplots(figsize=(8, 4))
        ref = best[0].runs[protocol]["z"]
        ax.plot(ref.t_s, ref["surgeon_position_m"] * 1e3, "g-", lw=1.2, label="reference")
        for e, style in zip(best, ("b-", "r--", "m-."), strict=False):
            tr = e.runs[protocol]["z"]
            ax.plot(tr.t_s, tr["true_position_m"] * 1e3, style, lw=1, label=e.label)
        if protocol == "drift_sine":
            ax.set_xlim(0, 12)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("z position (mm)")
        ax.set_title(f"{title} response of the z-axis lead screw (simulated)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"z_{protocol}_response.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
