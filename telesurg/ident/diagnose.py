"""What the simulation gets wrong about a recording, why, and what fixing it gains.

:class:`Diagnoser` (scikit-learn style: ``fit`` / ``predict`` / ``score``; fitted
attributes end in ``_``):

1. fits the nominal structure by least squares with standard errors: the paper's model
   as an output error on the travel over short windows of the encoder's own counts
   (:mod:`telesurg.ident.models`), or a linear inertia + viscous + offset model on the
   force channel;
2. keeps its residuals for the analysis (against velocity, its sign, position, time
   since the last reversal, lagged input) and the plots;
3. fits every candidate effect on top of the re-fitted nominal, one by one and in
   pairs of the best three, and ranks them by their error on held-out data (the last
   30 %, or a second recording) with a BIC penalty for their extra parameters; the best
   is reported only if it is significant (an F-test on the fit data, p < ``alpha``),
   physical, and lowers the held-out error by at least ``min_gain``; a friction
   candidate of the paper's model is refined on its own simulated motion
   (:meth:`Diagnoser._output_error`);
4. reports the held-out gain on the force channel and, when the recording says which
   PI produced it, in closed-loop re-simulation (:mod:`telesurg.ident.resim`).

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
from scipy.optimize import least_squares

from telesurg.ident.data import DataError, Recording
from telesurg.ident.models import (
    CANDIDATES,
    CURRENT_LIMIT_GRID_A,
    FRICTION_KEYS,
    STRIBECK_VELOCITY_RANGE_M_S,
    Fit,
    ModelSpec,
    Signals,
    channel_residual,
    design,
    effect_params,
    effects_of,
    evaluate,
    fit_model,
    physical,
    physically_valid,
    pins_gravity,
    signals,
    simulate_velocity,
)
from telesurg.ident.resim import axis_params, encoder_resolution, resimulate
from telesurg_env.effects import Effect, EncoderDirectionError, combined_friction
from telesurg_env.ops import SCALAR
from telesurg_env.params import AxisParams, paper_axis

__all__ = ["Diagnoser", "NotFittedError"]


class NotFittedError(RuntimeError):
    """``predict``/``score`` called before ``fit``."""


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
        Low-pass cutoff of the derivative filter (``"linear"``).
    window_s : float
        Window of the position-increment form of the paper's model (default 0.05 s):
        long enough that an encoder count's rounding is small beside the travel, short
        enough that the input's detail is not averaged away.
    refine : int
        Refinement passes of a state-dependent candidate (default 1): refit with
        the friction columns evaluated on the candidate's own predicted velocity.
    resimulate_closed_loop : bool
        Also judge nominal and extended models by re-simulating the held-out data in
        closed loop (paper nominal, when the recording has ``ref`` and its PI gains).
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
        window_s: float = 0.05,
        refine: int = 1,
        resimulate_closed_loop: bool = True,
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
        if not window_s > 0:
            raise ValueError(f"window_s must be > 0 s, got {window_s!r}")
        self.window_s = float(window_s)
        self.refine = int(refine)
        self.resimulate_closed_loop = bool(resimulate_closed_loop)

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
        # A candidate's first pass switches its friction on the measured velocity; the
        # refinements on the candidate's own predicted one (Signals.v_model).
        raw_f = self._raw_signals(fit_rec)
        raw_h = self._raw_signals(ho_rec)
        if self.nominal == "paper":
            f_eff = 1.0  # one sample per window
        else:
            fs = 1.0 / fit_rec.dt
            fc = min(50.0, 0.2 * fs / 2) if self.cutoff_hz is None else self.cutoff_hz
            f_eff = min(1.0, 2 * fc / fs)
        base = self._base()
        nominal_spec = ModelSpec(self.nominal)
        nominal = fit_model(raw_f, nominal_spec, base, n_eff_factor=f_eff)
        fixed = (
            {k: nominal.theta[k] for k in ("deadzone_v", "tau_s")}
            if self.nominal == "paper"
            else {}
        )
        self._nominal_fit = nominal

        single_theta: dict[str, dict[str, float]] = {}

        def judge(spec: ModelSpec) -> dict[str, Any]:
            # Pairs keep their members' nonlinear parameters from the single fits.
            extra: dict[str, float] = {}
            if len(spec.effects) > 1:
                for e in spec.effects:
                    extra.update(single_theta.get(e, {}))
            fixed_here = {**fixed, **extra}
            if self.nominal == "paper":
                # tau is re-fitted for every candidate; it starts from the axis's own
                # (an effect the nominal lacks distorts the nominal's, up to the bound).
                fixed_here["tau_s"] = self.base_params.time_constant_s
            if pins_gravity(spec):
                fixed_here["gravity_v"] = self.base_params.gravity_v
            if spec == nominal_spec:
                fit, sh = nominal, raw_h
            else:
                if spec.effects == ("current_limit",) and self.nominal == "paper":
                    fit = self._fit_current_limit(raw_f, spec, fixed_here, f_eff)
                else:
                    fit = fit_model(
                        raw_f, spec, base, fixed=fixed_here, n_eff_factor=f_eff, free_tau=True
                    )
                sh = raw_h
                if self.nominal == "paper" and self._state_dependent(spec):
                    # Output-error refinement: the friction columns' state (velocity)
                    # from the candidate's own prediction, not the nominal's.
                    for _ in range(self.refine):
                        if not physically_valid(fit):
                            break  # not what it claims to be: nothing to simulate
                        sf = self._with_model(raw_f, fit)
                        fixed_here = {**fixed_here, "tau_s": fit.theta["tau_s"]}
                        fit = fit_model(
                            sf,
                            spec,
                            base,
                            fixed=fixed_here,
                            n_eff_factor=f_eff,
                            free_tau=True,
                            around=fit.theta,
                        )
                    fit = self._output_error(raw_f, fit, f_eff)
                    if physically_valid(fit):
                        sh = self._with_model(raw_h, fit)
            if len(spec.effects) == 1:
                single_theta[spec.effects[0]] = {
                    k: v for k, v in fit.theta.items() if k not in fixed and k != "gravity_v"
                }
            sse_h, y_h, _ = evaluate(sh, fit, base)
            return {
                "spec": spec,
                "fit": fit,
                "sse_heldout": sse_h,
                "n_heldout": y_h.size,
                "bic": _bic(sse_h, y_h.size, fit.n_params, f_eff),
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
        # A bigger model is kept over a smaller one only if it is significantly better
        # and, held out, either explains min_gain more of the nominal's error or halves
        # the smaller one's (a fine encoder leaves Coulomb friction's residual of a
        # Stribeck curve far under 5 % of the nominal's error, but far above its noise).
        sse_nominal = nominal_row["sse_heldout"]

        def explains_more(small: dict[str, Any], big: dict[str, Any]) -> bool:
            gained = small["sse_heldout"] - big["sse_heldout"]
            enough = gained >= self.min_gain * sse_nominal or gained >= 0.5 * small["sse_heldout"]
            return bool(enough and self._f_test(small["fit"], big["fit"], f_eff) < self.alpha)

        # A pair is kept only if it beats its best single member so.
        if chosen is not None and len(chosen["spec"].effects) == 2:
            single = min(
                (r for r in singles if r["spec"].effects[0] in chosen["spec"].effects),
                key=lambda r: r["bic"],
            )
            if single["significant"] and not explains_more(single, chosen):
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
            if not explains_more(coulomb, chosen):
                chosen = coulomb
        chosen = self._weight_check(chosen, singles)
        self.nominal_ = nominal_row
        self._singles = singles
        self.ranking_ = results
        self.chosen_ = chosen
        self.extended_ = chosen if chosen is not None else nominal_row
        # The encoder test fits nothing, so it reads all the data.
        self.encoder_ = self._encoder_test([fit_rec, ho_rec]) if self.nominal == "paper" else None
        self.signals_ = {"fit": raw_f, "heldout": raw_h}
        self.recordings_ = {"fit": fit_rec, "heldout": ho_rec}
        self.effects_ = self._effects_list()
        self.closed_loop_ = self._closed_loop(ho_rec) if self.resimulate_closed_loop else None
        return self

    def model_params(self, model: str = "extended") -> tuple[AxisParams, list[Effect]]:
        """The fitted model as the simulator takes it: axis parameters (``base_params``
        with the fitted K1, K2, K3g and deadzone) and the found effects' plug-ins, ready
        for ``gym.make("TeleSurg/LeadScrew-v0", params=..., effects=...)``."""
        self._require()
        if self.nominal != "paper":
            raise ValueError("model_params needs the paper's nominal structure")
        fit = (self.extended_ if model == "extended" else self.nominal_)["fit"]
        phys = physical(fit.beta, "paper", fit.theta)
        effects = effects_of(fit)
        if model == "extended" and self.encoder_ is not None and self.encoder_.get("present"):
            effects.append(EncoderDirectionError())
        return axis_params(self.base_params, phys, fit.theta["deadzone_v"]), effects

    def resimulate(self, recording: Recording, *, model: str = "extended") -> np.ndarray:
        """The encoder reading the fitted model predicts for ``recording`` in closed loop
        under the recording's own PI (``recording.ref`` and ``.controller`` needed)."""
        params, effects = self.model_params(model)
        return resimulate(recording, params, effects)

    def _closed_loop(self, rec: Recording) -> dict[str, Any] | None:
        """Held-out position error in closed-loop re-simulation, nominal vs. extended
        (None when the recording does not say what tracked what)."""
        if self.nominal != "paper" or rec.ref is None or not rec.controller:
            return None
        out: dict[str, Any] = {}
        for model in ("nominal", "extended"):
            x_sim = self.resimulate(rec, model=model)
            out[f"rms_mm_{model}"] = float(1e3 * np.sqrt(np.mean((x_sim - rec.x) ** 2)))
            out[f"x_{model}"] = x_sim
        out["ratio"] = out["rms_mm_extended"] / max(out["rms_mm_nominal"], 1e-12)
        return out

    def _output_error(self, raw: Signals, fit: Fit, f_eff: float) -> Fit:
        """Least squares on the model's own travel: the amplitudes, ``tau`` and the
        effect's continuous parameters (current limit, Stribeck velocity), with the
        friction's switch (when and for how long the carriage moves) simulated by the
        same parameters, not held from an earlier pass. Friction amplitudes are bounded
        to >= 0. Two starts: the fit so far, and the base axis's own K1, tau and weight
        (the paper's constants, with the fit's friction); the better one is kept.

        (The refinement passes before it only move the switch to the last fit's; their
        fixed points need not minimise the error, and with a large friction they do
        not: friction, K1 and tau trade off at every stop.)
        """
        base = self._base()
        names = list(fit.columns)
        n_amp = len(names)
        extra = [k for k in ("limit_a", "stribeck_velocity_m_s") if k in fit.theta]
        ranges = {
            "limit_a": (CURRENT_LIMIT_GRID_A[0], CURRENT_LIMIT_GRID_A[-1]),
            "stribeck_velocity_m_s": STRIBECK_VELOCITY_RANGE_M_S,
        }

        def model(p: np.ndarray) -> Fit:
            theta = {**fit.theta, "tau_s": float(p[n_amp])}
            theta.update({k: float(v) for k, v in zip(extra, p[n_amp + 1 :], strict=True)})
            beta = dict(zip(names, map(float, p[:n_amp]), strict=True))
            return replace(fit, theta=theta, beta=beta)

        def resid(p: np.ndarray) -> np.ndarray:
            f = model(p)
            with np.errstate(all="ignore"):
                y, x, _ = design(self._with_model(raw, f), f.spec, f.theta, base)
                r = y - x @ p[:n_amp]
            return np.where(np.isfinite(r), r, 1.0)  # 1 m: far off, still finite

        p_fit = np.array(
            [*(fit.beta[n] for n in names), fit.theta["tau_s"], *(fit.theta[k] for k in extra)]
        )
        lo = np.full(p_fit.size, -np.inf)
        hi = np.full(p_fit.size, np.inf)
        # 1/K1 within a factor of 3 of the linear fit's; friction >= 0; tau 1-10 ms.
        inv_k1 = max(p_fit[0], 1e-6)
        lo[0], hi[0] = inv_k1 / 3, 3 * inv_k1
        for i, n in enumerate(names):
            if n in FRICTION_KEYS:
                hi[i] = 0.0  # columns oppose the motion: amplitude = -friction / K1
        lo[n_amp], hi[n_amp] = 1e-3, 1e-2
        for i, k in enumerate(extra):
            lo[n_amp + 1 + i], hi[n_amp + 1 + i] = ranges[k]
        # The prior start: the base axis's K1, tau and weight, the fit's friction (V).
        p_base = self.base_params
        k1_fit = 1.0 / inv_k1
        p_prior = p_fit.copy()
        p_prior[0] = 1.0 / p_base.k1_v_s_m
        p_prior[n_amp] = p_base.time_constant_s
        for i, n in enumerate(names):
            if n == "gravity_over_k1":
                p_prior[i] = -p_base.gravity_v / p_base.k1_v_s_m
            elif n in FRICTION_KEYS:
                p_prior[i] = p_fit[i] * k1_fit / p_base.k1_v_s_m
        best = None
        for start in (p_fit, p_prior):
            x0 = np.clip(start, lo, hi)
            try:
                sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", max_nfev=60)
            except (ValueError, np.linalg.LinAlgError):
                continue
            if best is None or sol.cost < best.cost:
                best = sol
        if best is None:
            return fit
        out = model(best.x)
        sse = float(best.fun @ best.fun)
        if not (sse < fit.sse or not physically_valid(fit)):
            return fit
        sigma2 = sse / max(fit.n - best.x.size, 1)
        try:
            cov = np.linalg.inv(best.jac.T @ best.jac) * sigma2 / max(f_eff, 1e-9)
            std = np.sqrt(np.clip(np.diag(cov)[:n_amp], 0, None))
        except np.linalg.LinAlgError:
            std = np.full(n_amp, np.nan)
        return replace(out, sse=sse, beta_std=dict(zip(names, map(float, std), strict=True)))

    def _fit_current_limit(
        self, raw: Signals, spec: ModelSpec, fixed: dict[str, float], f_eff: float
    ) -> Fit:
        """The current limit changes the speed it is judged at (the back-EMF), so each
        limit on the grid is fitted with the speed the nominal predicts under that
        limit: a self-consistent grid (one open-loop simulation per limit)."""
        base = self._base()
        best: Fit | None = None
        for limit in CURRENT_LIMIT_GRID_A:
            trial = replace(self._nominal_fit, spec=spec, theta={**self._nominal_fit.theta})
            trial.theta["limit_a"] = float(limit)
            sig = self._with_model(raw, trial)
            f = fit_model(
                sig, spec, base, fixed={**fixed, "limit_a": float(limit)}, n_eff_factor=f_eff
            )
            if best is None or f.sse < best.sse:
                best = f
        assert best is not None
        return best

    def _weight_check(
        self, chosen: dict[str, Any] | None, singles: list[dict[str, Any]]
    ) -> dict[str, Any] | None:
        """A direction-independent friction that needs an implausible weight is an
        asymmetric friction (see :func:`~telesurg.ident.models.pins_gravity`): the
        weight term ``K3 g`` may be off the carriage's by half (at least 0.05 V) before
        the difference counts as friction that depends on direction."""
        if chosen is None or self.nominal != "paper":
            return chosen
        if chosen["spec"].effects not in (("coulomb_friction",), ("stribeck_friction",)):
            return chosen
        f = chosen["fit"]
        g_fit = physical(f.beta, "paper", f.theta)["K3g_v"]
        g0 = self.base_params.gravity_v
        asym = next((r for r in singles if r["spec"].effects == ("asymmetric_friction",)), None)
        if asym is not None and asym["significant"] and abs(g_fit - g0) > max(0.5 * g0, 0.05):
            return asym
        return chosen

    @staticmethod
    def _state_dependent(spec: ModelSpec) -> bool:
        return any(e != "transport_delay" for e in spec.effects)

    def _with_model(self, sig: Signals, fit: Fit | None = None) -> Signals:
        """Add a fitted model's open-loop velocity prediction (paper model; default the
        nominal's)."""
        if self.nominal != "paper":
            return sig
        fit = fit or self._nominal_fit
        phys = physical(fit.beta, "paper", fit.theta)
        motion = simulate_velocity(
            sig.u,
            sig.dt,
            phys,
            fit.theta["deadzone_v"],
            effects=effects_of(fit),
            x=sig.x,
            base=self._base(),
        )
        return replace(
            sig,
            v_model=motion.v,
            m_model=motion.moving,
            v_sub=motion.v_sub,
            m_sub=motion.m_sub,
        )

    def _raw_signals(self, recording: Recording) -> Signals:
        if self.nominal != "paper":
            return signals(recording, self.cutoff_hz)
        p = self.base_params
        return signals(recording, self.cutoff_hz, self.window_s, (p.travel_min_m, p.travel_max_m))

    def _signals(self, recording: Recording, fit: Fit | None = None) -> Signals:
        return self._with_model(self._raw_signals(recording), fit)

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

    def _coasting_travel(self, rec: Recording) -> tuple[float, float]:
        """Travel (m) the model expects the carriage to coast on after each reversal of
        the command while it moves, and the travel the record shows going on the old
        way (a single-channel encoder counts it backwards instead)."""
        fit = self.extended_["fit"]
        phys = physical(fit.beta, "paper", fit.theta)
        k1, tau, g = phys["K1_v_s_m"], fit.theta["tau_s"], phys["K3g_v"]
        dz, delay = fit.theta["deadzone_v"], fit.theta.get("delay_s", 0.0)
        effects = effects_of(fit)
        friction = combined_friction(effects) or (lambda ops, speed, direction, x: 0.0)
        u, x = rec.u, rec.x
        flips = np.flatnonzero(np.sign(u[1:]) * np.sign(u[:-1]) < 0) + 1
        back = max(2, int(round(0.02 / rec.dt)))  # speed before: over the last 20 ms
        window = max(3, int(round(6 * tau / rec.dt)))
        expected = observed = 0.0
        for k in flips:
            if k <= back or k + window >= u.size:
                continue
            v0 = (x[k] - x[k - back]) / (back * rec.dt)  # causal: not smeared by the flip
            if v0 * u[k - 1] <= 0 or abs(v0) < 1e-2:
                continue
            # The fitted model's stop: the new drive, the weight while driven, and the
            # friction (at half the speed: it is passed through on the way down).
            d = math.copysign(1.0, v0)
            f = friction(SCALAR, 0.5 * abs(v0), d, float(x[k]))
            c = (u[k] - g if abs(u[k]) >= dz else 0.0) - d * f
            v_inf = c / k1
            if v_inf * v0 > 0:
                continue  # the model does not stop it: no prediction
            if v_inf == 0.0:
                coast = tau * abs(v0)
            else:
                coast = abs(tau * v0 + v_inf * tau * math.log(1 - v0 / v_inf))
            expected += coast + abs(v0) * delay  # the dead time: on the old way meanwhile
            seg = x[k : k + window] - x[k]
            observed += max(0.0, float(np.max(seg * np.sign(v0))))
        return expected, observed

    def _encoder_test(self, recs: list[Recording]) -> dict[str, Any]:
        """After each reversal of the command while the carriage moves, does the
        measured position go on the old way for the coasting the model predicts (the
        extended model: its friction stops the carriage sooner, its dead time later)?
        Counted in the record's own encoder counts (its smallest step; 5 um when the
        readings are not quantised)."""
        res = min(encoder_resolution(r.x) or 5e-6 for r in recs)
        expected = observed = 0.0
        for rec in recs:
            e, o = self._coasting_travel(rec)
            expected += e / res
            observed += o / res
        if expected < 4:
            return {
                "decided": False,
                "present": None,
                "expected_counts": expected,
                "observed_counts": observed,
                "reason": "too few reversals of the command while moving: the data cannot decide",
            }
        # A quadrature encoder shows most of the expected coasting, the single-channel
        # one next to none: the threshold sits between.
        present = observed < 0.4 * expected
        p_value = float(stats.poisson.cdf(observed, 0.5 * expected)) if present else 1.0
        return {
            "decided": True,
            "present": bool(present),
            "expected_counts": expected,
            "observed_counts": observed,
            "p_value": p_value,
        }

    def _effects_list(self) -> list[dict[str, Any]]:
        """Best first: the fitted effects (a pair's members by their own held-out gain),
        validated on held-out data, then the encoder error, decided on counts."""
        out: list[dict[str, Any]] = []
        if self.chosen_ is not None:
            f = self.chosen_["fit"]
            gain = {r["spec"].effects[0]: r["heldout_gain"] for r in self._singles}
            for name in sorted(f.spec.effects, key=lambda e: -gain.get(e, 0.0)):
                out.append(
                    {
                        "name": name,
                        "params": {k: float(v) for k, v in effect_params(name, f).items()},
                        "p_value": self.chosen_["p_value"],
                        "heldout_gain": self.chosen_["heldout_gain"],
                    }
                )
        if self.encoder_ is not None and self.encoder_.get("present"):
            out.append(
                {
                    "name": "encoder_direction_error",
                    "params": {},
                    "p_value": self.encoder_["p_value"],
                    "evidence": {k: v for k, v in self.encoder_.items() if k != "present"},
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
        r, y = channel_residual(self._signals(recording, row["fit"]), row["fit"], self._base())
        return y - r

    def error_pct(self, recording: Recording, *, model: str = "extended") -> float:
        """Relative channel error ``100 ||y - y_hat|| / ||y||`` (the EMPS measure)."""
        self._require()
        row = self.extended_ if model == "extended" else self.nominal_
        r, y = channel_residual(self._signals(recording, row["fit"]), row["fit"], self._base())
        return float(100 * np.linalg.norm(r) / np.linalg.norm(y))

    def score(self, recording: Recording) -> float:
        """Coefficient of determination R^2 of the extended model on the channel."""
        self._require()
        fit = self.extended_["fit"]
        r, y = channel_residual(self._signals(recording, fit), fit, self._base())
        return float(1 - np.sum(r**2) / np.sum((y - np.mean(y)) ** 2))

    def report(self) -> dict[str, Any]:
        """The JSON-able result: effects (best first), nominal, extended and the gain."""
        self._require()
        ho = self.recordings_["heldout"]

        def model(row: dict[str, Any], name: str) -> dict[str, Any]:
            f: Fit = row["fit"]
            return {
                "structure": f.spec.name,
                "params": {**physical(f.beta, f.spec.nominal, f.theta), **f.theta},
                "std": f.beta_std,
                "error": {
                    "heldout_rms": math.sqrt(row["sse_heldout"] / row["n_heldout"]),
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
                "closed_loop": None
                if self.closed_loop_ is None
                else {k: v for k, v in self.closed_loop_.items() if not k.startswith("x_")},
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
