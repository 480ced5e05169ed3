"""The human report of a diagnosis: terminal summary, Markdown and the plots a control
engineer looks at first (residual against velocity, position, time since the last
reversal, lagged input; nominal vs. extended on held-out data)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from telesurg_env.io import atomic_write_text
from telesurg_ident.diagnose import Diagnoser
from telesurg_ident.models import channel_residual
from telesurg_ident.verdict import Judged

__all__ = ["summary", "write_json", "write_report"]


def summary(d: Diagnoser, report: dict[str, Any]) -> str:
    """A few lines for the terminal."""
    unit = "N" if d.nominal == "linear" else "V"
    lines = [
        f"nominal ({d.nominal}) held-out channel error: "
        f"{report['gain']['heldout_pct_nominal']:.2f} %",
    ]
    if report["effects"]:
        for e in report["effects"]:
            # (+ 0.0: a level clipped at zero prints as 0, not -0.)
            params = ", ".join(f"{k}={v + 0.0:.4g}" for k, v in e["params"].items())
            # (The encoder's error has no fitted parameters: its evidence is counts.)
            fitted = f" ({params}; channel unit {unit})" if params else ""
            lines.append(f"effect found: {e['name']}{fitted}: {e.get('evidence', '')}")
        lines.append(
            f"extended model held-out error: {report['gain']['heldout_pct_extended']:.2f} % "
            f"({report['gain']['ratio']:.2f} x the nominal's)"
        )
    else:
        lines.append(_no_effect_line(report))
    for row in report.get("cannot_decide", []):
        lines.append(f"the data cannot decide {row['effect']}: {row['reason']}")
    inp = report.get("input")
    if inp is not None:
        lines.append(f"input: {inp['reason']}")
    cl = report["gain"].get("closed_loop")
    if cl is not None:
        lines.append(
            f"closed-loop re-simulation ({cl['data']}): {cl['rms_mm_nominal']:.2f} mm "
            f"RMS (nominal), {cl['rms_mm_extended']:.2f} mm (extended)"
        )
    enc = report.get("encoder_test")
    if enc is not None and not enc.get("decided"):
        lines.append(f"encoder direction error: {enc['reason']}")
    return "\n".join(lines)


def _no_effect_line(report: dict[str, Any]) -> str:
    """Why no effect is reported: the candidate that explains most of the nominal's
    held-out error, and the rule it failed (the verdict's own words,
    :func:`~telesurg_ident.verdict.rejection`). A new user's record whose nominal missed
    by 1044 % was told "the nominal structure fits", beside a candidate that gained
    98.6 % with its current limit at the end of its range."""
    rows = [
        r
        for r in report["ranking"]
        if r["structure"] != "nominal" and np.isfinite(r["heldout_gain"])
    ]
    if not rows:
        return "no effect found: no candidate could be judged"
    best = max(rows, key=lambda r: r["heldout_gain"])
    lo, hi = best["heldout_gain_ci95"]
    why = best.get("rejected") or "it adds too little over a simpler candidate"
    return (
        f"no effect found: the candidate with the largest held-out gain (the JSON's "
        f"ranking is by BIC), {best['structure']}, explains "
        f"{100 * best['heldout_gain']:.1f} % of the nominal's held-out error (95 % "
        f"interval {100 * lo:.1f} to {100 * hi:.1f} %); not reported: {why}"
    )


def _strict(value: Any) -> Any:
    """``value`` with every non-finite number as None (JSON has no NaN: a bare ``NaN``
    is refused by strict parsers) and numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, report: dict[str, Any]) -> None:
    """The machine-readable result (atomic write); a value that is not a finite number
    (a held-out error that could not be computed) is written as null."""
    text = json.dumps(
        _strict(report), indent=2, default=lambda o: _strict(float(o)), allow_nan=False
    )
    atomic_write_text(path, text + "\n")


def break_gaps(t: np.ndarray, *curves: np.ndarray) -> tuple[np.ndarray, ...]:
    """``t`` and ``curves`` with a NaN inserted wherever ``t`` jumps by more than 1.5
    of its median step, so that a plot breaks there instead of drawing a line across."""
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        return (t, *(np.asarray(c, dtype=float) for c in curves))
    gaps = np.flatnonzero(np.diff(t) > 1.5 * float(np.median(np.diff(t)))) + 1
    return tuple(np.insert(np.asarray(a, dtype=float), gaps, np.nan) for a in (t, *curves))


def _comparison(
    t: np.ndarray,
    curves: tuple[np.ndarray, np.ndarray, np.ndarray],
    errors: tuple[str, str],
    labels: tuple[str, str],
    title: str,
    path: Path,
) -> Path:
    """A PNG of measured vs. nominal vs. extended (their errors in the legend). Where
    ``t`` jumps by more than 1.5 of its usual step (between interleaved held-out blocks)
    the curves break instead of joining the blocks with a line."""
    import matplotlib.pyplot as plt

    t, *broken = break_gaps(t, *curves)
    curves = (broken[0], broken[1], broken[2])
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(t, curves[0], "k-", lw=1, label="measured")
    ax.plot(t, curves[1], "b--", lw=1, label=f"nominal ({errors[0]})")
    ax.plot(t, curves[2], "r-", lw=1, alpha=0.8, label=f"extended ({errors[1]})")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(d: Diagnoser, report: dict[str, Any], out_dir: Path) -> list[Path]:
    """``out_dir/diagnosis.md`` and its PNGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    base = d._base()
    sig = d.signals_.fit
    r, _ = channel_residual(sig, d.nominal_.fit, base)
    # Covariates at the residual's resolution (window means for the paper's model).
    v, x_w, t_w = sig.per_window(sig.v), sig.per_window(sig.x), sig.per_window(sig.t)
    # Time since the last reversal of the velocity.
    moving = np.abs(v) > 2e-3
    sgn = np.sign(v) * moving
    since = np.zeros_like(v)
    last_sign, last_t = 0.0, t_w[0]
    for k in range(v.size):
        if sgn[k] != 0 and sgn[k] != last_sign:
            last_sign, last_t = sgn[k], t_w[k]
        since[k] = t_w[k] - last_t
    unit = "N" if d.nominal == "linear" else "V"
    paths = []
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    pick = slice(None, None, max(1, v.size // 20000))
    axes[0, 0].plot(v[pick] * 1e3, r[pick], ".", ms=2, alpha=0.4)
    axes[0, 0].set_xlabel("velocity (mm/s)")
    axes[0, 0].set_title("nominal residual vs. velocity")
    axes[0, 1].plot(x_w[pick] * 1e3, r[pick] * np.sign(v[pick]), ".", ms=2, alpha=0.4)
    axes[0, 1].set_xlabel("position (mm)")
    axes[0, 1].set_title("residual x sign(velocity) vs. position")
    axes[1, 0].plot(since[pick], r[pick] * np.sign(v[pick]), ".", ms=2, alpha=0.4)
    axes[1, 0].set_xlabel("time since the last reversal (s)")
    axes[1, 0].set_xlim(0, min(2.0, float(np.max(since)) + 1e-3))
    axes[1, 0].set_title("residual x sign(velocity) vs. time since reversal")
    lags = np.arange(0, int(0.08 / sig.dt) + 1)
    u = sig.u - np.mean(sig.u)
    corr = [
        np.corrcoef(r, sig.per_window(np.r_[np.zeros(lag), u[: u.size - lag]]))[0, 1]
        for lag in lags
    ]
    axes[1, 1].plot(lags * sig.dt * 1e3, corr, "k-")
    axes[1, 1].set_xlabel("input lag (ms)")
    axes[1, 1].set_title("correlation of residual with lagged input")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in (axes[0, 0], axes[0, 1], axes[1, 0]):
        ax.set_ylabel(f"residual ({unit})")
    fig.suptitle("What the nominal model gets wrong (fit data)")
    fig.tight_layout()
    paths.append(out_dir / "residuals.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # Held-out: measured channel vs. nominal and extended predictions.
    ho = d.recordings_.heldout

    def heldout(row: Judged) -> tuple[Any, np.ndarray, np.ndarray]:
        # The held-out windows with the model's own motion (interleaved blocks of the
        # record), else the held-out recording.
        sig_h = row.heldout or d._signals(ho, row.fit)
        r_h, y_h = channel_residual(sig_h, row.fit, base)
        return sig_h, y_h, y_h - r_h

    sig_h, y, y_nom = heldout(d.nominal_)
    _, _, y_ext = heldout(d.extended_)
    t_h = sig_h.per_window(sig_h.t)
    n = int(np.searchsorted(t_h, t_h[0] + 5.0))
    g = report["gain"]
    paths.append(
        _comparison(
            t_h[:n],
            (y[:n], y_nom[:n], y_ext[:n]),
            (f"{g['heldout_pct_nominal']:.1f} %", f"{g['heldout_pct_extended']:.1f} %"),
            ("time (s)", f"channel ({unit})"),
            "Held-out windows: nominal vs. extended model (5 s from the first one)",
            out_dir / "heldout.png",
        )
    )
    cl = d.closed_loop_
    if cl is not None:
        paths.append(
            _comparison(
                ho.t - ho.t[0],
                (ho.x * 1e3, cl.x_nominal * 1e3, cl.x_extended * 1e3),
                (f"{cl.rms_mm_nominal:.2f} mm RMS", f"{cl.rms_mm_extended:.2f} mm RMS"),
                ("time (s)", "position (mm)"),
                f"Re-simulated in closed loop under the recording's PI ({cl.data})",
                out_dir / "closed_loop.png",
            )
        )
    md = [
        "# Diagnosis",
        "",
        "```",
        summary(d, report),
        "```",
        "",
        "The candidates by BIC on the held-out error. Significant: physical, no parameter "
        f"at an edge, a gain of {100 * d.min_gain_:g} % with its interval above zero. The "
        "first significant one is reported, except that a pair must also beat its best "
        f"member by {100 * d.min_gain_:g} % of the nominal's error (or "
        f"{100 * d.settings_.pair_share_of_member:g} % of the member's), and a bigger "
        "member of a friction family (Stribeck and asymmetric friction over Coulomb) its "
        f"simplest one by {100 * d.settings_.nested_gain:g} % of that one's error, each "
        "with an interval above zero; else the smaller one is reported.",
        "",
        "| structure | held-out gain | 95 % interval over segments | at edge | significant "
        "| reported |",
        "|---|---|---|---|---|---|",
    ]
    # The fitted effects reported (the encoder error is decided on counts, not ranked).
    reported = {e["name"] for e in report["effects"] if "heldout_gain" in e}
    for row in report["ranking"]:
        lo, hi = row["heldout_gain_ci95"]
        cells = (
            row["structure"],
            f"{row['heldout_gain']:+.3f}",
            f"{lo:+.3f} to {hi:+.3f}",
            ", ".join(row["at_edge"]) or "-",
            row["significant"],
            "yes" if reported and set(row["structure"].split("+")) == reported else "",
        )
        md.append("| " + " | ".join(map(str, cells)) + " |")
    md += ["", "![residuals](residuals.png)", "", "![held-out](heldout.png)", ""]
    if cl is not None:
        md += ["![closed loop](closed_loop.png)", ""]
    atomic_write_text(out_dir / "diagnosis.md", "\n".join(md))
    paths.append(out_dir / "diagnosis.md")
    return paths
