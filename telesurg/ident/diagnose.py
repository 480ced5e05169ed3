"""What the simulation gets wrong about a recording, why, and what fixing it gains.

:class:`Diagnoser` (scikit-learn style: ``fit`` / ``predict`` / ``score``; fitted
attributes end in ``_``):

1. fits the nominal structure (the paper's model, or a linear inertia + viscous +
   offset model) by least squares on the force/voltage channel, with standard errors;
2. keeps its residuals for the analysis (against velocity, its sign, position, time
   since the last reversal, lagged input) and the plots;
3. fits every candidate effect on top of the re-fitted nominal, one by one and in
   pairs of the best three, and ranks them by their error on held-out data (the last
   30 %, or a second recording) with a BIC penalty for their extra parameters; the best
   is reported only if it is significant (an F-test on the fit data, with the number
   of independent samples reduced for the filter's correlation, p < ``alpha``) and
   lowers the held-out error by at least ``min_gain``;
4. reports the held-out gain on the force channel (and, when the recording says which
   controller produced it, in closed-loop re-simulation).

The paper's encoder direction error is not a force-channel effect: it is decided by
whether the measured position keeps moving the old way after the command reverses
while the carriage moves (a quadrature encoder sees the coasting; the paper's
single-channel encoder counts it backwards).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from scipy import stats

from telesurg.ident.data import DataError, Recording
from telesurg.ident.models import (
    CANDIDATES,
    Fit,
    ModelSpec,
    Signals,
    channel_residual,
    evaluate,
    fit_model,
    physical,
    physically_valid,
    signals,
    simulate_velocity,
)
from telesurg_env.params import AxisParams, paper_axis

__all__ = ["Diagnoser", "NotFittedError"]


class NotFittedError(RuntimeError):
    """``predict``/``score`` called before ``fit``."""


def _effect_params(name: str, f: Fit) -> dict[str, float]:
    phys = physical(f.beta, f.spec.nominal)
    if name == "coulomb_friction":
        return {"level_v": phys["level"]}
    if name == "stribeck_friction":
        return {
            "running_v": phys["running"],
            "breakaway_excess_v": phys["breakaway_excess"],
            "stribeck_velocity_m_s": f.theta["stribeck_velocity_m_s"],
        }
    if name == "asymmetric_friction":
        return {"positive_v": phys["positive"], "negative_v": phys["negative"]}
    if name == "transport_delay":
        return {"delay_s": f.theta["delay_s"]}
    if name == "position_dependent_friction":
        return {
            "extra_v": phys["extra"],
            "center_m": f.theta["center_m"],
            "width_m": f.theta["width_m"],
        }
    if name == "current_limit":
        return {"limit_a": f.theta["limit_a"]}
    raise ValueError(name)


def _bic(sse: float, n: int, k: int, n_eff_factor: float) -> float:
    ne = max(n * n_eff_factor, k + 2.0)
    return ne * math.log(max(sse, 1e-300) / n) + k * math.log(ne)


class Diagnoser:
    """Diagnose a recording of one axis.

    Parameters
    ----------
    nominal : {"paper", "linear"}
        Nominal structure (``"linear"`` for a plant without the paper's deadzone,
        e.g. EMPS).
    candidates : sequence of str
        Effects to try (default: the library).
    base_params : AxisParams, optional
        Motor constants the current-limit candidate needs (back-EMF, resistance);
        default the paper's z axis.
    alpha : float
        Significance level of the F-test (default 1e-3).
    min_gain : float
        Smallest relative drop of the held-out error that counts (default 0.05).
    cutoff_hz : float, optional
        Low-pass cutoff of the derivative filter.
    """

    def __init__(
        self,
        nominal: str = "paper",
        *,
        candidates: tuple[str, ...] = CANDIDATES,
        base_params: AxisParams | None = None,
        alpha: float = 1e-3,
        min_gain: float = 0.05,
        cutoff_hz: float | None = None,
    ) -> None:
        if nominal not in ("paper", "linear"):
            raise ValueError(f"nominal must be 'paper' or 'linear', got {nominal!r}")
        unknown = set(candidates) - set(CANDIDATES)
        if unknown:
            raise ValueError(
                f"unknown candidate effects {sorted(unknown)}; known: {list(CANDIDATES)}"
            )
        self.nominal = nominal
        self.candidates = tuple(candidates)
        self.base_params = base_params or paper_axis("z")
        self.alpha = float(alpha)
        self.min_gain = float(min_gain)
        self.cutoff_hz = cutoff_hz

    # ---------------------------------------------------------------- fitting
    def _base(self) -> dict[str, float]:
        p = self.base_params
        return {
            "armature_resistance_ohm": p.armature_resistance_ohm,
            "back_emf_v_s_m": p.back_emf_v_s_rad / p.pitch_constant_m_rad,
        }

    def fit(self, recording: Recording, validation: Recording | None = None) -> Diagnoser:
        """Fit on ``recording`` (its first 70 % if no ``validation`` is given) and
        judge on the held-out data."""
        if validation is None:
            fit_rec, ho_rec = recording.split(0.7)
        else:
            fit_rec, ho_rec = recording, validation
        self._check(fit_rec)
        sig_f = signals(fit_rec, self.cutoff_hz)
        sig_h = signals(ho_rec, self.cutoff_hz)
        fs = 1.0 / fit_rec.dt
        fc = min(50.0, 0.2 * fs / 2) if self.cutoff_hz is None else self.cutoff_hz
        f_eff = min(1.0, 2 * fc / fs)
        base = self._base()
        nominal_spec = ModelSpec(self.nominal)
        nominal = fit_model(sig_f, nominal_spec, base, n_eff_factor=f_eff)
        fixed = {"deadzone_v": nominal.theta["deadzone_v"]} if self.nominal == "paper" else {}
        self._nominal_fit = nominal
        sig_f, sig_h = self._with_model(sig_f), self._with_model(sig_h)
        results: list[dict[str, Any]] = []

        single_theta: dict[str, dict[str, float]] = {}

        def judge(spec: ModelSpec) -> dict[str, Any]:
            # Pairs keep their members' nonlinear parameters from the single fits.
            extra: dict[str, float] = {}
            if len(spec.effects) > 1:
                for e in spec.effects:
                    extra.update(single_theta.get(e, {}))
            fit = (
                nominal
                if spec == nominal_spec
                else fit_model(sig_f, spec, base, fixed={**fixed, **extra}, n_eff_factor=f_eff)
            )
            if len(spec.effects) == 1:
                single_theta[spec.effects[0]] = {
                    k: v for k, v in fit.theta.items() if k != "deadzone_v"
                }
            sse_h, _, _ = evaluate(sig_h, fit, base)
            return {
                "spec": spec,
                "fit": fit,
                "sse_heldout": sse_h,
                "bic": _bic(sse_h, sig_h.v.size, fit.n_params, f_eff),
            }

        nominal_row = judge(nominal_spec)
        cands = [
            c for c in self.candidates if not (c == "current_limit" and self.nominal != "paper")
        ]
        singles = [judge(ModelSpec(self.nominal, (c,))) for c in cands]
        singles.sort(key=lambda r: r["bic"])
        # Pairs of the best three; the constant-level frictions are nested in one
        # another (Coulomb is Stribeck without the bump, and asymmetric with equal
        # sides), so pairs among them say nothing new.
        nested = {"coulomb_friction", "stribeck_friction", "asymmetric_friction"}
        pairs = [
            judge(ModelSpec(self.nominal, tuple(sorted((ea, eb)))))
            for i, a in enumerate(singles[:3])
            for b in singles[i + 1 : 3]
            if not {ea := a["spec"].effects[0], eb := b["spec"].effects[0]} <= nested
        ]
        results = sorted([*singles, *pairs], key=lambda r: r["bic"])
        for r in results:
            r["p_value"] = self._f_test(nominal, r["fit"], f_eff)
            r["heldout_gain"] = 1.0 - r["sse_heldout"] / nominal_row["sse_heldout"]
            r["valid"] = physically_valid(r["fit"])
            r["significant"] = bool(
                r["valid"]
                and r["p_value"] < self.alpha
                and r["heldout_gain"] >= self.min_gain
                and r["bic"] < nominal_row["bic"]
            )
        chosen = next((r for r in results if r["significant"]), None)
        # A pair is kept only if it beats its best single member significantly.
        if chosen is not None and len(chosen["spec"].effects) == 2:
            single = min(
                (r for r in singles if r["spec"].effects[0] in chosen["spec"].effects),
                key=lambda r: r["bic"],
            )
            if single["significant"] and (
                self._f_test(single["fit"], chosen["fit"], f_eff) >= self.alpha
                or 1.0 - chosen["sse_heldout"] / single["sse_heldout"] < self.min_gain
            ):
                chosen = single
        # Nested frictions: Coulomb is Stribeck without the bump and asymmetric friction
        # with equal sides; keep the bigger model only if it beats Coulomb clearly.
        coulomb = next((r for r in singles if r["spec"].effects == ("coulomb_friction",)), None)
        if (
            chosen is not None
            and coulomb is not None
            and coulomb["significant"]
            and chosen["spec"].effects in (("stribeck_friction",), ("asymmetric_friction",))
        ):
            over = 1.0 - chosen["sse_heldout"] / coulomb["sse_heldout"]
            if (
                over < self.min_gain
                or self._f_test(coulomb["fit"], chosen["fit"], f_eff) >= self.alpha
            ):
                chosen = coulomb
        self.nominal_ = nominal_row
        self.ranking_ = results
        self.chosen_ = chosen
        self.extended_ = chosen if chosen is not None else nominal_row
        self.encoder_ = self._encoder_test(fit_rec) if self.nominal == "paper" else None
        self.signals_ = {"fit": sig_f, "heldout": sig_h}
        self.recordings_ = {"fit": fit_rec, "heldout": ho_rec}
        self.effects_ = self._effects_list()
        return self

    def _with_model(self, sig: Signals) -> Signals:
        """Add the fitted nominal's open-loop velocity prediction (paper model)."""
        if self.nominal != "paper":
            return sig
        nominal = self._nominal_fit
        phys = physical(nominal.beta, "paper")
        v = simulate_velocity(sig.u, sig.dt, phys, nominal.theta["deadzone_v"])
        return replace(sig, v_model=sig.filt(v))

    def _signals(self, recording: Recording) -> Signals:
        return self._with_model(signals(recording, self.cutoff_hz))

    def _check(self, rec: Recording) -> None:
        v = np.diff(rec.x)
        if not (np.any(v > 0) and np.any(v < 0)):
            raise DataError(
                f"{rec.name}: the position never reverses: friction that depends on the "
                "direction of motion cannot be decided from this data"
            )

    def _f_test(self, small: Fit, big: Fit, f_eff: float) -> float:
        n = small.n * f_eff
        k = big.n_params - small.n_params
        if k <= 0 or big.sse >= small.sse:
            return 1.0
        f = ((small.sse - big.sse) / k) / (big.sse / max(n - big.n_params, 1.0))
        return float(stats.f.sf(f, k, max(n - big.n_params, 1.0)))

    def _encoder_test(self, rec: Recording) -> dict[str, Any]:
        """After each reversal of the command while the carriage moves, does the
        measured position go on the old way for the coasting the model predicts?"""
        p = self.base_params
        res = p.encoder_resolution_m
        # Velocity before each reversal: the encoder counted the right way up to then.
        sig = signals(rec, self.cutoff_hz).v
        tau = p.time_constant_s
        u, x = rec.u, rec.x
        flips = np.flatnonzero(np.sign(u[1:]) * np.sign(u[:-1]) < 0) + 1
        expected = 0.0
        observed = 0.0
        window = max(3, int(round(6 * tau / rec.dt)))
        for k in flips:
            if k < 2 or k + window >= u.size:
                continue
            v0 = sig[k - 1]
            if v0 * u[k - 1] <= 0 or abs(v0) < 1e-3:
                continue
            v_inf = (u[k] if abs(u[k]) >= p.deadzone_v else 0.0) / p.k1_v_s_m
            if v_inf == 0.0:
                coast = tau * abs(v0)
            else:
                t_star = tau * math.log(1 - v0 / v_inf) if v0 / v_inf < 0 else 0.0
                coast = abs(tau * v0 + v_inf * t_star)
            expected += coast / res
            seg = x[k - 1 : k + window] - x[k - 1]
            observed += max(0.0, float(np.max(seg * np.sign(v0)))) / res
        if expected < 5:
            return {
                "decided": False,
                "present": None,
                "expected_counts": expected,
                "observed_counts": observed,
                "reason": "too few reversals of the command while moving: the data cannot decide",
            }
        present = observed < 0.2 * expected
        p_value = float(stats.poisson.cdf(observed, 0.5 * expected)) if present else 1.0
        return {
            "decided": True,
            "present": bool(present),
            "expected_counts": expected,
            "observed_counts": observed,
            "p_value": p_value,
        }

    def _effects_list(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        if self.encoder_ is not None and self.encoder_.get("present"):
            out.append(
                {
                    "name": "encoder_direction_error",
                    "params": {},
                    "p_value": self.encoder_["p_value"],
                    "evidence": {k: v for k, v in self.encoder_.items() if k != "present"},
                }
            )
        if self.chosen_ is not None:
            f = self.chosen_["fit"]
            for name in f.spec.effects:
                out.append(
                    {
                        "name": name,
                        "params": {k: float(v) for k, v in _effect_params(name, f).items()},
                        "p_value": self.chosen_["p_value"],
                        "heldout_gain": self.chosen_["heldout_gain"],
                    }
                )
        return out

    # --------------------------------------------------------------- results
    def _require(self) -> None:
        if not hasattr(self, "extended_"):
            raise NotFittedError("this Diagnoser is not fitted yet: call fit(recording) first")

    def predict(self, recording: Recording, *, model: str = "extended") -> np.ndarray:
        """The channel (V or N) the fitted model predicts for ``recording``'s motion."""
        self._require()
        row = self.extended_ if model == "extended" else self.nominal_
        r, y = channel_residual(self._signals(recording), row["fit"], self._base())
        return y - r

    def error_pct(self, recording: Recording, *, model: str = "extended") -> float:
        """Relative channel error ``100 ||y - y_hat|| / ||y||`` (the EMPS measure)."""
        self._require()
        row = self.extended_ if model == "extended" else self.nominal_
        r, y = channel_residual(self._signals(recording), row["fit"], self._base())
        return float(100 * np.linalg.norm(r) / np.linalg.norm(y))

    def score(self, recording: Recording) -> float:
        """Coefficient of determination R^2 of the extended model on the channel."""
        self._require()
        r, y = channel_residual(self._signals(recording), self.extended_["fit"], self._base())
        return float(1 - np.sum(r**2) / np.sum((y - np.mean(y)) ** 2))

    def report(self) -> dict[str, Any]:
        """The JSON-able result: effects (best first), nominal, extended and the gain."""
        self._require()
        ho = self.recordings_["heldout"]

        def model(row: dict[str, Any], name: str) -> dict[str, Any]:
            f: Fit = row["fit"]
            return {
                "structure": f.spec.name,
                "params": {**physical(f.beta, f.spec.nominal), **f.theta},
                "std": f.beta_std,
                "error": {
                    "heldout_rms": math.sqrt(row["sse_heldout"] / self.signals_["heldout"].v.size),
                    "heldout_pct": self.error_pct(ho, model=name),
                },
            }

        nom = model(self.nominal_, "nominal")
        ext = model(self.extended_, "extended")
        return {
            "effects": self.effects_,
            "nominal": nom,
            "extended": ext,
            "gain": {
                "heldout_pct_nominal": nom["error"]["heldout_pct"],
                "heldout_pct_extended": ext["error"]["heldout_pct"],
                "ratio": ext["error"]["heldout_pct"] / nom["error"]["heldout_pct"],
            },
            "ranking": [
                {
                    "structure": r["spec"].name,
                    "bic": r["bic"],
                    "heldout_gain": r["heldout_gain"],
                    "p_value": r["p_value"],
                    "significant": r["significant"],
                }
                for r in self.ranking_
            ],
            "encoder_test": self.encoder_,
        }
