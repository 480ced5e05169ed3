"""How much a nonlinear predictor gains over the ridge one, on the same inputs.

The ridge predictor (:mod:`baselines.ridge`) is the best *linear* estimate of the
surgeon's position now from the received history. This benchmark fits the learned
predictor of :mod:`baselines.learned_predictor` (a small network, two hidden layers, on
exactly the ridge's features ``r[k - lag] - r[k]`` at its committed lags and target
``x[k] - r[k]``) on training seeds, with the same function and recipe that made the
committed ``baselines/data/mlp_surgeon_L*.npz``, and scores both on the leaderboard's
held-out seeds (20 000+). The gap says how much more than the linear predictor the
inputs a learned controller sees hold; ``mlp_lqi_brake`` is the controller built on it.

    python benchmarks/predictor_headroom.py --json docs/predictor_headroom.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from baselines.learned_predictor import fit_mlp, load_mlp_predictor, mlp_path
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
    its features (:func:`baselines.learned_predictor.fit_mlp`, training seeds
    ``0 .. n_train - 1``, scored during the fit on the next 50), on ``n_eval`` held-out
    seeds; and of the committed network ``baselines/data/mlp_surgeon_L<ms>.npz``."""
    kw = {**FIT_ENV, "reference": "surgeon", "command_latency_s": latency_ms / 1000.0}
    ridge = load_predictor(latency_ms)
    net = fit_mlp(
        latency_ms=latency_ms,
        train_seeds=range(n_train),
        validation_seeds=range(n_train, n_train + 50),
        hidden=(hidden, hidden),
        epochs=epochs,
        torch_seed=seed,
    )
    assert net.fit_ is not None
    r_ev, x_ev, _ = received_traces(range(EVAL_SEED_BASE, EVAL_SEED_BASE + n_eval), 10.0, **kw)
    ridge_rms = ridge.score(r_ev, x_ev)
    net_rms = net.score(r_ev, x_ev)
    # The committed network (the controller's), when it exists: the same recipe and
    # seeds, so its score should equal the refit's (a check that the fit reproduces).
    committed = (
        load_mlp_predictor(latency_ms).score(r_ev, x_ev)
        if mlp_path("surgeon", latency_ms).is_file()
        else float("nan")
    )
    return {
        "latency_ms": latency_ms,
        "ridge_prediction_rms_mm": ridge_rms,
        "network_prediction_rms_mm": net_rms,
        "network_vs_ridge_pct": 100.0 * (net_rms / ridge_rms - 1.0),
        "committed_network_prediction_rms_mm": committed,
        "train_seeds": [0, n_train - 1],
        "eval_seeds": [EVAL_SEED_BASE, EVAL_SEED_BASE + n_eval - 1],
        "epochs": epochs,
        "hidden": [hidden, hidden],
        "fit_s": net.fit_.fit_s,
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
            f"{r['network_prediction_rms_mm']:.2f} mm ({r['network_vs_ridge_pct']:+.1f} %), "
            f"committed network {r['committed_network_prediction_rms_mm']:.2f} mm"
        )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
