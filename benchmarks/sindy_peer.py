"""A peer, side by side: pysindy's SINDy on the hidden-effect benchmark's cases.

The same cases as ``benchmarks/hidden_effects.py`` (seed ``2000 + i``, every nuisance
drawn, the effects in turn), through SINDy (Brunton, Proctor, Kutz 2016) with the same
candidate terms: the position is differentiated (pysindy's smoothed finite difference),
and the acceleration is regressed by STLSQ on a library of the paper's terms (velocity,
the deadzone's output at the paper's threshold, the driven flag) and every effect's
(``sign(v)``; Stribeck bumps ``sign(v) exp(-(v/vs)^2)`` at 5, 10 and 20 mm/s; the
direction's indicator; a band indicator every 10 mm; the input delayed by 10-60 ms;
the voltage lost to a 4, 8 or 12 A current limit). The named effect is the group of
terms that carries most of the acceleration, if it carries at least 5 % of it. SINDy
has no test for the encoder's direction error: it never names it.

Needs the optional extra: ``pip install -e '.[peers]'``.

    python benchmarks/sindy_peer.py --cases 112 --no-effect-cases 24 --out docs/hidden/sindy.json
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm import tqdm

from telesurg_env.params import paper_axis
from telesurg_ident.generator import HIDDEN_EFFECTS, Nuisances, make_case

#: The smallest share of the acceleration a group of terms must carry to be named.
MIN_SHARE = 0.05


def library(
    x: np.ndarray, v: np.ndarray, u: np.ndarray, dt: float, axis: str
) -> tuple[np.ndarray, list[tuple[str, str]]]:
    """The candidate terms, and for each its ``(group, name)``."""
    p = paper_axis(axis)
    dz = p.deadzone_v
    kb = p.back_emf_v_s_rad / p.pitch_constant_m_rad
    on = (np.abs(u) >= dz) * 1.0
    vm = u * on
    s = np.tanh(v / 2e-3)
    cols: list[np.ndarray] = [v, vm, on]
    names = [("nominal", "v"), ("nominal", "V_m"), ("nominal", "driven")]
    cols.append(s)
    names.append(("coulomb_friction", "sign(v)"))
    for vs in (5e-3, 10e-3, 20e-3):
        cols.append(s * np.exp(-((v / vs) ** 2)))
        names.append(("stribeck_friction", f"bump {vs * 1e3:g} mm/s"))
    cols.append(np.maximum(s, 0.0))
    names.append(("asymmetric_friction", "sign(v)+"))
    lo, hi = np.percentile(x, [1, 99])
    for c in np.arange(lo, hi, 0.01):
        cols.append(s * (np.abs(x - c) <= 0.01))
        names.append(("position_dependent_friction", f"band {c * 1e3:.0f} mm"))
    for d_s in (0.01, 0.02, 0.04, 0.06):
        n = int(round(d_s / dt))
        if 0 < n < u.size:
            cols.append(np.r_[np.zeros(n), vm[:-n]])
            names.append(("transport_delay", f"V_m(t - {d_s * 1e3:g} ms)"))
    for i_a in (4.0, 8.0, 12.0):
        over = vm - kb * v
        span = i_a * p.armature_resistance_ohm
        cols.append(np.sign(over) * np.maximum(np.abs(over) - span, 0.0))
        names.append(("current_limit", f"lost beyond {i_a:g} A"))
    return np.column_stack(cols), names


def sindy_verdict(case_x: np.ndarray, case_u: np.ndarray, dt: float, axis: str) -> str | None:
    """The effect SINDy names (None for no effect)."""
    import pysindy as ps

    t = np.arange(case_x.size) * dt
    fd = ps.SmoothedFiniteDifference(smoother_kws={"window_length": 11})
    v = fd(case_x[:, None], t).ravel()
    a = fd(v[:, None], t).ravel()
    feats, names = library(case_x, v, case_u, dt, axis)
    model = ps.SINDy(
        optimizer=ps.STLSQ(threshold=0.05, normalize_columns=True),
        feature_library=ps.IdentityLibrary(),
    )
    # The state is the velocity, the other terms enter as SINDy's control inputs
    # (identity library on both), the target the differentiated velocity.
    model.fit(v[:, None], t=t, x_dot=a[:, None], u=feats[:, 1:])
    xi = model.coefficients()[0]
    share: dict[str, float] = defaultdict(float)
    norm = float(np.linalg.norm(a)) or 1.0
    for j, (group, _) in enumerate(names):
        if group != "nominal" and xi[j] != 0.0:
            share[group] += float(np.linalg.norm(feats[:, j] * xi[j])) / norm
    if not share:
        return None
    best = max(share, key=lambda g: share[g])
    return best if share[best] >= MIN_SHARE else None


def one_case(seed: int, effect: str | None) -> dict:
    nz = Nuisances.draw(np.random.default_rng([seed, 1]))
    case = make_case(seed, effect=effect, nuisances=nz)
    rec = case.recording
    try:
        found = sindy_verdict(rec.x, rec.u, rec.dt, nz.axis)
    except Exception as err:  # a peer that fails on a case misses it
        found = f"error: {type(err).__name__}"
    truth = None if case.effect is None else case.effect.name
    return {"seed": seed, "truth": truth, "found": found, "hit": found == truth}


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--cases", type=int, default=112, help="cases, effects in turn (default: 112)")
    p.add_argument(
        "--no-effect-cases", type=int, default=24, help="extra no-effect cases (default: 24)"
    )
    p.add_argument("--jobs", type=int, default=2, help="worker processes (default: 2)")
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args()
    try:
        import pysindy  # noqa: F401
    except ImportError:
        p.error("pysindy is not installed: pip install -e '.[peers]'")
    plan = [HIDDEN_EFFECTS[i % len(HIDDEN_EFFECTS)] for i in range(args.cases)]
    plan += [None] * args.no_effect_cases
    seeds = [2000 + i for i in range(len(plan))]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = list(tqdm(pool.map(one_case, seeds, plan), total=len(plan), disable=args.quiet))
    per: dict[str, list[bool]] = defaultdict(list)
    for r in rows:
        per[str(r["truth"])].append(r["hit"])
    no_effect = [r for r in rows if r["truth"] is None]
    with_effect = [r for r in rows if r["truth"] is not None]
    out = {
        "peer": "pysindy STLSQ",
        "cases": len(rows),
        "hit_rate_all_with_effect": float(np.mean([r["hit"] for r in with_effect]))
        if with_effect
        else None,
        "false_positive_rate": float(np.mean([r["found"] is not None for r in no_effect]))
        if no_effect
        else None,
        "hits_by_effect": {k: f"{sum(v)}/{len(v)}" for k, v in sorted(per.items())},
        "cases_detail": rows,
    }
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "cases_detail"}, indent=1))


if __name__ == "__main__":
    main()
