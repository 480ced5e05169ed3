"""How often the diagnosis finds the effect hidden in generated recordings.

Runs ``--cases`` seeded cases (the effects in turn, including "no effect") plus
``--no-effect-cases`` more without an effect (case ``i`` uses seed ``1000 + i``), with
the paper's 0.3125 mm encoder and with a fine 1 um one, and
prints, as one JSON object per encoder: the hit rate (the right effect named first),
the no-effect false-positive rate, the held-out error ratio extended / nominal where an
effect is present, and the per-effect hits.

    python benchmarks/hidden_effects.py --cases 40 --json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np
from tqdm import tqdm

from telesurg.ident.diagnose import Diagnoser
from telesurg.ident.generator import HIDDEN_EFFECTS, make_case


def run(cases: int, encoder: str, progress: bool, no_effect_cases: int = 10) -> dict:
    per: dict[str, list[bool]] = defaultdict(list)
    ratios: list[float] = []
    false_pos = []
    # The effects in turn, then extra no-effect cases (with their ±30 % D and mass
    # mismatch) so that the false-positive rate rests on enough cases.
    plan = [HIDDEN_EFFECTS[i % len(HIDDEN_EFFECTS)] for i in range(cases)]
    plan += [None] * no_effect_cases
    for i, effect in enumerate(tqdm(plan, desc=f"{encoder} encoder", disable=not progress)):
        case = make_case(1000 + i, effect=effect, encoder=encoder)
        rep = Diagnoser().fit(case.recording).report()
        found = rep["effects"][0]["name"] if rep["effects"] else None
        truth = None if case.effect is None else case.effect.name
        per[str(truth)].append(found == truth)
        if truth is None:
            false_pos.append(found is not None)
        else:
            ratios.append(rep["gain"]["ratio"])
    hits = [h for v in per.values() for h in v]
    return {
        "encoder": encoder,
        "cases": len(plan),
        "hit_rate": float(np.mean(hits)),
        "no_effect_cases": len(false_pos),
        "false_positive_rate": float(np.mean(false_pos)) if false_pos else None,
        "median_heldout_ratio_with_effect": float(np.median(ratios)) if ratios else None,
        "share_ratio_below_half": float(np.mean(np.array(ratios) <= 0.5)) if ratios else None,
        "hits_by_effect": {k: f"{sum(v)}/{len(v)}" for k, v in sorted(per.items())},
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
    p.add_argument("--json", action="store_true", help="print JSON only")
    args = p.parse_args()
    encoders = ("paper", "fine") if args.encoder == "both" else (args.encoder,)
    results = [run(args.cases, e, not args.json, args.no_effect_cases) for e in encoders]
    print(json.dumps(results, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
