"""A linear (ridge / Wiener) predictor of the surgeon's position across the latency.

The arm's controller receives the surgeon's position ``latency_s`` late, through the
IR camera's noise and pixels. :class:`RidgePredictor` estimates the surgeon's true
position *now* from the last few seconds of received samples: a linear filter whose
taps are fitted offline, by ridge regression in closed form, on episodes of training
seeds (< 10 000), with the regularisation and the tap layout chosen on validation
seeds (also < 10 000). It is the best *linear* predictor of that form (a Wiener
filter estimated from data), learned-free: no policy, no gradient steps.

The features are shift-invariant: the received samples ``r[k - lag]`` minus the
newest ``r[k]``, and the target is ``x[k] - r[k]``; so a prediction does not depend on
where in the travel the motion happens. Before an episode has ``max(lags)`` periods of
history the missing samples are the first received one (as the env pads its own
reference history).

The fitted coefficients are committed, one JSON file per (reference, latency), in
``baselines/data/`` with the seeds, latency, reference, env settings and tap layout
they were fitted on. Refit them with::

    python -m baselines.ridge --fit --latency-ms 0 100 250 500 --reference surgeon
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn, Protocol

import numpy as np

from baselines.base import Controller, as_batch, episode_starts
from telesurg_env.command import episode_command_trace
from telesurg_env.config import AxisConfig
from telesurg_env.io import check_writable
from telesurg_env.observation import ERROR, MM_PER_M, POSITION_BOUND_MM, REFERENCE
from telesurg_env.references import REFERENCES

__all__ = [
    "FIT_ENV",
    "TRAINING_SEED_LIMIT",
    "LagPredictiveController",
    "LagPredictor",
    "RidgeFit",
    "RidgePredictiveController",
    "RidgePredictor",
    "check_refit_args",
    "check_training_seeds",
    "existing_fit",
    "fit_ridge",
    "fitted_path",
    "geometric_lags",
    "load_predictor",
    "predictor_path",
    "received_traces",
    "refit_parser",
    "refit_paths",
]

#: Training seeds are below this (the leaderboard evaluates on 20 000+, agents
#: validate during training on 10 000+).
TRAINING_SEED_LIMIT = 10_000
#: The env settings the committed predictors are fitted on: the leaderboard's z axis
#: with the paper's IR camera and its noise.
FIT_ENV: dict[str, Any] = {"axis": "z", "ir_camera": "paper", "ir_noise": True}
#: Tap layouts tried on the validation seeds: (history window in s, number of taps).
LAYOUTS: tuple[tuple[float, int], ...] = ((1.5, 40), (3.0, 40), (6.0, 50))
#: Ridge penalties tried, relative to the mean feature power (scale-free).
RELATIVE_ALPHAS = tuple(float(a) for a in np.logspace(-7, 0, 15))
_DATA = "data"


def geometric_lags(window_s: float, n_taps: int, dt: float) -> tuple[int, ...]:
    """Tap lags (control periods) spaced geometrically from 1 to ``window_s / dt``:
    dense where the recent past matters, sparse far back. Duplicates after rounding
    are dropped, so there may be fewer than ``n_taps``."""
    if not window_s >= 2 * dt or not n_taps >= 2:
        raise ValueError(
            f"need window_s >= 2 dt and n_taps >= 2, got window_s={window_s!r}, "
            f"n_taps={n_taps!r}, dt={dt!r}"
        )
    top = int(round(window_s / dt))
    return tuple(sorted({int(round(v)) for v in np.geomspace(1, top, n_taps)}))


def _features(received_mm: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """``Z[k, j] = r[k - lags[j]] - r[k]``, the history padded with ``r[0]``."""
    r = np.asarray(received_mm, dtype=np.float64)
    top = int(lags.max())
    padded = np.concatenate([np.full(top, r[0]), r])
    k = np.arange(r.size)
    return padded[top + k[:, None] - lags[None, :]] - r[:, None]


@dataclass(frozen=True)
class RidgeFit:
    """Where a predictor's coefficients came from (stored beside them)."""

    reference: Any
    latency_ms: float
    dt: float
    env_kwargs: dict[str, Any]
    train_seeds: tuple[int, ...]
    validation_seeds: tuple[int, ...]
    duration_s: float
    validation_rms_mm: float
    alpha_grid: tuple[float, ...] = ()
    layouts_tried: tuple[tuple[float, int], ...] = ()
    notes: str = ""


@dataclass
class RidgePredictor:
    """``x_hat[k] = r[k] + sum_j w_j (r[k - lags_j] - r[k])`` (all in mm).

    scikit-learn style: ``__init__`` stores the tap layout and penalty; :meth:`fit`
    sets ``coef_`` (and ``fit_`` with the provenance when fitted by :func:`fit_ridge`).

    Parameters
    ----------
    lags : sequence of int
        Tap lags in control periods (>= 1).
    alpha : float
        Ridge penalty on ``w`` (mm^2 per sample), >= 0.
    """

    lags: tuple[int, ...]
    alpha: float = 0.0
    coef_: np.ndarray | None = field(default=None, repr=False)
    fit_: RidgeFit | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        lags = tuple(int(v) for v in self.lags)
        if not lags or min(lags) < 1 or len(set(lags)) != len(lags):
            raise ValueError(f"lags must be distinct ints >= 1, got {self.lags!r}")
        self.lags = lags
        if not self.alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha!r}")

    @property
    def max_lag(self) -> int:
        """The oldest sample used (control periods)."""
        return max(self.lags)

    def features(self, received_mm: np.ndarray) -> np.ndarray:
        """The feature matrix of one episode's received samples (mm)."""
        return _features(received_mm, np.asarray(self.lags))

    def gram(
        self, received: Sequence[np.ndarray], surgeon: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, float, int]:
        """``(Z'Z, Z'y, y'y, n)`` summed over episodes (the sufficient statistics)."""
        p = len(self.lags)
        zz, zy, yy, n = np.zeros((p, p)), np.zeros(p), 0.0, 0
        for r, x in zip(received, surgeon, strict=True):
            z = self.features(r)
            y = np.asarray(x, dtype=np.float64) - np.asarray(r, dtype=np.float64)
            zz += z.T @ z
            zy += z.T @ y
            yy += float(y @ y)
            n += y.size
        return zz, zy, yy, n

    def fit(self, received: Sequence[np.ndarray], surgeon: Sequence[np.ndarray]) -> RidgePredictor:
        """Fit on episodes: ``received`` and ``surgeon`` (true) positions in mm, one
        array per episode at the control instants."""
        zz, zy, _, n = self.gram(received, surgeon)
        self.coef_ = _solve(zz, zy, n, self.alpha)
        return self

    @property
    def fit_dt(self) -> float | None:
        """The control period (s) of the fit (None when fitted without provenance)."""
        return None if self.fit_ is None else self.fit_.dt

    def offset(self, z: np.ndarray) -> np.ndarray:
        """``x_hat - r`` (mm) for feature rows ``z``: the linear map ``z @ coef_``."""
        if self.coef_ is None:
            raise RuntimeError("RidgePredictor is not fitted: call fit() or load_predictor()")
        return np.asarray(z, dtype=np.float64) @ self.coef_

    def predict(self, received_mm: np.ndarray) -> np.ndarray:
        """The predicted true position (mm) at every instant of one episode (causal:
        each uses only samples received up to it)."""
        r = np.asarray(received_mm, dtype=np.float64)
        return r + self.offset(self.features(r))

    def score(self, received: Sequence[np.ndarray], surgeon: Sequence[np.ndarray]) -> float:
        """RMS prediction error (mm) pooled over the episodes."""
        e = np.concatenate(
            [np.asarray(x) - self.predict(r) for r, x in zip(received, surgeon, strict=True)]
        )
        return float(np.sqrt(np.mean(e * e)))

    # ------------------------------------------------------------ storage
    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict of the layout, the coefficients and their provenance."""
        if self.coef_ is None:
            raise RuntimeError("RidgePredictor is not fitted: nothing to save")
        out: dict[str, Any] = {
            "format": "telesurg-ridge-predictor/1",
            "lags_periods": list(self.lags),
            "alpha_mm2": self.alpha,
            "coef": [float(c) for c in self.coef_],
        }
        if self.fit_ is not None:
            fit = self.fit_
            out["fit"] = {
                "reference": fit.reference,
                "latency_ms": fit.latency_ms,
                "dt_s": fit.dt,
                "env_kwargs": fit.env_kwargs,
                "duration_s": fit.duration_s,
                "validation_rms_mm": fit.validation_rms_mm,
                "alpha_grid_mm2": list(fit.alpha_grid),
                "layouts_tried": [list(v) for v in fit.layouts_tried],
                "train_seeds": list(fit.train_seeds),
                "validation_seeds": list(fit.validation_seeds),
                "notes": fit.notes,
            }
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RidgePredictor:
        """The inverse of :meth:`to_json`."""
        if data.get("format") != "telesurg-ridge-predictor/1":
            raise ValueError(f"not a ridge predictor file (format {data.get('format')!r})")
        pred = cls(tuple(data["lags_periods"]), float(data["alpha_mm2"]))
        coef = np.asarray(data["coef"], dtype=np.float64)
        if coef.shape != (len(pred.lags),):
            raise ValueError(f"{coef.size} coefficients for {len(pred.lags)} lags")
        pred.coef_ = coef
        fit = data.get("fit")
        if fit is not None:
            pred.fit_ = RidgeFit(
                reference=fit["reference"],
                latency_ms=float(fit["latency_ms"]),
                dt=float(fit["dt_s"]),
                env_kwargs=dict(fit["env_kwargs"]),
                train_seeds=tuple(int(s) for s in fit["train_seeds"]),
                validation_seeds=tuple(int(s) for s in fit["validation_seeds"]),
                duration_s=float(fit["duration_s"]),
                validation_rms_mm=float(fit["validation_rms_mm"]),
                alpha_grid=tuple(fit.get("alpha_grid_mm2", ())),
                layouts_tried=tuple(tuple(v) for v in fit.get("layouts_tried", ())),
                notes=str(fit.get("notes", "")),
            )
        return pred

    @property
    def fitted_seeds(self) -> frozenset[int]:
        """Every seed the fit has seen (training and validation)."""
        if self.fit_ is None:
            return frozenset()
        return frozenset(self.fit_.train_seeds) | frozenset(self.fit_.validation_seeds)


def _solve(zz: np.ndarray, zy: np.ndarray, n: int, alpha: float) -> np.ndarray:
    p = zz.shape[0]
    return np.linalg.solve(zz / n + alpha * np.eye(p), zy / n)


def _mse(w: np.ndarray, zz: np.ndarray, zy: np.ndarray, yy: float, n: int) -> float:
    return float((yy - 2.0 * w @ zy + w @ zz @ w) / n)


def received_traces(
    seeds: Sequence[int], duration_s: float, **env_kwargs: Any
) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """The received reference (as the controller observes it, float32 mm) and the
    surgeon's true position (mm) of each seed's episode, and the control period.

    ``env_kwargs`` are the env's (``reference``, ``command_latency_s``, ``axis``,
    ``ir_camera``, ...); the traces are the ones ``reset(seed=s)`` draws.
    """
    cfg = AxisConfig(**env_kwargs)
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    n = max(1, int(round(duration_s / cfg.dt)))
    rec, true = [], []
    for s in seeds:
        tr = episode_command_trace(cfg, int(s), n)
        # What the env's observation carries (entry 1, float32 mm).
        rec.append(
            np.clip(tr.received_m * MM_PER_M, -POSITION_BOUND_MM, POSITION_BOUND_MM)
            .astype(np.float32)
            .astype(float)
        )
        true.append(tr.surgeon_m * MM_PER_M)
    return rec, true, cfg.dt


def check_training_seeds(name: str, seeds: Sequence[int]) -> tuple[int, ...]:
    """``seeds`` as a tuple of ints, all training seeds in ``[0, TRAINING_SEED_LIMIT)``
    (so never the leaderboard's evaluation seeds); a one-line error naming ``name``
    otherwise."""
    out = tuple(int(s) for s in seeds)
    if not out:
        raise ValueError(f"{name} must not be empty")
    bad = [s for s in out if not 0 <= s < TRAINING_SEED_LIMIT]
    if bad:
        raise ValueError(
            f"{name} must be training seeds in [0, {TRAINING_SEED_LIMIT}), got e.g. {bad[0]}"
        )
    return out


def fit_ridge(
    *,
    latency_ms: float,
    reference: Any = "surgeon",
    train_seeds: Sequence[int] = range(0, 300),
    validation_seeds: Sequence[int] = range(300, 400),
    duration_s: float = 10.0,
    layouts: Sequence[tuple[float, int]] = LAYOUTS,
    relative_alphas: Sequence[float] = RELATIVE_ALPHAS,
    env_kwargs: dict[str, Any] | None = None,
) -> RidgePredictor:
    """Fit the predictor for one latency: choose the tap layout and penalty on
    ``validation_seeds`` (fitting on ``train_seeds``), then refit on both.

    Parameters
    ----------
    latency_ms : float
        The command latency (ms), in [0, 10 000].
    reference : str or dict
        The reference spec the episodes draw (default the minimum-jerk surgeon).
    train_seeds, validation_seeds : sequence of int
        Disjoint training seeds, all in [0, 10 000).
    duration_s : float
        Episode length (s).
    layouts : sequence of (window_s, n_taps)
        Tap layouts to try (:func:`geometric_lags`).
    relative_alphas : sequence of float
        Penalties to try, in units of the mean feature power.
    env_kwargs : dict, optional
        Env settings (default :data:`FIT_ENV`).
    """
    if not 0 <= latency_ms <= 10_000:
        raise ValueError(f"latency_ms must be in [0, 10000], got {latency_ms!r}")
    train = check_training_seeds("train_seeds", train_seeds)
    val = check_training_seeds("validation_seeds", validation_seeds)
    if set(train) & set(val):
        raise ValueError("train_seeds and validation_seeds must be disjoint")
    kw = {**FIT_ENV, **(env_kwargs or {})}
    kw.update(reference=reference, command_latency_s=latency_ms / 1000.0)
    r_tr, x_tr, dt = received_traces(train, duration_s, **kw)
    r_va, x_va, _ = received_traces(val, duration_s, **kw)
    best: tuple[float, tuple[int, ...], float] | None = None
    tried: list[tuple[float, int]] = []
    for window_s, n_taps in layouts:
        lags = geometric_lags(window_s, n_taps, dt)
        tried.append((float(window_s), int(n_taps)))
        probe = RidgePredictor(lags)
        zz, zy, _, n = probe.gram(r_tr, x_tr)
        vzz, vzy, vyy, vn = probe.gram(r_va, x_va)
        scale = float(np.trace(zz)) / n / len(lags)
        for rel in relative_alphas:
            alpha = rel * scale
            mse = _mse(_solve(zz, zy, n, alpha), vzz, vzy, vyy, vn)
            if best is None or mse < best[0]:
                best = (mse, lags, alpha)
    assert best is not None
    mse, lags, alpha = best
    pred = RidgePredictor(lags, alpha).fit(r_tr + r_va, x_tr + x_va)
    ref_spec = reference if isinstance(reference, (str, dict)) else repr(reference)
    pred.fit_ = RidgeFit(
        reference=ref_spec,
        latency_ms=float(latency_ms),
        dt=dt,
        env_kwargs={k: v for k, v in kw.items() if k not in ("reference", "command_latency_s")},
        train_seeds=train,
        validation_seeds=val,
        duration_s=float(duration_s),
        validation_rms_mm=math.sqrt(mse),
        alpha_grid=tuple(float(a) for a in relative_alphas),
        layouts_tried=tuple(tried),
        notes=(
            "layout and alpha chosen on validation_seeds (fitted on train_seeds), then "
            "refitted on both; alpha_grid is relative to the mean feature power"
        ),
    )
    return pred


def fitted_path(kind: str, suffix: str, reference: str, latency_ms: float) -> Path:
    """Where a committed predictor of ``kind`` (``"ridge"``, ``"mlp"``) for
    ``reference`` at ``latency_ms`` lives (package data, ``baselines/data``)."""
    ms = float(latency_ms)
    tag = f"{int(ms)}" if ms.is_integer() else f"{ms:g}".replace(".", "p")
    return Path(str(resources.files("baselines") / _DATA / f"{kind}_{reference}_L{tag}{suffix}"))


def existing_fit(
    kind: str, suffix: str, module: str, reference: str, latency_ms: float, label: str = ""
) -> Path:
    """:func:`fitted_path`, or a one-line error naming the fits there are and the
    command (``python -m module``) that makes the missing one (``label``: the
    predictor's name in it, ``kind`` by default)."""
    path = fitted_path(kind, suffix, reference, latency_ms)
    if not path.is_file():
        have = sorted(p.name for p in path.parent.glob(f"{kind}_*{suffix}"))
        raise ValueError(
            f"no {label or kind} predictor fitted for reference={reference!r} at latency "
            f"{latency_ms:g} ms (have: {', '.join(have) or 'none'}); fit one with "
            f"`python -m {module} --fit --latency-ms {latency_ms:g} --reference {reference}`"
        )
    return path


def predictor_path(reference: str, latency_ms: float) -> Path:
    """Where the committed predictor for ``reference`` at ``latency_ms`` lives."""
    return fitted_path("ridge", ".json", reference, latency_ms)


def load_predictor(latency_ms: float, reference: str = "surgeon") -> RidgePredictor:
    """The committed predictor fitted for ``reference`` at ``latency_ms``."""
    path = existing_fit("ridge", ".json", "baselines.ridge", reference, latency_ms)
    return RidgePredictor.from_json(json.loads(path.read_text()))


class LagPredictor(Protocol):
    """A predictor of the surgeon's position now from shift-invariant lag features:
    ``x_hat[k] = r[k] + offset(Z[k])`` with ``Z[k, j] = r[k - lags[j]] - r[k]`` (mm).
    :class:`RidgePredictor` (``offset`` linear) and
    :class:`baselines.learned_predictor.MLPPredictor` (a network) both are one."""

    @property
    def lags(self) -> tuple[int, ...]:
        """Tap lags in control periods (>= 1)."""
        ...

    @property
    def max_lag(self) -> int:
        """The oldest sample used (control periods)."""
        ...

    @property
    def fit_dt(self) -> float | None:
        """The control period (s) the predictor was fitted at (None: unknown)."""
        ...

    def offset(self, z: np.ndarray) -> np.ndarray:
        """``x_hat - r`` (mm) for feature rows ``z`` (n, len(lags))."""
        ...


class LagPredictiveController:
    """``inner`` fed a :class:`LagPredictor`'s estimate of the surgeon's position now.

    Keeps its own history of the received reference (obs entry 1) and hands ``inner``
    an observation whose reference and error (entries 1 and 2) are the predicted ones,
    as :class:`~baselines.predictive.PredictiveController` does with its straight line.
    The ridge and the learned predictor go through this one code path; only
    ``predictor.offset`` differs.

    Parameters
    ----------
    inner : Controller
        The tracking controller (a single-axis env's observation layout).
    predictor : LagPredictor
        A fitted predictor; its lags are in periods of ``dt``.
    dt : float
        Control period (s); must be the one the predictor was fitted at.
    """

    def __init__(self, inner: Controller, predictor: LagPredictor, *, dt: float) -> None:
        fit_dt = predictor.fit_dt
        if fit_dt is not None and not math.isclose(fit_dt, dt, rel_tol=1e-9):
            raise ValueError(f"dt must be the predictor's control period {fit_dt} s, got {dt!r}")
        self.inner = inner
        self.predictor = predictor
        self._lags = np.asarray(predictor.lags)
        self._buf: np.ndarray | None = None  # (n_envs, max_lag + 1), newest last

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        obs2, single = as_batch(observation, copy=True)
        n_envs = obs2.shape[0]
        width = self.predictor.max_lag + 1
        starts = episode_starts(episode_start, n_envs)
        r = obs2[:, REFERENCE]
        if self._buf is None or self._buf.shape[0] != n_envs:
            self._buf = np.repeat(r[:, None], width, axis=1)
        else:
            self._buf[:, :-1] = self._buf[:, 1:]
            self._buf[:, -1] = r
            self._buf[starts] = r[starts, None]
        past = self._buf[:, width - 1 - self._lags]
        ahead = self.predictor.offset(past - r[:, None])
        obs2[:, REFERENCE] += ahead
        obs2[:, ERROR] += ahead
        return self.inner.predict(obs2[0] if single else obs2, state, episode_start, deterministic)


class RidgePredictiveController(LagPredictiveController):
    """:class:`LagPredictiveController` with a fitted :class:`RidgePredictor` (the
    linear offset ``Z @ coef_``).

    Parameters
    ----------
    inner : Controller
        The tracking controller (a single-axis env's observation layout).
    predictor : RidgePredictor
        A fitted predictor; its lags are in periods of ``dt``.
    dt : float
        Control period (s); must be the one the predictor was fitted at.
    """

    predictor: RidgePredictor

    def __init__(self, inner: Controller, predictor: RidgePredictor, *, dt: float) -> None:
        if predictor.coef_ is None:
            raise ValueError("predictor must be fitted (see baselines.ridge.load_predictor)")
        super().__init__(inner, predictor, dt=dt)


def parse_training_seeds(text: str) -> range:
    """``START:STOP`` on the command line: training seeds, under
    :data:`TRAINING_SEED_LIMIT` (the ridge's and the network's fit CLIs)."""
    try:
        lo, hi = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be START:STOP, got {text!r}") from None
    if not 0 <= lo < hi <= TRAINING_SEED_LIMIT:
        raise argparse.ArgumentTypeError(
            f"seeds must be START:STOP with 0 <= START < STOP <= {TRAINING_SEED_LIMIT}, "
            f"got {text!r}"
        )
    return range(lo, hi)


class _OneLineErrors(argparse.ArgumentParser):
    """Bad input ends in one line ``PROG: error: ...`` and exit status 2 (argparse
    prints its usage block first; ``--help`` still shows it)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def refit_parser(
    prog: str, description: str, *, what: str, train: range, validation: range
) -> argparse.ArgumentParser:
    """The options every refit CLI of a committed fit shares (``--fit``,
    ``--latency-ms``, ``--reference``, the seed ranges, ``--duration-s``, ``--out``)."""
    ap = _OneLineErrors(prog=prog, description=description)
    ap.add_argument("--fit", action="store_true", help=f"fit and write {what}")
    ap.add_argument(
        "--latency-ms", type=float, nargs="+", default=[0, 100, 250, 500], help="latencies (ms)"
    )
    ap.add_argument(
        "--reference",
        default="surgeon",
        choices=sorted(REFERENCES),
        help="reference kind (default surgeon)",
    )
    ap.add_argument(
        "--train-seeds",
        type=parse_training_seeds,
        default=train,
        help=f"START:STOP ({train.start}:{train.stop})",
    )
    ap.add_argument(
        "--validation-seeds",
        type=parse_training_seeds,
        default=validation,
        help=f"START:STOP ({validation.start}:{validation.stop}), disjoint from the training seeds",
    )
    ap.add_argument("--duration-s", type=float, default=10.0, help="episode length (s)")
    ap.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default: the package's baselines/data)",
    )
    return ap


def check_refit_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The checks of :func:`refit_parser`'s options (``ap.error`` naming the option)."""
    if not args.fit:
        ap.error("nothing to do: pass --fit")
    if not args.duration_s > 0:
        ap.error(f"--duration-s must be > 0, got {args.duration_s:g}")
    if set(args.train_seeds) & set(args.validation_seeds):
        ap.error("--train-seeds and --validation-seeds must be disjoint")


def refit_paths(
    ap: argparse.ArgumentParser,
    path_of: Callable[[str, float], Path],
    reference: str,
    latencies_ms: Sequence[float],
    out: Path | None,
) -> list[Path]:
    """Where a refit CLI writes each latency's fit (``path_of``'s committed path, or its
    name in ``out``), each checked writable before the first fit starts (``ap.error``
    naming ``--out`` otherwise)."""
    paths = []
    for lat in latencies_ms:
        path = path_of(reference, lat)
        if out is not None:
            path = out / path.name
        try:
            check_writable(path, "--out", directory=False)
        except ValueError as err:
            ap.error(str(err))
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m baselines.ridge --fit ...``: refit and write the committed predictors."""
    ap = refit_parser(
        "python -m baselines.ridge",
        "Fit the ridge (Wiener) predictor of the surgeon's position across the command "
        "latency, on training seeds only, and write it as JSON.",
        what="the predictors",
        train=range(0, 300),
        validation=range(300, 400),
    )
    args = ap.parse_args(argv)
    check_refit_args(ap, args)
    for lat in args.latency_ms:
        if not 0 <= lat <= 10_000:
            ap.error(f"--latency-ms must be in [0, 10000], got {lat:g}")
    paths = refit_paths(ap, predictor_path, args.reference, args.latency_ms, args.out)
    for lat, path in zip(args.latency_ms, paths, strict=True):
        pred = fit_ridge(
            latency_ms=lat,
            reference=args.reference,
            train_seeds=args.train_seeds,
            validation_seeds=args.validation_seeds,
            duration_s=args.duration_s,
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(pred.to_json(), indent=1) + "\n")
        assert pred.fit_ is not None
        print(
            f"{path}: {len(pred.lags)} taps over {pred.max_lag * pred.fit_.dt:g} s, "
            f"alpha {pred.alpha:.3g} mm^2, validation RMS {pred.fit_.validation_rms_mm:.3f} mm"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
