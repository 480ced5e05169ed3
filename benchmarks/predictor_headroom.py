"""How much a nonlinear predictor could gain over the ridge one, on the same inputs.

The ridge predictor (:mod:`baselines.ridge`) is the best *linear* estimate of the
surgeon's position now from the received history. This benchmark fits a small neural
network (two hidden layers) on exactly the ridge's features (``r[k - lag] - r[k]`` at its
committed lags) and target (``x[k] - r[k]``), on training seeds, and scores both on the
leaderboard's held-out seeds (20 000+). The gap says whether the inputs a learned
controller sees hold more than the linear predictor extracts: it is the headroom a
learned controller has on ``ridge_lqi_brake``, not a controller itself.

    python benchmarks/predictor_headroom.py --json docs/predictor_headroom.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from baselines.ridge import FIT_ENV, load_predictor, received_traces

#: The leaderboard's evaluation seeds start here (telesurg.leaderboard.EVAL_SEED_BASE).
EVAL_SEED_BASE = 20_000


def headroom(
    latency_ms: int,
    *,
    n_train: int = 400,
    n_eval: int = 40,
    epochs: int = 8,
    hidden: int = 128,
    seed: int = 0,
) -> dict[str, Any]:
    """Prediction RMS (mm) of the committed ridge predictor and of a network fitted on
    its features, on ``n_eval`` held-out seeds; training seeds ``0 .. n_train - 1``."""
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    kw = {**FIT_ENV, "reference": "surgeon", "command_latency_s": latency_ms / 1000.0}
    pred = load_predictor(latency_ms)
    r_tr, x_tr, _ = received_traces(range(n_train), 10.0, **kw)
    r_ev, x_ev, _ = received_traces(range(EVAL_SEED_BASE, EVAL_SEED_BASE + n_eval), 10.0, **kw)

    def stack(rs: list[np.ndarray], xs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        z = np.concatenate([pred.features(r) for r in rs])
        y = np.concatenate([x - r for r, x in zip(rs, xs, strict=True)])
        return z, y

    z_tr, y_tr = stack(r_tr, x_tr)
    z_ev, y_ev = stack(r_ev, x_ev)
    ridge_ev = np.concatenate([pred.predict(r) - r for r in r_ev])
    z_sd = z_tr.std(axis=0) + 1e-6
    y_sd = float(y_tr.std())
    x = torch.tensor(z_tr / z_sd, dtype=torch.float32)
    y = torch.tensor(y_tr / y_sd, dtype=torch.float32)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(hidden, hidden),
        torch.nn.ReLU(),
        torch.nn.Linear(hidden, 1),
    )
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    t0 = time.perf_counter()
    for _ in range(epochs):
        perm = torch.randperm(x.shape[0])
        for i in range(0, x.shape[0], 512):
            idx = perm[i : i + 512]
            loss = ((net(x[idx]).squeeze(-1) - y[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        net_ev = net(torch.tensor(z_ev / z_sd, dtype=torch.float32)).squeeze(-1).numpy() * y_sd
    ridge_rms = float(np.sqrt(np.mean((ridge_ev - y_ev) ** 2)))
    net_rms = float(np.sqrt(np.mean((net_ev - y_ev) ** 2)))
    return {
        "latency_ms": latency_ms,
        "ridge_prediction_rms_mm": ridge_rms,
        "network_prediction_rms_mm": net_rms,
        "network_vs_ridge_pct": 100.0 * (net_rms / ridge_rms - 1.0),
        "train_seeds": [0, n_train - 1],
        "eval_seeds": [EVAL_SEED_BASE, EVAL_SEED_BASE + n_eval - 1],
        "epochs": epochs,
        "hidden": [hidden, hidden],
        "fit_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    """Print (and optionally save) the headroom at each latency."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--latency-ms", type=int, nargs="+", default=[250, 500])
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)
    rows = [headroom(lat) for lat in args.latency_ms]
    for r in rows:
        print(
            f"{r['latency_ms']} ms: ridge {r['ridge_prediction_rms_mm']:.2f} mm, network "
            f"{r['network_prediction_rms_mm']:.2f} mm ({r['network_vs_ridge_pct']:+.1f} %)"
        )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
