"""How often the diagnosis finds the effect hidden in generated recordings.

Runs ``--cases`` seeded cases (the effects in turn, including "no effect") plus
``--no-effect-cases`` more without an effect (case ``i`` uses seed ``1000 + i``), with
the paper's 0.3125 mm encoder and with a fine 1 um one, and
prints, as one JSON object per encoder: the hit rate (the right effect named first),
the no-effect false-positive rate, the held-out error ratio extended / nominal where an
effect is present (on the voltage channel, and in closed-loop re-simulation; for the
encoder direction error, which is not on the voltage channel, the closed-loop one), the
parameter error when the effect is named, and the per-effect hits.

    python benchmarks/hidden_effects.py --cases 40 --json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

from telesurg.ident.diagnose import Diagnoser
from telesurg.ident.generator import HIDDEN_EFFECTS, make_case

#: The parameter whose recovery is reported per effect.
MAIN_PARAM = {
    "coulomb_friction": "level_v",
    "stribeck_friction": "breakaway_excess_v",
    "asymmetric_friction": "positive_v",
    "transport_delay": "delay_s",
    "position_dependent_friction": "center_m",
    "current_limit": "limit_a",
}


def one_case(seed: int, effect: str | None, encoder: str) -> dict:
    """Diagnose one generated case; the truth beside what was found."""
    case = make_case(seed, effect=effect, encoder=encoder)
    rep = Diagnoser().fit(case.recording).report()
    found = rep["effects"][0]["name"] if rep["effects"] else None
    truth = None if case.effect is None else case.effect.name
    key = MAIN_PARAM.get(str(truth))
    cl = rep["gain"]["closed_loop"]
    # The encoder error is not on the voltage channel: its gain is in closed loop.
    ratio = rep["gain"]["ratio"]
    if truth == "encoder_direction_error" and cl is not None:
        ratio = cl["ratio"]
    return {
        "seed": seed,
        "truth": truth,
        "found": found,
        "ratio": ratio,
        "closed_loop_ratio": None if cl is None else cl["ratio"],
        "param_error": abs(rep["effects"][0]["params"][key] - case.effect.params[key])
        if found == truth and key is not None and case.effect is not None
        else None,
    }


def run(cases: int, encoder: str, progress: bool, no_effect_cases: int = 10, jobs: int = 1) -> dict:
    # The effects in turn, then extra no-effect cases (with their ±30 % D and mass
    # mismatch) so that the false-positive rate rests on enough cases.
    plan = [HIDDEN_EFFECTS[i % len(HIDDEN_EFFECTS)] for i in range(cases)]
    plan += [None] * no_effect_cases
    args = [(1000 + i, effect, encoder) for i, effect in enumerate(plan)]
    bar = tqdm(total=len(args), desc=f"{encoder} encoder", disable=not progress)
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        for row in pool.map(one_case, *zip(*args, strict=True)):
            rows.append(row)
            bar.update()
    bar.close()
    per: dict[str, list[bool]] = defaultdict(list)
    param_err: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        per[str(r["truth"])].append(r["found"] == r["truth"])
        if r["param_error"] is not None:
            param_err[f"{r['truth']}.{MAIN_PARAM[r['truth']]}"].append(r["param_error"])
    with_effect = [r for r in rows if r["truth"] is not None]
    ratios = np.array([r["ratio"] for r in with_effect])
    cl_ratios = [r["closed_loop_ratio"] for r in with_effect if r["closed_loop_ratio"] is not None]
    false_pos = [r["found"] is not None for r in rows if r["truth"] is None]
    hits = [h for v in per.values() for h in v]
    return {
        "encoder": encoder,
        "cases": len(plan),
        "hit_rate": float(np.mean(hits)),
        "no_effect_cases": len(false_pos),
        "false_positive_rate": float(np.mean(false_pos)) if false_pos else None,
        "median_heldout_ratio_with_effect": float(np.median(ratios)) if ratios.size else None,
        "share_ratio_below_half": float(np.mean(ratios <= 0.5)) if ratios.size else None,
        "median_closed_loop_ratio_with_effect": float(np.median(cl_ratios)) if cl_ratios else None,
        "median_abs_param_error_when_named": {
            k: float(np.median(v)) for k, v in sorted(param_err.items())
        },
        "hits_by_effect": {k: f"{sum(v)}/{len(v)}" for k, v in sorted(per.items())},
        "cases_detail": rows,
    }


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--cases", type=int, default=40, help="cases per encoder, effects in turn (default: 40)"
    )
    p.add_argument(
        "--no-effect-cases",
        type=int,
        default=10,
        help="extra no-effect cases per encoder, with D and mass off by up to 30 %% (default: 10)",
    )
    p.add_argument(
        "--encoder", choices=("paper", "fine", "both"), default="both", help="which encoder(s)"
    )
    p.add_argument(
        "--jobs", type=int, default=2, help="worker processes (default: 2, the CI machine's cores)"
    )
    p.add_argument("--json", action="store_true", help="print JSON only")
    args = p.parse_args()
    encoders = ("paper", "fine") if args.encoder == "both" else (args.encoder,)
    results = [run(args.cases, e, not args.json, args.no_effect_cases, args.jobs) for e in encoders]
    print(json.dumps(results, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
