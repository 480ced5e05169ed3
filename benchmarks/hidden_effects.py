"""How often the diagnosis finds the effect hidden in recordings it has never seen.

Each case ``i`` (seed ``--first-seed + i``, 2000 by default) draws every nuisance a
real recording has (:class:`telesurg_ident.generator.Nuisances`: the independent
plant or the project's simulator, a hard or smooth Coulomb law, the screw's relation,
the axis, 100 Hz-1 kHz,
20-120 s, 0-0.1 V of noise on the recorded input, 1 um-0.375 mm encoders and position
noise, PI gains Kp 30-300 and Ki 0-500 stated or not, ±30 % mismatch of D, mass and
deadzone), then one
hidden effect (the library's in turn, and "no effect"), plus ``--no-effect-cases`` more
without one. For every case the generator also makes its no-effect twin (same seed,
reference and nuisances, the effect removed) and measures how much the effect changes
the recording: a case whose effect moves the encoder by under 2 counts and the input by
under 0.2 V RMS is one the data cannot show, and "cannot decide" is the right answer
there and only there.

Prints (and with ``--out`` writes) one JSON object: the hit rate on the cases the twin
test calls decidable (the right effect named first), the no-effect false-positive
rate, "cannot decide" answers against the twin test, the median seconds per case, the
same broken down by each nuisance, and every case.

    python benchmarks/hidden_effects.py --cases 112 --no-effect-cases 24 \
        --out docs/hidden/benchmark.json

``--timing N`` times the workflow on N records of exactly 60 s at 1 kHz instead, and
``--paper-encoder-stribeck N`` runs N Stribeck cases in the setting of the first
measurement (the paper's 0.3125 mm encoder) with each bump's Coulomb twin test.
``--setting NAME=VALUE`` (repeatable) runs any of these, or ``--rescore``, with a field
of :class:`telesurg_ident.select.Settings` changed, e.g. ``--setting
fit_loss_power=1``; the JSON says which.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from telesurg_env.effects import EFFECTS, CoulombFriction, StribeckFriction
from telesurg_env.params import paper_axis
from telesurg_env.simulator import AxisSimulator
from telesurg_ident.data import Undecidable
from telesurg_ident.diagnose import Diagnoser
from telesurg_ident.generator import HIDDEN_EFFECTS, HiddenCase, Nuisances, make_case
from telesurg_ident.models import CANDIDATES, physically_valid, simulated_travel
from telesurg_ident.select import Settings, segment_gain, window_loss
from telesurg_ident.verdict import choose, members_by_gain

#: The twin test's thresholds (the benchmark's specification): smaller changes the data cannot show.
TWIN_COUNTS = 2.0
TWIN_U_RMS_V = 0.2
#: The truth must beat the re-fitted nominal by this much held out (the workflow's own
#: min_gain) for a case to count as decidable by the oracle test.
ORACLE_GAIN = Settings().min_gain


def nuisances_of(seed: int) -> Nuisances:
    """Case ``seed``'s nuisances (their own stream, so the twin shares them)."""
    return Nuisances.draw(np.random.default_rng([seed, 1]))


def _change(a: HiddenCase, b: HiddenCase, nz: Nuisances) -> tuple[float, float]:
    pitch = paper_axis(nz.axis).pitch_m
    res = pitch / max(1, round(pitch / nz.resolution_m))
    dx = np.max(np.abs(a.recording.x - b.recording.x)) / res
    du = np.sqrt(np.mean((a.recording.u - b.recording.u) ** 2))
    return float(dx), float(du)


def twin_change(
    seed: int, effect: str | None, nz: Nuisances, reference: str | None = None
) -> dict[str, float]:
    """How much the effect changes the recording against its no-effect twin; for a
    Stribeck curve also against its Coulomb twin (the running level alone): how much
    the breakaway bump itself shows."""
    if effect is None:
        return {"counts": 0.0, "u_rms_v": 0.0}
    case = make_case(seed, effect=effect, nuisances=nz, reference=reference)
    twin = make_case(seed, effect=None, nuisances=nz, reference=case.reference)
    dx, du = _change(case, twin, nz)
    out = {"counts": dx, "u_rms_v": du}
    if isinstance(case.effect, StribeckFriction):
        level = CoulombFriction(level_v=case.effect.running_v)
        family = make_case(seed, effect=level, nuisances=nz, reference=case.reference)
        out["bump_counts"], out["bump_u_rms_v"] = _change(case, family, nz)
    return out


def _truth_loss(
    d: Diagnoser, case: HiddenCase, effects: list, part: str = "heldout"
) -> float | None:
    """The loss of the generator's axis with ``effects``, in the project's simulator,
    on the diagnosis's own windows and input: held out (``part`` "heldout"), the
    diagnosis's held-out loss (:func:`~telesurg_ident.select.window_loss`); on the fit
    windows ("fit"), the fits' own loss (``|e| ** Settings.fit_loss_power`` summed: what
    a fit's ``sse`` is)."""
    sig = getattr(d.signals_, part)
    if sig.x_raw is None or case.params is None:
        return None
    sim = AxisSimulator(case.params, dt=sig.dt, effects=effects)
    motion = sim.replay(
        sig.u, x0_m=float(sig.x_raw[0]), x_meas_m=sig.x_raw, anchors=sig.bounds[:-1]
    )
    y, y_sim = simulated_travel(replace(sig, motion=motion))
    if part == "fit":
        return float(np.sum(np.abs(y - y_sim) ** d.settings_.fit_loss_power))
    return float(np.sum(window_loss(y - y_sim, d.settings_)))


def truth_row(d: Diagnoser, case: HiddenCase) -> dict | None:
    """How the diagnosis's own fit of the true effect (its single candidate's judged
    row) compares with the truth. On the fit windows, the loss a fit's ``sse`` sums
    (``|e| ** Settings.fit_loss_power``, each replayed here: a candidate that is not
    refined on its own motion keeps its regression's residual as its ``sse``) of the
    truth (replayed in the project's simulator on the diagnosis's input; for the
    independent plant an estimate), of that fit (None if it is not physically valid:
    nothing to replay) and of the nominal the gains are judged against. Held out, the
    row's gain, interval, significance, what sat at the edge, its rank, and for a
    friction family's bigger member its gain over the family's simplest member's fit
    (``gain_over_simplest`` and its interval, by
    :func:`~telesurg_ident.select.segment_gain` as the report's ``nested`` has them; the
    truth's own is ``oracle_bump_gain``). None when there is no such row (no effect,
    the encoder's error, which the encoder test decides, or a candidate the data could
    not decide)."""
    if case.effect is None or not hasattr(d, "ranking_"):
        return None
    name = case.effect.name
    row = next((r for r in d.singles_ if r.effects == (name,)), None)
    if row is None:
        return None
    raw = d.signals_.fit
    fit_loss = d.estimator_.scored(raw, row.fit)[0] if physically_valid(row.fit) else None
    family = EFFECTS[name].family
    simplest = next(
        (
            r
            for r in d.singles_
            if r is not row
            and family is not None
            and EFFECTS[r.effects[0]].family == family
            and len(EFFECTS[r.effects[0]].amplitudes) == 1
        ),
        None,
    )
    over, over_ci = None, None
    if simplest is not None and len(EFFECTS[name].amplitudes) > 1:
        # The diagnosis's own comparison (its report's nested gain_over_simplest).
        over, ci = segment_gain(simplest.loss_heldout, row.loss_heldout, d.settings_)
        over_ci = [float(c) for c in ci]
    return {
        "truth_fit_loss": _truth_loss(d, case, [case.effect], part="fit"),
        "fit_loss": fit_loss,
        "nominal_fit_loss": float(d.nominal_.fit.sse),
        "heldout_gain": float(row.heldout_gain),
        "gain_ci": [float(c) for c in row.gain_ci],
        "gain_over_simplest": over,
        "gain_over_simplest_ci": over_ci,
        "significant": bool(row.significant),
        "at_edge": list(row.at_edge),
        "rank": next(i for i, r in enumerate(d.ranking_) if r is row),
    }


#: A fit of the true effect that gains less than this share of what the truth gains
#: over the nominal on the fit windows did not reach the truth. (Not a ratio to the
#: truth's own loss: on a clean record the truth's is near zero, and a fit within a few
#: parts in a thousand of its parameters leaves four times its loss.)
REACHED = 0.9
#: :func:`miss_cause`'s answers, in its order.
MISS_CAUSES = (
    "not fitted",
    "a replay cannot show it",
    "no fit to compare",
    "the fit's loss does not favour the truth",
    "fit short of the truth",
    "fits the fit windows, not the held-out data",
    "as good as the truth held out, judged otherwise",
)


def miss_cause(row: dict) -> str | None:
    """Why a decidable case with an effect was missed (None for a hit, a no-effect
    case or an undecidable one), in the order a reader would rule them out:

    - "not fitted": the diagnosis said its data cannot decide the true effect (too
      little motion, too few reversals ...), so it fitted no such candidate;
    - "a replay cannot show it": the truth itself, replayed on the diagnosis's input,
      does not beat the re-fitted nominal by the workflow's ``min_gain`` held out (a Stribeck
      curve: its own running level), so no fit of it could be named;
    - "no fit to compare": the encoder's error (decided by the encoder test, not by a
      fit), or a case without its row, the truth's replay or a valid fit;
    - "the fit's loss does not favour the truth": on the fit windows the truth does no
      better than the re-fitted nominal by the fits' own loss (while held out, by the
      judgement's loss, it does): no fit of that loss is drawn to the truth;
    - "fit short of the truth": on the fit windows, the diagnosis's fit of the true
      effect gains less than :data:`REACHED` of what the truth gains over the nominal
      (the estimation did not reach the truth's parameters);
    - "fits the fit windows, not the held-out data": it gains that on the fit windows,
      but held out less than :data:`REACHED` of the truth's gain over the nominal (a
      Stribeck curve: or over its family's simplest member's fit, less than that of
      the truth's bump over its running level): other parameters than the truth's,
      which fit the fitted data as well;
    - "as good as the truth held out, judged otherwise": it gains that held out too,
      and the verdict's rules still went elsewhere (its interval, an edge, the nested
      rule, or another candidate first)."""
    if row.get("hit") or row.get("truth") is None or not row.get("decidable"):
        return None
    if row["truth"] in row.get("cannot_decide", []):
        return "not fitted"
    if row["truth"] not in CANDIDATES or row.get("oracle_gain") is None:
        return "no fit to compare"
    if not _oracle_decidable(row):
        return "a replay cannot show it"
    fit = row.get("truth_row")
    if not fit or fit.get("truth_fit_loss") is None or fit.get("fit_loss") is None:
        return "no fit to compare"
    truth_gain = fit["nominal_fit_loss"] - fit["truth_fit_loss"]
    if truth_gain <= 0:
        return "the fit's loss does not favour the truth"
    if fit["nominal_fit_loss"] - fit["fit_loss"] < REACHED * truth_gain:
        return "fit short of the truth"
    bump, over = row.get("oracle_bump_gain"), fit.get("gain_over_simplest")
    if fit["heldout_gain"] < REACHED * row["oracle_gain"] or (
        bump is not None and over is not None and over < REACHED * bump
    ):
        return "fits the fit windows, not the held-out data"
    return "as good as the truth held out, judged otherwise"


def oracle_gain(d: Diagnoser, case: HiddenCase) -> float | None:
    """The held-out gain of the truth itself (the generator's axis and effect, in the
    project's simulator, on the same held-out windows and input) over the nominal the
    diagnosis re-fitted: what any method that re-fits the nominal could gain at best.
    Under the workflow's ``min_gain`` the effect is absorbed by the nominal's parameters, whatever
    the twin test says (for the independent plant it is an estimate: the truth is then
    simulated by the other integrator)."""
    loss = _truth_loss(d, case, [] if case.effect is None else [case.effect])
    loss_nominal = float(np.sum(d.nominal_.loss_heldout))
    if loss is None or not loss_nominal > 0:
        return None
    return float(1.0 - loss / loss_nominal)


def oracle_bump_gain(d: Diagnoser, case: HiddenCase) -> float | None:
    """For a Stribeck curve: the held-out gain of the truth over its Coulomb twin (the
    running level alone, the same axis, simulator, windows and input). Under the
    workflow's ``min_gain`` the breakaway bump is below what a replay of the record can show:
    Coulomb is then the data's answer (the closed-loop twin test, ``bump_counts``, may
    still count many counts: a stick-slip record diverges from its twin in time)."""
    if not isinstance(case.effect, StribeckFriction):
        return None
    loss = _truth_loss(d, case, [case.effect])
    loss_level = _truth_loss(d, case, [CoulombFriction(level_v=case.effect.running_v)])
    if loss is None or loss_level is None or not loss_level > 0:
        return None
    return float(1.0 - loss / loss_level)


def judged(d: Diagnoser) -> dict:
    """What :func:`~telesurg_ident.verdict.choose` decides from, for a fitted diagnoser:
    every judged row (:class:`~telesurg_ident.verdict.Judged`, its fit and held-out
    window losses; not its signals), which are the singles, the baseline nominal, the
    axis and whether the encoder test found its error."""
    index = {id(r): i for i, r in enumerate(d.ranking_)}
    return {
        "results": [replace(r, heldout=None) for r in d.ranking_],
        "singles": [index[id(r)] for r in d.singles_],
        "nominal": replace(d.nominal_, heldout=None),
        "axis": d.base_params_.name,
        "encoder_error": bool(d.encoder_ is not None and d.encoder_.present),
    }


def named(rows: dict | None, settings: Settings | None = None) -> str | None:
    """The effect named first from :func:`judged` rows by the selection as the code
    stands (:func:`~telesurg_ident.verdict.choose`, with ``settings``), as the report
    would name it: a pair's member with the larger gain alone, else the encoder's error,
    else none."""
    if rows is None:  # the record hardly moves: nothing can be decided
        return None
    settings = settings or Settings()
    results = [replace(r) for r in rows["results"]]
    singles = [results[i] for i in rows["singles"]]
    verdict = choose(
        results, singles, rows["nominal"], settings=settings, base_params=paper_axis(rows["axis"])
    )
    if verdict.chosen is None:
        return "encoder_direction_error" if rows["encoder_error"] else None
    return members_by_gain(verdict.chosen, singles)[0]


def changed_settings(settings: Settings) -> dict[str, float]:
    """The fields of ``settings`` that differ from the defaults."""
    default = Settings()
    return {
        f.name: getattr(settings, f.name)
        for f in fields(Settings)
        if getattr(settings, f.name) != getattr(default, f.name)
    }


def rescore(folder: Path, settings: Settings | None = None) -> dict:
    """Re-run the selection on the rows :func:`main`'s ``--rows`` kept: the hit rate on
    the decidable cases, the effects reported on no-effect cases, every case whose
    answer differs from the one the run gave, and the settings the rows were fitted
    with (``rows_made_with``: each distinct set of changed fields; only the selection's
    own fields, :data:`RESCORE_FIELDS`, can be changed afterwards)."""
    hits = decidable = false = none = 0
    changed = []
    made_with: list[dict[str, float]] = []
    for path in sorted(folder.glob("*.pkl")):
        with path.open("rb") as f:
            case = pickle.load(f)
        if case.get("settings", {}) not in made_with:
            made_with.append(case.get("settings", {}))
        found = named(case["rows"], settings)
        if case["truth"] is None:
            none += 1
            false += found is not None
        elif case["decidable"]:
            decidable += 1
            hits += found == case["truth"]
        if found != case["found"]:
            changed.append(
                {"seed": case["seed"], "truth": case["truth"], "was": case["found"], "now": found}
            )
    return {
        "hit_rate_decidable": hits / decidable if decidable else None,
        "decidable_cases": decidable,
        "effects_on_no_effect_cases": false,
        "no_effect_cases": none,
        "changed": changed,
        "rows_made_with": made_with,
    }


def _diagnoser(nz: Nuisances, settings: Settings | None) -> Diagnoser:
    """The diagnosis as the benchmark runs it: the case's axis, the given settings
    (default :class:`Settings`), no closed-loop re-simulation."""
    return Diagnoser(
        base_params=paper_axis(nz.axis),
        resimulate_closed_loop=False,
        settings=settings or Settings(),
    )


def one_case(
    seed: int,
    effect: str | None,
    rows_dir: Path | None = None,
    nz: Nuisances | None = None,
    reference: str | None = None,
    settings: Settings | None = None,
    drop_ref: bool = False,
) -> dict:
    """Diagnose one generated case; the truth and the twin test beside what was found
    (a case the workflow fails on with an error is a miss, with the error kept). With
    ``rows_dir``, its judged rows are kept there as ``SEED.pkl`` (:func:`judged`).
    ``nz`` and ``reference``: the case's setting and reference, if not its seed's;
    ``settings``: the diagnosis's (default :class:`Settings`); ``drop_ref``: the
    recording is diagnosed without its ``ref`` column and its controller's gains (a
    logger that kept only t, u and x; the twin test is the generator's, unchanged)."""
    nz = nuisances_of(seed) if nz is None else nz
    try:
        case = make_case(seed, effect=effect, nuisances=nz, reference=reference)
        if drop_ref:
            case = replace(case, recording=replace(case.recording, ref=None, controller=None))
        d = _diagnoser(nz, settings)
        t0 = time.process_time()
        try:
            rep = d.fit(case.recording).report()
        except Undecidable as err:
            # The workflow's answer for a record that hardly moves: nothing can be decided.
            reason = str(err)
            rep = {
                "effects": [],
                "cannot_decide": [
                    {"effect": c, "reason": reason}
                    for c in (*CANDIDATES, "encoder_direction_error")
                ],
                "input": {"method": "none"},
                "gain": {"ratio": None},
            }
        seconds = time.process_time() - t0
        oracle = oracle_gain(d, case) if hasattr(d, "nominal_") else None
        bump = oracle_bump_gain(d, case) if hasattr(d, "nominal_") else None
        fitted = truth_row(d, case)
        found = rep["effects"][0]["name"] if rep["effects"] else None
        truth = None if case.effect is None else case.effect.name
        change = twin_change(seed, truth, nz, reference)
        decidable = change["counts"] >= TWIN_COUNTS or change["u_rms_v"] >= TWIN_U_RMS_V
        undecided = [row["effect"] for row in rep["cannot_decide"]]
        if rows_dir is not None:
            kept = {
                "seed": seed,
                "settings": changed_settings(settings or Settings()),
                "truth": truth,
                "decidable": bool(decidable) if truth is not None else True,
                "found": found,
                "rows": judged(d) if hasattr(d, "ranking_") else None,
            }
            with (rows_dir / f"{seed}.pkl").open("wb") as f:
                pickle.dump(kept, f)
        return {
            "seed": seed,
            "truth": truth,
            "found": found,
            "hit": found == truth,
            "cannot_decide": undecided,
            "twin": change,
            "decidable": bool(decidable) if truth is not None else True,
            "reference": case.reference,
            "nuisances": nz.summary(),
            "input_method": rep["input"]["method"],
            "seconds": seconds,
            "samples": case.recording.n,
            "heldout_ratio": rep["gain"]["ratio"],
            "oracle_gain": oracle,
            "oracle_bump_gain": bump,
            "truth_row": fitted,
            "params_true": None if case.effect is None else case.effect.params,
            "params_found": rep["effects"][0]["params"] if rep["effects"] else None,
        }
    except Exception as err:  # the benchmark reports failures, it does not stop on one
        try:
            twin = twin_change(seed, effect, nz, reference)
        except Exception:  # the generator itself failed: nothing to compare
            twin = {"counts": float("nan"), "u_rms_v": float("nan")}
        return {
            "seed": seed,
            "truth": effect,
            "found": "error",
            "hit": False,
            "cannot_decide": [],
            "twin": twin,
            "decidable": True,
            "reference": None,
            "nuisances": nz.summary(),
            "input_method": None,
            "seconds": 0.0,
            "samples": 1,
            "heldout_ratio": None,
            "params_true": None,
            "params_found": None,
            "error": f"{type(err).__name__}: {err}",
        }


def _bins(row: dict) -> dict[str, str]:
    """The nuisance bins a case falls in, for the breakdown."""
    nz = row["nuisances"]
    res_um = nz["resolution_m"] * 1e6
    return {
        "plant": nz["plant"] + ("/smooth" if nz["friction_law"] == "smooth" else ""),
        "screw": "paper's equation both ways"
        if nz.get("screw") == "paper"
        else "back-driven relation",
        "axis": nz["axis"],
        "rate_hz": f"{nz['rate_hz']:g}",
        "duration": "20-50 s"
        if nz["duration_s"] < 50
        else ("50-90 s" if nz["duration_s"] < 90 else "90-120 s"),
        "input_noise": "0"
        if nz["input_noise_v"] == 0
        else ("0-0.05 V" if nz["input_noise_v"] < 0.05 else "0.05-0.1 V"),
        "encoder": "1-10 um" if res_um < 10 else ("10-100 um" if res_um < 100 else "100-375 um"),
        "gains": ("stated" if nz["gains_known"] else "unknown")
        + (" P-only" if nz["ki_v_m_s"] == 0 else ""),
        "mismatch_deadzone": "<= 15 %" if abs(nz["deadzone_mismatch"]) <= 0.15 else "15-30 %",
    }


def _oracle_decidable(row: dict) -> bool:
    """The truth beats the re-fitted nominal by the workflow's ``min_gain``; a Stribeck curve
    also beats its Coulomb twin by as much (else its bump cannot be told from a level)."""
    if (row.get("oracle_gain") or 0.0) < ORACLE_GAIN:
        return False
    bump = row.get("oracle_bump_gain")
    return bump is None or bump >= ORACLE_GAIN


def _score(rows: list[dict]) -> dict:
    with_effect = [r for r in rows if r["truth"] is not None]
    decidable = [r for r in with_effect if r["decidable"]]
    no_effect = [r for r in rows if r["truth"] is None]
    undecidable = [r for r in with_effect if not r["decidable"]]
    return {
        "cases": len(rows),
        "hit_rate_decidable": float(np.mean([r["hit"] for r in decidable])) if decidable else None,
        "decidable_cases": len(decidable),
        "hit_rate_all_with_effect": float(np.mean([r["hit"] for r in with_effect]))
        if with_effect
        else None,
        "no_effect_cases": len(no_effect),
        "false_positive_rate": float(np.mean([r["found"] is not None for r in no_effect]))
        if no_effect
        else None,
        "undecidable_by_twin": len(undecidable),
        "cannot_decide_on_decidable": sum(r["truth"] in r["cannot_decide"] for r in decidable),
        "cannot_decide_on_undecidable": sum(r["truth"] in r["cannot_decide"] for r in undecidable),
        # The stricter test: the truth beats the re-fitted nominal by the workflow's min_gain
        # (and a Stribeck curve beats its own running level by as much).
        "hit_rate_oracle_decidable": float(np.mean([r["hit"] for r in oracle]))
        if (oracle := [r for r in decidable if _oracle_decidable(r)])
        else None,
        "oracle_decidable_cases": len(oracle),
    }


def summarize(rows: list[dict]) -> dict:
    per_effect: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        per_effect[r["truth"] or "no effect"].append(r)
    breakdown: dict[str, dict[str, dict]] = defaultdict(dict)
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        for k, v in _bins(r).items():
            groups[(k, v)].append(r)
    for (k, v), rs in sorted(groups.items()):
        breakdown[k][v] = _score(rs)
    seconds = np.array([r["seconds"] for r in rows])
    per_60s_1khz = np.array([r["seconds"] * 60_000 / r["samples"] for r in rows])
    causes: dict[str, list[int]] = defaultdict(list)
    for r in rows:
        # (Written into the case's row: the JSON's cases_detail carries it.)
        r["miss_cause"] = miss_cause(r)
        if r["miss_cause"] is not None:
            causes[r["miss_cause"]].append(r["seed"])
    return {
        **_score(rows),
        "misses_by_cause": {k: causes[k] for k in MISS_CAUSES if k in causes},
        "median_seconds_per_case": float(np.median(seconds)),
        "median_seconds_per_60s_at_1khz": float(np.median(per_60s_1khz)),
        "per_effect": {k: _score(v) for k, v in sorted(per_effect.items())},
        "per_nuisance": breakdown,
        "cases_detail": rows,
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _settings_lines(out: dict) -> list[str]:
    """A run's changed settings (``--setting``) as a line before its tables, if any."""
    made = ", ".join(f"{k}={v:g}" for k, v in (out.get("settings") or {}).items())
    return [f"Run with these settings changed: {made}.", ""] if made else []


def markdown(out: dict, peer: dict | None = None) -> str:
    """The README's tables, from the benchmark's JSON (and the peer's, if given)."""
    if "per_effect" not in out:
        raise ValueError(
            "not a benchmark JSON (no 'per_effect'): --markdown renders a benchmark's or a "
            "--paper-encoder-stribeck run's --out file"
        )

    def row(name: str, s: dict) -> str:
        return (
            f"| {name} | {s['cases']} | {_pct(s['hit_rate_decidable'])} "
            f"({s['decidable_cases']}) | {s['no_effect_cases']} | "
            f"{_pct(s['false_positive_rate'])} | {s['undecidable_by_twin']} | "
            f"{s['cannot_decide_on_decidable']} | "
            f"{_pct(s.get('hit_rate_oracle_decidable'))} ({s.get('oracle_decidable_cases', 0)}) |"
        )

    head = (
        "| | cases | right effect named first (decidable cases) | no-effect cases | "
        "effect reported on them | undecidable by the twin test | 'cannot decide' on a "
        "decidable case | right first where the truth beats the re-fitted nominal by "
        f"{100 * ORACLE_GAIN:g} % "
        "(a Stribeck curve its own running level too) (cases) |\n|---|---|---|---|---|---|---|---|"
    )
    lines = [
        *_settings_lines(out),
        "Overall, and per hidden effect:",
        "",
        head,
        row("all", out),
        *(row(k, v) for k, v in out["per_effect"].items()),
        "",
        f"Median CPU time per case: {out['median_seconds_per_case']:.1f} s; each case's "
        "time scaled linearly to 60 s of 1 kHz data: "
        f"{out['median_seconds_per_60s_at_1khz']:.1f} s (a short or slow record's fixed "
        "costs scale up with it: `--timing` measures records of that length).",
        "",
    ]
    causes = out.get("misses_by_cause")
    if causes == {}:
        lines += ["No decidable case with an effect was missed.", ""]
    elif causes is not None:
        by_seed = {r["seed"]: r for r in out["cases_detail"]}
        lines += [
            "Why the misses miss (decidable cases with an effect not named first; "
            "`miss_cause` in the JSON, `benchmarks/hidden_effects.py`'s `miss_cause` for "
            "each cause's test): the data cannot decide the true effect, so it was not "
            "fitted; the truth itself does not beat the re-fitted nominal by "
            f"{100 * ORACLE_GAIN:g} % on the "
            "replay the diagnosis judges on (a Stribeck curve: its own running level); "
            "nothing to compare (the encoder's error, which no fit decides); on the fit "
            "windows the fits' own loss does not favour the truth over the nominal; the "
            "diagnosis's fit of the true effect gains under "
            f"{100 * REACHED:.0f} % of what the truth gains over the nominal there; it "
            "gains that there, but under that share of the truth's gain held out; or as "
            "good as the truth held out too, and judged otherwise by the verdict's rules:",
            "",
            "| cause | misses | seeds (named instead) |",
            "|---|---|---|",
        ]
        for cause, seeds in causes.items():
            named_as = ", ".join(f"{s} ({by_seed[s]['found'] or 'none'})" for s in seeds)
            lines.append(f"| {cause} | {len(seeds)} | {named_as} |")
        lines.append("")
    for nuisance, bins in out["per_nuisance"].items():
        lines += [f"By {nuisance}:", "", head, *(row(k, v) for k, v in bins.items()), ""]
    stribeck = [r for r in out["cases_detail"] if r["truth"] == "stribeck_friction"]
    if stribeck:
        lines += [
            "The Stribeck cases, and how much their breakaway bump shows against the "
            "same record's Coulomb twin (the running level alone): in closed loop (the "
            "twin test, counts of the case's encoder and V RMS of the input) and on the "
            "replay the diagnosis judges on (the truth's held-out gain over its twin, "
            "both in the project's simulator):",
            "",
            "| seed | plant | rate | encoder | named | bump: counts | bump: V RMS | "
            "bump: held-out gain on the replay |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in stribeck:
            nz, twin = r["nuisances"], r["twin"]
            bump = r.get("oracle_bump_gain")
            lines.append(
                f"| {r['seed']} | {nz['plant']} | {nz['rate_hz']:g} Hz | "
                f"{nz['resolution_m'] * 1e6:.0f} um | {r['found'] or 'none'} | "
                f"{twin.get('bump_counts', float('nan')):.0f} | "
                f"{twin.get('bump_u_rms_v', float('nan')):.3f} | "
                f"{'-' if bump is None else _pct(bump)} |"
            )
        lines.append("")
    if peer is not None:
        lines += [
            "Side by side with the peer (pysindy STLSQ, same cases, same candidate terms):",
            "",
            "| | right effect named first (all cases with an effect) | effect reported on "
            "no-effect cases |",
            "|---|---|---|",
            f"| telesurg diagnose | {_pct(out['hit_rate_all_with_effect'])} | "
            f"{_pct(out['false_positive_rate'])} |",
            f"| {peer['peer']} | {_pct(peer['hit_rate_all_with_effect'])} | "
            f"{_pct(peer['false_positive_rate'])} |",
            "",
        ]
    return "\n".join(lines)


#: The setting where the workflow's failures were first measured: the independent
#: plant's z axis under the paper's PI (gains stated) at 1 kHz for 60 s, the paper's
#: 0.3125 mm encoder, 0.02 V RMS of noise on the recorded input.
PAPER_ENCODER = Nuisances(plant="independent", input_noise_v=0.02)


def paper_encoder_case(seed: int, reference: str, settings: Settings | None = None) -> dict:
    """One Stribeck case in the :data:`PAPER_ENCODER` setting: the diagnosis's answer,
    and how much the breakaway bump shows against the same record's Coulomb twin (the
    running level alone): in closed loop (``twin``'s ``bump_counts`` of the encoder and
    ``bump_u_rms_v``) and on the replay the diagnosis judges on
    (``oracle_bump_gain``). A bump under 2 counts and 0.2 V RMS is below what the data
    can show, and Coulomb friction is then the data's answer."""
    row = one_case(
        seed, "stribeck_friction", nz=PAPER_ENCODER, reference=reference, settings=settings
    )
    bump = row["twin"]
    nan = float("nan")
    shows = (
        bump.get("bump_counts", nan) >= TWIN_COUNTS or bump.get("bump_u_rms_v", nan) >= TWIN_U_RMS_V
    )
    row["bump_shows"] = bool(shows)
    row.setdefault("oracle_bump_gain", None)
    row["verdict"] = (
        f"error: {row['error']}"
        if "error" in row
        else "found"
        if row["hit"]
        else "missed, the bump shows"
        if shows
        else f"{row['found'] or 'no effect'}: the bump is below what the data can show"
    )
    return row


def paper_encoder_study(
    n: int, first_seed: int, jobs: int, quiet: bool, settings: Settings | None = None
) -> dict:
    """:func:`paper_encoder_case` on ``n`` seeds, the point-to-point and multi-sine
    references in turn (the two of that first measurement)."""
    refs = ("point_to_point", "multisine")
    cases = [(first_seed + i, refs[i % 2]) for i in range(n)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(paper_encoder_case, s, r, settings) for s, r in cases]
        rows = [f.result() for f in tqdm(futures, disable=quiet, desc="paper encoder")]
    return {
        "setting": PAPER_ENCODER.summary(),
        "cases": len(rows),
        "found": sum(r["hit"] for r in rows),
        "bump_below_what_the_data_can_show": sum(not r["bump_shows"] for r in rows),
        "missed_although_the_bump_shows": sum((not r["hit"]) and r["bump_shows"] for r in rows),
        "rows": rows,
    }


def paper_encoder_markdown(study: dict) -> str:
    """The table of a :func:`paper_encoder_study` JSON."""
    lines = [
        *_settings_lines(study),
        "| seed | reference | named | effect: counts | effect: V RMS | bump: counts | "
        "bump: V RMS | bump: held-out gain on the replay | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in study["rows"]:
        t, g = (
            {"bump_counts": math.nan, "bump_u_rms_v": math.nan, **r["twin"]},
            r["oracle_bump_gain"],
        )
        lines.append(
            f"| {r['seed']} | {r['reference']} | {r['found'] or 'none'} | {t['counts']:.0f} | "
            f"{t['u_rms_v']:.3f} | {t['bump_counts']:.0f} | {t['bump_u_rms_v']:.3f} | "
            f"{'-' if g is None else f'{round(100 * g) + 0} %'} | {r['verdict']} |"
        )
    lines += [
        "",
        f"Found {study['found']} of {study['cases']}; the bump below what the data can "
        f"show in {study['bump_below_what_the_data_can_show']}; missed although it shows "
        f"in {study['missed_although_the_bump_shows']}.",
    ]
    return "\n".join(lines)


def timing_case(seed: int, effect: str | None, settings: Settings | None = None) -> dict:
    """CPU time of the whole workflow on case ``seed``'s nuisances made exactly 60 s
    at 1 kHz (the speed target's yardstick, measured rather than scaled from other lengths)."""
    nz = replace(nuisances_of(seed), rate_hz=1000.0, duration_s=60.0)
    case = make_case(seed, effect=effect, nuisances=nz)
    d = _diagnoser(nz, settings)
    t0 = time.process_time()
    try:
        rep = d.fit(case.recording).report()
        found = rep["effects"][0]["name"] if rep["effects"] else None
    except Undecidable:
        found = "cannot decide"
    seconds = time.process_time() - t0
    # The yardstick, in the same process: one simulation of the record by the env's
    # kernel (the axis with a Coulomb friction, so with the substeps most candidates
    # take), the best of three. The CPU seconds swing with the machine (by a third
    # here between runs); the workflow's cost in such simulations does not.
    rec = case.recording
    sim = AxisSimulator(paper_axis(nz.axis), dt=rec.dt, effects=[CoulombFriction(level_v=1.0)])
    one = math.inf
    for _ in range(3):
        t1 = time.process_time()
        sim.replay(rec.u, x0_m=float(rec.x[0]))
        one = min(one, time.process_time() - t1)
    return {
        "seed": seed,
        "truth": effect,
        "found": found,
        "samples": rec.n,
        "seconds": seconds,
        "replay_seconds": one,
        "replays_worth": seconds / one,
    }


#: The fields of Settings that the selection alone reads
#: (:func:`~telesurg_ident.verdict.choose`): the only ones ``--rescore`` can apply to
#: rows already judged. Every other field acts while the candidates are fitted and
#: judged, and is baked into the rows.
RESCORE_FIELDS = (
    "min_gain",
    "nested_v",
    "nested_fraction",
    "nested_gain",
    "n_bootstrap",
    "bootstrap_segments",
    "confidence",
    "pair_share_of_member",
    "weight_share",
    "weight_min_v",
)


def parse_settings(items: list[str]) -> Settings:
    """``Settings`` with the ``NAME=VALUE`` items changed; raises ``ValueError`` naming
    the item and what is allowed (a field of Settings, given once, a number in the
    field's range). What differs from the defaults: :func:`changed_settings`."""
    kinds = {f.name: type(getattr(Settings(), f.name)) for f in fields(Settings)}
    changed: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in kinds:
            raise ValueError(
                f"--setting {item!r}: expected NAME=VALUE with NAME one of "
                f"{', '.join(sorted(kinds))}"
            )
        if name in changed:
            raise ValueError(f"--setting {item!r}: {name} is given twice")
        try:
            if "_" in value:  # (float() would read 1_5 as 15)
                raise ValueError
            number = float(value)
        except ValueError:
            why = f"{value.strip()!r} is not a number"
            try:  # the field's own message names its range
                replace(Settings(), **{name: value.strip()})
            except (TypeError, ValueError) as err:
                why = str(err)
            raise ValueError(f"--setting {item!r}: {why}") from None
        changed[name] = int(number) if kinds[name] is int and number.is_integer() else number
        try:  # each field's range (Settings checks it), before any case runs
            replace(Settings(), **{name: changed[name]})
        except ValueError as err:
            raise ValueError(f"--setting {item!r}: {err}") from None
    return replace(Settings(), **changed)


def _emit(result: dict, out: Path | None) -> None:
    """Print ``result`` as JSON, and write it to ``out`` too if given."""
    text = json.dumps(result, indent=1)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
    print(text)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--cases", type=int, default=112, help="cases with the effects in turn (default: 112)"
    )
    p.add_argument(
        "--no-effect-cases",
        type=int,
        default=24,
        help="extra cases without an effect (default: 24; with the 1 in 8 of --cases, 38)",
    )
    p.add_argument(
        "--jobs", type=int, default=2, help="worker processes (default: 2, the CI machine's cores)"
    )
    p.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--markdown",
        type=Path,
        default=None,
        help="render the tables of an earlier --out JSON (and --peer's) as Markdown and exit "
        "(a --paper-encoder-stribeck JSON: its table)",
    )
    p.add_argument("--peer", type=Path, default=None, help="the peer's JSON, for --markdown")
    p.add_argument(
        "--first-seed",
        type=int,
        default=2000,
        help="seed of the first case (default: 2000, the committed benchmark's; the "
        "workflow's settings were chosen looking at seeds 2000-2135, so other seeds "
        "are the held-out check)",
    )
    p.add_argument(
        "--timing",
        type=int,
        default=0,
        help="instead of the benchmark, time the workflow on this many cases made exactly "
        "60 s at 1 kHz (one per effect in turn, then no effect; one worker, CPU seconds, "
        "and the same in simulations of the record by the env's kernel) and exit",
    )
    p.add_argument(
        "--paper-encoder-stribeck",
        type=int,
        default=0,
        help="instead of the benchmark, run this many Stribeck cases in the setting where "
        "the workflow's failures were first measured (the independent plant's z axis, the "
        "paper's PI at 1 kHz for 60 s, the paper's 0.3125 mm encoder, 0.02 V RMS of input "
        "noise; point-to-point and multi-sine references in turn), each with its Coulomb "
        "twin test, and exit",
    )
    p.add_argument(
        "--drop-ref",
        action="store_true",
        help="diagnose each case without its ref column and its controller's gains (a "
        "logger that kept t, u and x only: no loop law can take the input's noise out); "
        "the JSON says so ('drop_ref')",
    )
    p.add_argument(
        "--rows",
        type=Path,
        default=None,
        help="also keep each case's judged rows (its candidates' fits and held-out window "
        "losses) in this folder, one SEED.pkl a case, for --rescore",
    )
    p.add_argument(
        "--setting",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="run with this field of telesurg_ident.select.Settings changed (repeatable, "
        "each field once; e.g. fit_loss_power=1, min_gain=0.1); the JSON's 'settings' lists "
        "the changes and --rows keeps them with the rows. With --rescore only the "
        f"selection's own fields apply: {', '.join(RESCORE_FIELDS)}",
    )
    p.add_argument(
        "--rescore",
        type=Path,
        default=None,
        help="re-run only the selection (telesurg_ident.verdict.choose, as the code stands) "
        "on the rows "
        "an earlier --rows run kept in this folder, print the hit rate, the effects on "
        "no-effect cases and every changed answer, and exit: a selection rule tried on "
        "all cases in seconds, without fitting one",
    )
    args = p.parse_args()
    try:
        settings = parse_settings(args.setting)
    except ValueError as err:
        p.error(str(err))
    changed = changed_settings(settings)  # (what the JSON and the kept rows record)
    # Every check before anything runs or is written.
    modes = [
        flag
        for flag, on in (
            ("--rescore", args.rescore is not None),
            ("--markdown", args.markdown is not None),
            ("--timing", args.timing != 0),
            ("--paper-encoder-stribeck", args.paper_encoder_stribeck != 0),
        )
        if on
    ]
    if len(modes) > 1:
        p.error(f"{' and '.join(modes)}: give one of them")
    if args.drop_ref and modes:
        p.error(f"--drop-ref applies to the benchmark's cases only, not to {modes[0]}")
    for flag, value in (
        ("--first-seed", args.first_seed),
        ("--timing", args.timing),
        ("--paper-encoder-stribeck", args.paper_encoder_stribeck),
        ("--cases", args.cases),
        ("--no-effect-cases", args.no_effect_cases),
    ):
        if value < 0:
            p.error(f"{flag} must be >= 0, got {value}")
    if args.jobs < 1:
        p.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.rows is not None and modes:
        p.error(f"--rows: only the benchmark keeps rows, not {modes[0]}")
    if args.rows is not None and args.rows.exists() and not args.rows.is_dir():
        p.error(f"--rows: {args.rows} exists and is not a folder")
    if args.peer is not None and args.markdown is None:
        p.error("--peer: only --markdown reads a peer's JSON")
    if args.out is not None:
        if args.out.is_dir():
            p.error(f"--out: {args.out} is a folder; give a file name")
        there = args.out.parent
        while not there.exists():
            there = there.parent
        writable = (
            os.access(args.out, os.W_OK)
            if args.out.exists()
            else there.is_dir() and os.access(there, os.W_OK)
        )
        if not writable:
            p.error(f"--out: cannot write {args.out}")
    if args.markdown is not None:
        if changed or args.out is not None:
            p.error("--markdown only renders a JSON: --setting and --out do not apply")
        try:
            out = json.loads(args.markdown.read_text())
            peer = json.loads(args.peer.read_text()) if args.peer else None
            text = (
                paper_encoder_markdown(out)
                if "bump_below_what_the_data_can_show" in out
                else markdown(out, peer)
            )
        except (OSError, ValueError) as err:
            p.error(f"--markdown: {err}")
        print(text)
        return
    if args.rescore is not None:
        if not args.rescore.is_dir() or not any(args.rescore.glob("*.pkl")):
            p.error(f"--rescore: {args.rescore} holds no SEED.pkl rows of a --rows run")
        fitting = [k for k in changed if k not in RESCORE_FIELDS]
        if fitting:
            p.error(
                f"--rescore re-runs the selection only; {', '.join(fitting)} acts in the fit "
                f"(re-run the benchmark with it). With --rescore: {', '.join(RESCORE_FIELDS)}"
            )
        _emit({"settings": changed, **rescore(args.rescore, settings)}, args.out)
        return
    if args.paper_encoder_stribeck:
        study = paper_encoder_study(
            args.paper_encoder_stribeck, args.first_seed, args.jobs, args.quiet, settings
        )
        _emit({"settings": changed, **study}, args.out)
        return
    if args.timing:
        kinds = [*HIDDEN_EFFECTS, None]
        timed = []
        for i in tqdm(range(args.timing), disable=args.quiet, desc="60 s at 1 kHz"):
            timed.append(timing_case(args.first_seed + i, kinds[i % len(kinds)], settings))
        secs = [r["seconds"] for r in timed]
        worth = [r["replays_worth"] for r in timed]
        out_t = {
            "settings": changed,
            "median_seconds_60s_1khz": float(np.median(secs)),
            "max_seconds_60s_1khz": float(np.max(secs)),
            "median_replays_worth": float(np.median(worth)),
            "median_replay_seconds": float(np.median([r["replay_seconds"] for r in timed])),
            "cases": timed,
        }
        _emit(out_t, args.out)
        return
    if args.cases + args.no_effect_cases == 0:
        p.error("--cases and --no-effect-cases are both 0: no case to run")
    if args.rows is not None:
        args.rows.mkdir(parents=True, exist_ok=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    plan = [HIDDEN_EFFECTS[i % len(HIDDEN_EFFECTS)] for i in range(args.cases)]
    plan += [None] * args.no_effect_cases
    seeds = [args.first_seed + i for i in range(len(plan))]
    rows = []
    # Each finished case is also appended to OUT.partial.jsonl, so a long run can be
    # read while it goes (and what it did survives an interruption).
    partial = None if args.out is None else args.out.with_suffix(".partial.jsonl")
    if partial is not None:
        partial.write_text("")
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [
            pool.submit(one_case, s, e, args.rows, settings=settings, drop_ref=args.drop_ref)
            for s, e in zip(seeds, plan, strict=True)
        ]
        for fut in tqdm(as_completed(futures), total=len(plan), disable=args.quiet, desc="cases"):
            row = fut.result()
            rows.append(row)
            if partial is not None:
                with partial.open("a") as f:
                    f.write(json.dumps(row) + "\n")
    rows.sort(key=lambda r: r["seed"])
    out = {"settings": changed, **({"drop_ref": True} if args.drop_ref else {}), **summarize(rows)}
    text = json.dumps(out, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n")
        if partial is not None:
            partial.unlink()
    print(json.dumps({k: v for k, v in out.items() if k != "cases_detail"}, indent=1))


if __name__ == "__main__":
    main()
