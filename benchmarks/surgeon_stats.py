"""Distributions of the surgeon models: per-reach peak speed, reach length, duration and
dwell of the minimum-jerk surgeon, and per-episode peak speed of both models.

    python benchmarks/surgeon_stats.py --out docs/references_hist.png

writes the figure and, beside it, ``references_stats.json`` (the numbers quoted in
``docs/references.md``). Episodes of ``--duration-s`` (default 10 s, the env's) on a
1 ms grid, seeds 0 .. ``--seeds`` - 1, drawn as the env draws them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from gymnasium.utils import seeding

from telesurg_env.references import Surgeon, SurgeonSines
from telesurg_env.streams import Streams


def _stream(seed: int) -> np.random.Generator:
    return Streams(seeding.np_random(seed)[0]).fresh()["reference"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/references_hist.png"))
    ap.add_argument("--seeds", type=int, default=300)
    ap.add_argument("--duration-s", type=float, default=10.0)
    args = ap.parse_args()
    if args.seeds < 2 or not args.duration_s > 0:
        ap.error("need --seeds >= 2 and --duration-s > 0")
    fs = 1000.0
    t = np.arange(0.0, args.duration_s + 0.5 / fs, 1.0 / fs)
    peak = {"surgeon": [], "surgeon_sines": []}
    reach_peak, length, duration, dwell, corrected = [], [], [], [], []
    for seed in range(args.seeds):
        m = Surgeon().realize(_stream(seed))
        peak["surgeon"].append(float(np.max(np.abs(np.diff(m(t)))) * fs))
        r = m.reaches(args.duration_s)
        done = r.end_s <= args.duration_s
        reach_peak += list(r.peak_speed_bound_m_s[done])
        length += list(np.abs(r.target_m - r.start_m)[done])
        duration += list((r.end_s - r.onset_s)[done])
        dwell += list(r.dwell_s[done[:-1] & (r.onset_s[1:] <= args.duration_s)])
        corrected += list(r.correction_m[done] != 0)
        x_old = SurgeonSines().realize(_stream(seed))(t)
        peak["surgeon_sines"].append(float(np.max(np.abs(np.diff(x_old))) * fs))
    stats = {
        "command": "python benchmarks/surgeon_stats.py --out " + str(args.out),
        "seeds": args.seeds,
        "duration_s": args.duration_s,
        "episode_peak_speed_m_s": {
            k: {"median": float(np.median(v)), "max": float(np.max(v)), "min": float(np.min(v))}
            for k, v in peak.items()
        },
        "reaches": len(length),
        "reach_peak_speed_m_s": _summary(reach_peak),
        "reach_length_m": _summary(length),
        "reach_duration_s": _summary(duration),
        "dwell_s": _summary(dwell),
        "corrected_fraction": float(np.mean(corrected)),
    }
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(9, 6.5))
    panels = [
        (ax[0, 0], reach_peak, "peak speed of a reach, its bound by construction (m/s)"),
        (ax[0, 1], length, "reach length (m)"),
        (ax[1, 0], dwell, "dwell between reaches (s)"),
    ]
    for a, data, label in panels:
        a.hist(data, bins=40, color="tab:blue", edgecolor="white")
        a.set_xlabel(label)
        a.set_ylabel("reaches")
    ax[0, 0].axvline(0.25, color="k", ls="--", lw=1, label="paper's 0.25 m/s")
    ax[0, 0].legend(frameon=False, loc="upper left")
    b = ax[1, 1]
    bins = np.linspace(0, 0.26, 40)
    b.hist(peak["surgeon"], bins=bins, alpha=0.7, label="surgeon (minimum jerk)")
    b.hist(peak["surgeon_sines"], bins=bins, alpha=0.7, label="surgeon_sines (old)", hatch="//")
    b.axvline(0.25, color="k", ls="--", lw=1)
    b.set_xlabel(f"peak speed of a {args.duration_s:g} s episode (m/s)")
    b.set_ylabel("episodes")
    b.legend(frameon=False)
    fig.suptitle(f"Surgeon reference, {args.seeds} seeds ({len(length)} reaches)")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    (args.out.parent / "references_stats.json").write_text(json.dumps(stats, indent=1) + "\n")
    print(json.dumps(stats, indent=1))


def _summary(v: list[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=float)
    return {
        "median": float(np.median(a)),
        "mean": float(a.mean()),
        "p5": float(np.percentile(a, 5)),
        "p95": float(np.percentile(a, 95)),
        "max": float(a.max()),
    }


if __name__ == "__main__":
    main()
