"""A learned (supervised) predictor of the surgeon's position across the latency.

:class:`MLPPredictor` is a small neural network (two ReLU layers of 128) on exactly the
ridge predictor's inputs and target (:mod:`baselines.ridge`): the shift-invariant
features ``r[k - lag] - r[k]`` at the committed ridge's lags for the same latency, and
``x[k] - r[k]``, the surgeon's true position minus the newest received sample. It is
fitted offline by supervised regression (Adam on the mean squared error, torch) on
training seeds only (< 10 000; the leaderboard evaluates on 20 000+). No reward and no
policy: the controller it feeds, ``mlp_lqi_brake``, is ``ridge_lqi_brake`` with this
network in place of the ridge's linear map (same
:class:`~baselines.ridge.LagPredictiveController`, LQI and brake).

The fitted weights are committed, one ``.npz`` per (reference, latency), in
``baselines/data/`` (``mlp_<reference>_L<ms>.npz``) with the seeds, recipe and scores
they were fitted with; running the controller needs numpy only (the forward pass is
numpy's, in float64, on the stored float32 weights). Refit them with::

    python -m baselines.learned_predictor --fit --latency-ms 0 100 250 500

``benchmarks/predictor_headroom.py`` scores the same fit on held-out seeds.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.ridge import (
    FIT_ENV,
    _features,
    check_refit_args,
    check_training_seeds,
    existing_fit,
    fitted_path,
    load_predictor,
    predictor_path,
    received_traces,
    refit_parser,
    refit_paths,
)

__all__ = [
    "FORMAT",
    "MLPFit",
    "MLPPredictor",
    "fit_mlp",
    "load_mlp_predictor",
    "mlp_path",
]

#: The file format tag stored in every committed fit.
FORMAT = "telesurg-mlp-predictor/1"
_DATA = "data"
#: Guards the feature scale of a constant feature (mm).
_SCALE_FLOOR_MM = 1e-6


@dataclass(frozen=True)
class MLPFit:
    """Where a network's weights came from (stored beside them)."""

    reference: Any
    latency_ms: float
    dt: float
    env_kwargs: dict[str, Any]
    train_seeds: tuple[int, ...]
    validation_seeds: tuple[int, ...]
    duration_s: float
    epochs: int
    batch_size: int
    learning_rate: float
    torch_seed: int
    ridge_file_sha256: str
    validation_rms_mm: float
    ridge_validation_rms_mm: float
    fit_s: float
    command: str = ""


@dataclass
class MLPPredictor:
    """``x_hat[k] = r[k] + y_scale * f((Z[k] / z_scale))`` with ``f`` a ReLU network.

    ``Z[k, j] = r[k - lags_j] - r[k]`` (mm), the ridge predictor's features. The
    fitted attributes (``weights_``, ``biases_``, ``z_scale_``, ``y_scale_``) are set by
    :func:`fit_mlp` or :meth:`load`; ``fit_`` holds the provenance.

    Parameters
    ----------
    lags : sequence of int
        Tap lags in control periods (>= 1, distinct).
    hidden : sequence of int
        Widths of the hidden ReLU layers (default two of 128; empty: a linear map).
    """

    lags: tuple[int, ...]
    hidden: tuple[int, ...] = (128, 128)
    weights_: list[np.ndarray] | None = field(default=None, repr=False)
    biases_: list[np.ndarray] | None = field(default=None, repr=False)
    z_scale_: np.ndarray | None = field(default=None, repr=False)
    y_scale_: float | None = field(default=None, repr=False)
    fit_: MLPFit | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        lags = tuple(int(v) for v in self.lags)
        if not lags or min(lags) < 1 or len(set(lags)) != len(lags):
            raise ValueError(f"lags must be distinct ints >= 1, got {self.lags!r}")
        self.lags = lags
        hidden = tuple(int(v) for v in self.hidden)
        if any(h < 1 for h in hidden):
            raise ValueError(f"hidden widths must be >= 1, got {self.hidden!r}")
        self.hidden = hidden

    @property
    def max_lag(self) -> int:
        """The oldest sample used (control periods)."""
        return max(self.lags)

    @property
    def fit_dt(self) -> float | None:
        """The control period (s) of the fit (None when set without provenance)."""
        return None if self.fit_ is None else self.fit_.dt

    def features(self, received_mm: np.ndarray) -> np.ndarray:
        """The feature matrix of one episode's received samples (mm), the ridge's."""
        return _features(received_mm, np.asarray(self.lags))

    def set_weights(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        z_scale: np.ndarray,
        y_scale: float,
    ) -> MLPPredictor:
        """Install the network: layer ``i`` maps ``h -> h @ weights[i] + biases[i]``
        (ReLU between layers, none after the last); inputs are ``Z / z_scale``, the
        output is multiplied by ``y_scale`` (mm)."""
        w = [np.asarray(a, dtype=np.float64) for a in weights]
        b = [np.asarray(a, dtype=np.float64).reshape(-1) for a in biases]
        widths = [len(self.lags), *self.hidden, 1]
        if len(w) != len(widths) - 1 or len(b) != len(w):
            raise ValueError(
                f"need {len(widths) - 1} layers for hidden={self.hidden}, got {len(w)} weights "
                f"and {len(b)} biases"
            )
        for i, (wi, bi) in enumerate(zip(w, b, strict=True)):
            if wi.shape != (widths[i], widths[i + 1]) or bi.shape != (widths[i + 1],):
                raise ValueError(
                    f"layer {i}: weights must be {(widths[i], widths[i + 1])} and biases "
                    f"({widths[i + 1]},), got {wi.shape} and {bi.shape}"
                )
        zs = np.asarray(z_scale, dtype=np.float64).reshape(-1)
        if zs.shape != (len(self.lags),) or not np.all(zs > 0):
            raise ValueError(f"z_scale must be {len(self.lags)} values > 0, got {zs.shape}")
        if not (math.isfinite(y_scale) and y_scale > 0):
            raise ValueError(f"y_scale must be finite and > 0, got {y_scale!r}")
        self.weights_, self.biases_, self.z_scale_, self.y_scale_ = w, b, zs, float(y_scale)
        return self

    def offset(self, z: np.ndarray) -> np.ndarray:
        """``x_hat - r`` (mm) for feature rows ``z`` (n, len(lags)): the network."""
        if self.weights_ is None or self.biases_ is None or self.z_scale_ is None:
            raise RuntimeError("MLPPredictor is not fitted: call fit_mlp() or load_mlp_predictor()")
        h = np.asarray(z, dtype=np.float64) / self.z_scale_
        last = len(self.weights_) - 1
        for i, (w, b) in enumerate(zip(self.weights_, self.biases_, strict=True)):
            h = h @ w + b
            if i < last:
                h = np.maximum(h, 0.0)
        assert self.y_scale_ is not None
        return h[..., 0] * self.y_scale_

    def predict(self, received_mm: np.ndarray) -> np.ndarray:
        """The predicted true position (mm) at every instant of one episode (causal)."""
        r = np.asarray(received_mm, dtype=np.float64)
        return r + self.offset(self.features(r))

    def score(self, received: Sequence[np.ndarray], surgeon: Sequence[np.ndarray]) -> float:
        """RMS prediction error (mm) pooled over the episodes."""
        e = np.concatenate(
            [np.asarray(x) - self.predict(r) for r, x in zip(received, surgeon, strict=True)]
        )
        return float(np.sqrt(np.mean(e * e)))

    @property
    def fitted_seeds(self) -> frozenset[int]:
        """Every seed the fit has seen (training and validation)."""
        if self.fit_ is None:
            return frozenset()
        return frozenset(self.fit_.train_seeds) | frozenset(self.fit_.validation_seeds)

    # ------------------------------------------------------------ storage
    def save(self, path: Path) -> None:
        """Write the layout, the float32 weights and the provenance to ``path`` (.npz)."""
        if self.weights_ is None or self.biases_ is None or self.z_scale_ is None:
            raise RuntimeError("MLPPredictor is not fitted: nothing to save")
        meta: dict[str, Any] = {
            "format": FORMAT,
            "lags_periods": list(self.lags),
            "hidden": list(self.hidden),
            "y_scale_mm": self.y_scale_,
        }
        if self.fit_ is not None:
            f = self.fit_
            meta["fit"] = {
                **{k: getattr(f, k) for k in f.__dataclass_fields__},
                "train_seeds": list(f.train_seeds),
                "validation_seeds": list(f.validation_seeds),
            }
        arrays: dict[str, np.ndarray] = {
            "meta": np.array(json.dumps(meta, sort_keys=True)),
            "z_scale_mm": self.z_scale_.astype(np.float64),
        }
        for i, (w, b) in enumerate(zip(self.weights_, self.biases_, strict=True)):
            arrays[f"w{i}"] = w.astype(np.float32)
            arrays[f"b{i}"] = b.astype(np.float32)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as fh:
            np.savez_compressed(fh, **arrays)

    @classmethod
    def load(cls, path: Path) -> MLPPredictor:
        """The inverse of :meth:`save` (no pickle)."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != FORMAT:
                raise ValueError(
                    f"{path}: not an MLP predictor file (format {meta.get('format')!r})"
                )
            pred = cls(tuple(meta["lags_periods"]), tuple(meta["hidden"]))
            n = len(pred.hidden) + 1
            pred.set_weights(
                [data[f"w{i}"] for i in range(n)],
                [data[f"b{i}"] for i in range(n)],
                data["z_scale_mm"],
                float(meta["y_scale_mm"]),
            )
        fit = meta.get("fit")
        if fit is not None:
            fit = dict(fit)
            fit["train_seeds"] = tuple(int(s) for s in fit["train_seeds"])
            fit["validation_seeds"] = tuple(int(s) for s in fit["validation_seeds"])
            pred.fit_ = MLPFit(**fit)
        return pred


def _stack(
    pred: MLPPredictor, received: Sequence[np.ndarray], surgeon: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    z = np.concatenate([pred.features(r) for r in received])
    y = np.concatenate(
        [np.asarray(x) - np.asarray(r) for r, x in zip(received, surgeon, strict=True)]
    )
    return z, y


def fit_mlp(
    *,
    latency_ms: float,
    reference: str = "surgeon",
    train_seeds: Sequence[int] = range(0, 400),
    validation_seeds: Sequence[int] = range(400, 450),
    duration_s: float = 10.0,
    hidden: Sequence[int] = (128, 128),
    epochs: int = 8,
    batch_size: int = 512,
    learning_rate: float = 1e-3,
    torch_seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    command: str = "",
) -> MLPPredictor:
    """Fit the network for one latency on ``train_seeds`` by supervised regression.

    The lags are the committed ridge predictor's at the same (reference, latency), so
    the network sees exactly the ridge's inputs. The recipe: features scaled by their
    standard deviation on the training set, target by its own; Adam at
    ``learning_rate`` on the mean squared error, minibatches of ``batch_size`` in a
    fresh random order each epoch, ``epochs`` passes; one torch thread, seeded by
    ``torch_seed`` (so a refit on the same machine and torch gives the same weights).
    ``validation_seeds`` are only scored (network and ridge), never fitted on and never
    used to choose anything.

    Parameters
    ----------
    latency_ms : float
        The command latency (ms); a committed ridge predictor must exist for it.
    reference : str
        The reference kind (default the minimum-jerk surgeon).
    train_seeds, validation_seeds : sequence of int
        Disjoint training seeds, all in [0, 10 000).
    duration_s : float
        Episode length (s), > 0.
    hidden : sequence of int
        Hidden layer widths, each >= 1.
    epochs, batch_size : int
        Passes over the data and minibatch size, each >= 1.
    learning_rate : float
        Adam's step size, > 0.
    torch_seed : int
        Seeds the initial weights and the minibatch order.
    env_kwargs : dict, optional
        Env settings (default :data:`baselines.ridge.FIT_ENV`).
    command : str
        The command line that ran the fit (stored as provenance).
    """
    import torch

    train = check_training_seeds("train_seeds", train_seeds)
    val = check_training_seeds("validation_seeds", validation_seeds)
    if set(train) & set(val):
        raise ValueError("train_seeds and validation_seeds must be disjoint")
    if not duration_s > 0:
        raise ValueError(f"duration_s must be > 0, got {duration_s!r}")
    for name, v in (("epochs", epochs), ("batch_size", batch_size)):
        if not (isinstance(v, int) and v >= 1):
            raise ValueError(f"{name} must be an int >= 1, got {v!r}")
    if not learning_rate > 0:
        raise ValueError(f"learning_rate must be > 0, got {learning_rate!r}")
    ridge = load_predictor(latency_ms, reference)
    kw = {**FIT_ENV, **(env_kwargs or {})}
    kw.update(reference=reference, command_latency_s=latency_ms / 1000.0)
    r_tr, x_tr, dt = received_traces(train, duration_s, **kw)
    r_va, x_va, _ = received_traces(val, duration_s, **kw)
    pred = MLPPredictor(ridge.lags, tuple(hidden))
    z_tr, y_tr = _stack(pred, r_tr, x_tr)
    z_scale = z_tr.std(axis=0) + _SCALE_FLOOR_MM
    y_scale = float(y_tr.std())

    torch.set_num_threads(1)
    torch.manual_seed(torch_seed)
    x = torch.tensor(z_tr / z_scale, dtype=torch.float32)
    y = torch.tensor(y_tr / y_scale, dtype=torch.float32)
    widths = [x.shape[1], *pred.hidden, 1]
    layers: list[torch.nn.Module] = []
    for i in range(len(widths) - 1):
        layers.append(torch.nn.Linear(widths[i], widths[i + 1]))
        if i < len(widths) - 2:
            layers.append(torch.nn.ReLU())
    net = torch.nn.Sequential(*layers)
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
    t0 = time.perf_counter()
    for _ in range(epochs):
        perm = torch.randperm(x.shape[0])
        for i in range(0, x.shape[0], batch_size):
            idx = perm[i : i + batch_size]
            loss = ((net(x[idx]).squeeze(-1) - y[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    fit_s = time.perf_counter() - t0
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    pred.set_weights(
        # Stored (and run) as float32 weights, the precision they were trained in.
        [m.weight.detach().numpy().T.astype(np.float32) for m in linears],
        [m.bias.detach().numpy().astype(np.float32) for m in linears],
        z_scale,
        y_scale,
    )
    pred.fit_ = MLPFit(
        reference=reference,
        latency_ms=float(latency_ms),
        dt=dt,
        env_kwargs={k: v for k, v in kw.items() if k not in ("reference", "command_latency_s")},
        train_seeds=train,
        validation_seeds=val,
        duration_s=float(duration_s),
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=float(learning_rate),
        torch_seed=int(torch_seed),
        ridge_file_sha256=hashlib.sha256(
            predictor_path(reference, latency_ms).read_bytes()
        ).hexdigest(),
        validation_rms_mm=pred.score(r_va, x_va),
        ridge_validation_rms_mm=ridge.score(r_va, x_va),
        fit_s=fit_s,
        command=command,
    )
    return pred


def mlp_path(reference: str, latency_ms: float) -> Path:
    """Where the committed network for ``reference`` at ``latency_ms`` lives."""
    return fitted_path("mlp", ".npz", reference, latency_ms)


def load_mlp_predictor(latency_ms: float, reference: str = "surgeon") -> MLPPredictor:
    """The committed network fitted for ``reference`` at ``latency_ms``."""
    path = existing_fit(
        "mlp", ".npz", "baselines.learned_predictor", reference, latency_ms, label="MLP"
    )
    return MLPPredictor.load(path)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m baselines.learned_predictor --fit ...``: refit the committed networks."""
    ap = refit_parser(
        "python -m baselines.learned_predictor",
        "Fit the learned (MLP) predictor of the surgeon's position across the command latency "
        "by supervised regression, on training seeds only, on the committed ridge "
        "predictor's features, and write it as .npz.",
        what="the networks",
        train=range(0, 400),
        validation=range(400, 450),
    )
    ap.add_argument("--epochs", type=int, default=8, help="passes over the data (8), >= 1")
    ap.add_argument("--torch-seed", type=int, default=0, help="seed of init and order (0)")
    args = ap.parse_args(argv)
    check_refit_args(ap, args)
    for lat in args.latency_ms:
        if not predictor_path(args.reference, lat).is_file():
            ap.error(
                f"--latency-ms {lat:g}: no committed ridge predictor for "
                f"{args.reference!r} at that latency (fit it first with python -m baselines.ridge)"
            )
    if args.epochs < 1:
        ap.error(f"--epochs must be >= 1, got {args.epochs}")
    lats = " ".join(f"{v:g}" for v in args.latency_ms)
    command = (
        f"python -m baselines.learned_predictor --fit --latency-ms {lats} "
        f"--reference {args.reference} --train-seeds {args.train_seeds.start}:"
        f"{args.train_seeds.stop} --validation-seeds {args.validation_seeds.start}:"
        f"{args.validation_seeds.stop} --epochs {args.epochs} --torch-seed {args.torch_seed} "
        f"--duration-s {args.duration_s:g}"
    )
    paths = refit_paths(ap, mlp_path, args.reference, args.latency_ms, args.out)
    for lat, path in zip(args.latency_ms, paths, strict=True):
        pred = fit_mlp(
            latency_ms=lat,
            reference=args.reference,
            train_seeds=args.train_seeds,
            validation_seeds=args.validation_seeds,
            duration_s=args.duration_s,
            epochs=args.epochs,
            torch_seed=args.torch_seed,
            command=command,
        )
        pred.save(path)
        assert pred.fit_ is not None
        f = pred.fit_
        print(
            f"{path}: validation RMS {f.validation_rms_mm:.3f} mm (ridge "
            f"{f.ridge_validation_rms_mm:.3f} mm) on seeds {f.validation_seeds[0]}-"
            f"{f.validation_seeds[-1]}, fit {f.fit_s:.0f} s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
