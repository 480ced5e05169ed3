"""The floors of the tracking task and the ridge-fed controllers, per latency, on the
minimum-jerk surgeon and the old sum of sinusoids.

    python benchmarks/floors.py --out docs/floors.json

Evaluation seeds 20 000+ (never fitted on), 10 s episodes, the z axis, the env's
default sensors (the paper's IR camera with noise, single-channel encoder). The
predictor of each row is the committed one fitted on that row's reference. Prints a
Markdown table (the one in ``docs/references.md``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from baselines.registry import make_controller
from baselines.ridge import RidgePredictiveController, load_predictor
from telesurg.evaluate import rollout
from telesurg.floors import Floor, floor_hold, floor_oracle, floor_prediction, scenario_env
from telesurg.metrics import tracking_metrics
from telesurg_env.params import paper_axis

CONTROLLERS = ("pi_ff_brake", "predictive_brake", "ridge_pi_ff_brake", "ridge_lqi_brake")


def controller_rms(name: str, reference: str, latency_ms: int, seeds: range, dur: float) -> Floor:
    """A registry controller's tracking RMS; the ridge ones use ``reference``'s fit."""
    kw = scenario_env(reference=reference, latency_ms=latency_ms)
    rms = []
    for s in seeds:
        ctrl = make_controller(name, paper_axis("z"), dt=0.01, command_latency_s=latency_ms / 1e3)
        inner = getattr(ctrl, "inner", None)
        if isinstance(inner, RidgePredictiveController):
            ctrl.inner = RidgePredictiveController(  # type: ignore[attr-defined]
                inner.inner, load_predictor(latency_ms, reference), dt=0.01
            )
        tr = rollout(ctrl, seed=s, duration_s=dur, **kw)
        rms.append(tracking_metrics(tr["surgeon_position_m"], tr["true_position_m"]).rms_m * 1e3)
    return Floor(name, tuple(rms), tuple(seeds))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/floors.json"))
    ap.add_argument("--n-seeds", type=int, default=10)
    ap.add_argument("--duration-s", type=float, default=10.0)
    args = ap.parse_args()
    if args.n_seeds < 2 or not args.duration_s > 0:
        ap.error("need --n-seeds >= 2 and --duration-s > 0")
    seeds = range(20_000, 20_000 + args.n_seeds)
    dur = args.duration_s
    rows = []
    t0 = time.perf_counter()
    for ref in ("surgeon", "surgeon_sines"):
        oracle = floor_oracle(seeds, duration_s=dur, reference=ref)
        for lat in (100, 250, 500):
            cells = [
                oracle,
                floor_prediction(seeds, duration_s=dur, reference=ref, latency_ms=lat),
                floor_hold(seeds, duration_s=dur, reference=ref, latency_ms=lat),
                *(controller_rms(c, ref, lat, seeds, dur) for c in CONTROLLERS),
            ]
            for f in cells:
                rows.append(
                    {
                        "reference": ref,
                        "latency_ms": lat,
                        "row": f.name,
                        "mean_mm": round(f.mean_mm, 3),
                        "ci95_mm": round(f.ci95_mm, 3),
                        "rms_mm": [round(v, 3) for v in f.rms_mm],
                        "detail": f.detail,
                    }
                )
    out = {
        "command": f"python benchmarks/floors.py --out {args.out}",
        "seeds": list(seeds),
        "duration_s": dur,
        "env": scenario_env(),
        "elapsed_s": round(time.perf_counter() - t0, 1),
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    names = list(dict.fromkeys(r["row"] for r in rows))
    print("| reference | latency | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for ref in ("surgeon", "surgeon_sines"):
        for lat in (100, 250, 500):
            got = {r["row"]: r for r in rows if r["reference"] == ref and r["latency_ms"] == lat}
            cells = [f"{got[n]['mean_mm']:.2f} ± {got[n]['ci95_mm']:.2f}" for n in names]
            print(f"| {ref} | {lat} ms | " + " | ".join(cells) + " |")
    oracle_rows = {r["reference"]: r["detail"] for r in rows if r["row"] == "floor:oracle"}
    print("oracle:", oracle_rows, f"({np.round(out['elapsed_s'])} s)")


if __name__ == "__main__":
    main()
