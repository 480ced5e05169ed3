"""The estimation stage: a candidate's fit refined on the simulator's own motion.

:func:`~telesurg_ident.models.fit_model` fits a candidate by regression on the record's
windows (the friction switched on the measured velocity). A state-dependent friction
switches where the *model's* carriage moves, which a regression on the measured motion
does not see: :class:`Estimator` replays each fit in the project's own simulator
(:meth:`telesurg_env.simulator.AxisSimulator.replay`, one physics with the envs), re-fits
it on that motion, and polishes its levels, nonlinear parameters and threshold on the
simulated travel. Every pass is scored by that travel against the record, and a pass is
kept only if it scores better.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from telesurg_env.effects import EFFECTS
from telesurg_env.params import AxisParams
from telesurg_env.simulator import AxisSimulator, Replay
from telesurg_ident.models import (
    DEADZONE_RANGE_V,
    Fit,
    ModelSpec,
    Signals,
    effects_of,
    fit_model,
    is_scale,
    physical,
    physically_valid,
    pins_gravity,
    search_ranges,
    simulated_travel,
)
from telesurg_ident.resim import axis_params
from telesurg_ident.search import nelder_mead
from telesurg_ident.select import Settings, scored_only, window_loss
from telesurg_ident.verdict import Judged

__all__ = ["Estimator", "axis_constants"]


def axis_constants(p: AxisParams) -> dict[str, float]:
    """The motor constants a fit needs from the axis (the current limit's back-EMF and
    resistance, the share of the weight the screw carries going back), and its lag
    ``K2/K1``, which sets where the lag is searched (:func:`~telesurg_ident.models.lag_range`)."""
    return {
        "armature_resistance_ohm": p.armature_resistance_ohm,
        "back_emf_v_s_m": p.back_emf_v_s_rad / p.pitch_constant_m_rad,
        "weight_back": p.gamma_back_m / p.gamma_m,
        "time_constant_s": p.time_constant_s,
    }


@dataclass
class Estimator:
    """Fits of the paper's model refined and scored on their simulated motion.

    Parameters
    ----------
    base_params : AxisParams
        The axis the fits' parameters are written into (its motor constants, travel,
        encoder).
    settings : Settings
        The losses (``fit_loss_power``) and the polish's budget.
    passes : int
        Refinement passes of a state-dependent candidate (``Diagnoser.refine``).
    nominal_fit : Fit, optional
        The fit :meth:`with_model` simulates when given none.
    single_channel_res : float, optional
        Simulate the record's single-channel encoder at this resolution (m), once the
        encoder test has found one.
    shared : bool
        Fit and held-out windows are interleaved blocks of one record (one replay serves
        both).
    """

    base_params: AxisParams
    settings: Settings
    passes: int = 2
    nominal_fit: Fit | None = None
    single_channel_res: float | None = None
    shared: bool = True

    @property
    def constants(self) -> dict[str, float]:
        """:func:`axis_constants` of the axis."""
        return axis_constants(self.base_params)

    def polished(
        self,
        raw: Signals,
        fit: Fit,
        fixed: dict[str, float],
        f_eff: float,
        simplest: Fit | None,
        nominal: Fit | None = None,
    ) -> tuple[Fit, Replay | None]:
        """A candidate's regression ``fit`` refined on its own motion (:meth:`refine`);
        a single effect's also profiled over its held values (:meth:`profile`, from the
        ``nominal``'s fit too); the
        nominal and a single effect that asks for it (``Effect.polish_on_motion``) then
        started from its friction family's ``simplest`` member's fit if that simulates
        better (:meth:`nested_start`) and polished on the simulated travel
        (:meth:`output_error`). Returns the fit with that travel's loss as its ``sse``,
        and its motion."""
        spec = fit.spec
        first = fit
        fit, motion = self.refine(raw, fit, fixed, f_eff)
        if len(spec.effects) == 1:
            fit, motion = self.profile(raw, fit, motion, fixed, f_eff, nominal)
        # (Singles only: a pair starts from its members' polished parameters. The
        # nominal's threshold is polished the same way, or every polished candidate
        # would gain what the polish gains, effect or not.)
        if not spec.effects or (
            len(spec.effects) == 1 and EFFECTS[spec.effects[0]].polish_on_motion
        ):
            if simplest is not None and not pins_gravity(spec):
                # Never worse than the family's simplest member, which it nests, and
                # polished from there if that simulates better (not for a member that
                # pins the weight, which Coulomb leaves free).
                fit, motion = self.nested_start(raw, fit, motion, simplest)
            fit, motion = self.output_error(raw, fit, motion, first)
        return fit, motion

    def best_nominal(
        self,
        nominal_row: Judged,
        rows: list[Judged],
        raw_f: Signals,
        raw_h: Signals,
    ) -> Judged:
        """The nominal every effect is judged against: the best, on the fit windows'
        simulated travel, of the nominal's own fit and each candidate's fit with its
        effects taken out (its K1, K2, K3 g, threshold and lag kept). A candidate's
        regression fits the nominal's parameters under another structure, and those can
        simulate better than the nominal's own: a Coulomb friction fitted at 0.07 V
        "explained" 29-42 % of the nominal's held-out error on records whose friction,
        taken out again, changed the simulated travel by under 1 % (benchmark seed
        2022). The gain is then the re-fitted parameters', not the effect's, and this
        baseline takes it. One replay per candidate; chosen on the fit data only."""
        best, best_sse = nominal_row, nominal_row.fit.sse
        keys = ("tau_s", "deadzone_v", "gravity_v")
        for r in rows:
            f = r.fit
            if not physically_valid(f):
                continue
            beta = {k: v for k, v in f.beta.items() if k in ("inv_k1", "gravity_over_k1")}
            bare = replace(
                f,
                spec=ModelSpec("paper"),
                theta={k: f.theta[k] for k in keys if k in f.theta},
                beta=beta,
                beta_std={k: f.beta_std.get(k, math.nan) for k in beta},
                n_params=nominal_row.fit.n_params,
                columns=list(beta),
            )
            if not physically_valid(bare):
                continue
            sse, sig = self.scored(raw_f, bare, budget=best_sse)
            if not sse < best_sse:
                continue
            held = (
                replace(raw_h, motion=sig.motion) if self.shared else self.with_model(raw_h, bare)
            )
            y_h, y_hs = simulated_travel(held)
            best_sse = sse
            best = replace(
                nominal_row,
                fit=replace(bare, sse=sse),
                heldout=held,
                sse_heldout=float(np.sum((y_h - y_hs) ** 2)),
                loss_heldout=window_loss(y_h - y_hs, self.settings),
                bare_of=r.spec.name,
            )
        return best

    @staticmethod
    def state_dependent(spec: ModelSpec) -> bool:
        """Whether a structure's friction switches on the carriage's own motion (its
        effects step in substeps): refined on its simulated motion."""
        return any(EFFECTS[e].needs_substeps for e in spec.effects)

    def refine(
        self,
        raw: Signals,
        fit: Fit,
        fixed: dict[str, float],
        f_eff: float,
        budget: float = math.inf,
    ) -> tuple[Fit, Replay | None]:
        """Re-fit a state-dependent candidate on its own motion: the simulator runs the
        fitted model under the recorded input, the regression re-fits the amplitudes
        with the friction switched where that model's carriage moves, and so on for
        ``refine`` passes. The regression is only the step; each pass is scored by the
        simulator's own travel against the record, and the best is kept (with that
        score as its ``sse``), with its motion. A caller that keeps the result only if
        it scores under ``budget`` lets the last pass stop simulating once it cannot
        be kept (were it the refinement's best, it would score over ``budget``, and so
        would the passes it beat)."""
        base = self.constants
        best: tuple[float, Fit, Replay | None] | None = None
        current = fit
        for i in range(self.passes + 1):
            if not physically_valid(current):
                break  # not what it claims to be: nothing to simulate
            # The last pass's motion is wanted only if it is the best.
            last = i == self.passes and best is not None
            sse, sig = self.scored(raw, current, budget=min(best[0], budget) if last else math.inf)
            if best is None or sse < best[0]:
                best = (sse, current, sig.motion)
            if i == self.passes:
                break
            current = fit_model(
                sig,
                current.spec,
                base,
                fixed={**fixed, "tau_s": current.theta["tau_s"]},
                n_eff_factor=f_eff,
                free_tau=True,
                around=current.theta,
            )
        if best is None:
            return fit, None
        return replace(best[1], sse=best[0]), best[2]

    def profile(
        self,
        raw: Signals,
        fit: Fit,
        motion: Replay | None,
        fixed: dict[str, float],
        f_eff: float,
        nominal: Fit | None = None,
    ) -> tuple[Fit, Replay | None]:
        """``fit``, or the best (simulated travel) of the fits redone with the effect's
        :meth:`~telesurg_env.effects.Effect.profile_grid` values held, each regressed
        and refined on its own motion, and of the ``nominal``'s fit (its K1, weight and
        threshold) with each of those values, at the nominal's lag and at ``fixed``'s
        (the axis's own).

        The regression with a current limit in the model judges it on a motion that
        does not have it yet and may bend the weight to fit (fresh seed 3013: a 9.4 A
        limit regressed with a third of the weight, then polished to 15.8 A and named
        nothing, where the nominal's own K1 and weight with that limit beat the
        truth's loss). The effect nests the nominal, so the nominal's fit is a start
        the candidate owes it."""
        grid = EFFECTS[fit.spec.effects[0]].profile_grid()
        if not grid:
            return fit, motion
        base = self.constants
        for combo in itertools.product(*grid.values()):
            held = {**fixed, **dict(zip(grid, combo, strict=True))}
            trial = fit_model(raw, fit.spec, base, fixed=held, n_eff_factor=f_eff, free_tau=True)
            if not physically_valid(trial):
                continue
            trial, trial_motion = self.refine(raw, trial, held, f_eff, budget=fit.sse)
            if trial_motion is not None and trial.sse < fit.sse:
                fit, motion = trial, trial_motion
            if nominal is None or not physically_valid(nominal):
                continue
            values = dict(zip(grid, combo, strict=True))
            shared = {k: v for k, v in nominal.theta.items() if k in fit.theta}
            lags = dict.fromkeys((nominal.theta["tau_s"], fixed.get("tau_s", math.nan)))
            for tau in (t for t in lags if math.isfinite(t)):
                start = replace(
                    fit,
                    beta={**nominal.beta},
                    theta={**fit.theta, **shared, **values, "tau_s": tau},
                )
                sse, sig = self.scored(raw, start, budget=fit.sse)
                if sse < fit.sse:
                    fit, motion = replace(start, sse=sse), sig.motion
        return fit, motion

    def nested_start(
        self, raw: Signals, fit: Fit, motion: Replay | None, simple: Fit
    ) -> tuple[Fit, Replay | None]:
        """``fit``, or the family's simplest member's fit written as this member (its
        :meth:`~telesurg_env.effects.Effect.nested_levels`) if that simulates better."""
        cls = EFFECTS[fit.spec.effects[0]]
        col = EFFECTS[simple.spec.effects[0]].amplitudes[0][0]
        k1 = 1.0 / simple.beta["inv_k1"]
        amps = cls.nested_levels(-simple.beta[col] * k1)
        beta = {k: v for k, v in simple.beta.items() if k != col}
        beta.update({c: -v / k1 for c, v in amps.items()})
        theta = {**simple.theta, **{k: fit.theta[k] for k in cls.nonlinear_fields()}}
        start = replace(fit, beta=beta, theta=theta, beta_std={**fit.beta_std})
        if not physically_valid(start):
            return fit, motion
        sse, sig = self.scored(raw, start, budget=fit.sse)
        if sse < fit.sse:
            return replace(start, sse=sse), sig.motion
        return fit, motion

    def output_error(
        self, raw: Signals, fit: Fit, motion: Replay | None, first: Fit
    ) -> tuple[Fit, Replay | None]:
        """Polish the effects' levels and nonlinear parameters, and the deadzone, on the
        simulator's own travel (bounded Nelder-Mead from the best of the regression's
        estimate and the plug-ins' :meth:`~telesurg_env.effects.Effect.polish_grid`,
        the rest of the model held): a breakaway level shows in when the carriage
        starts, which the regression does not see. The grid is laid around the refined
        fit and around ``first``, the regression's own estimate (the refinement, judged
        on simulated travel without a breakaway yet, may have traded the friction for a
        higher threshold). Kept only if it lowers the simulated error."""
        if not physically_valid(fit) or motion is None:
            return fit, motion
        spec = fit.spec
        k1 = 1.0 / fit.beta["inv_k1"]
        levels = [col for e in spec.effects for col, _ in EFFECTS[e].amplitudes]
        ranges = search_ranges(spec, raw)
        nonlinear = [k for k in ranges if k in fit.theta]
        names = [*levels, *nonlinear, "deadzone_v"]
        # A range of a decade or more is searched in log (models.is_scale): stepped
        # through in volts' way, a 2-200 mm/s Stribeck velocity's first step is 40 mm/s,
        # twice the largest the test library draws.
        logged = np.array([k in nonlinear and is_scale(ranges[k]) for k in names])
        bounds = (
            [(0.0, self.base_params.supply_v)] * len(levels)
            + [ranges[k] for k in nonlinear]
            + [DEADZONE_RANGE_V]
        )
        lo = self._to_search(np.array([b[0] for b in bounds]), logged)
        hi = self._to_search(np.array([b[1] for b in bounds]), logged)

        def vector(f: Fit) -> np.ndarray:
            kf = 1.0 / f.beta["inv_k1"]
            values = np.array(
                [-f.beta[c] * kf for c in levels]
                + [f.theta[k] for k in nonlinear]
                + [f.theta["deadzone_v"]]
            )
            return np.clip(self._to_search(values, logged), lo, hi)

        z0 = vector(fit)

        def trial(z: np.ndarray) -> Fit:
            v = np.where(logged, np.exp(z), z)
            beta = {**fit.beta, **{c: -float(v[i]) / k1 for i, c in enumerate(levels)}}
            theta = {
                **fit.theta,
                **{k: float(v[len(levels) + i]) for i, k in enumerate(nonlinear)},
                "deadzone_v": float(v[-1]),
            }
            return replace(fit, beta=beta, theta=theta)

        # The polish scores the fit windows only: the held-out blocks are not simulated
        # (a window's lead-in before each fit block lets the held velocity die out), and
        # the polished model is replayed whole once at the end.
        skip = scored_only(raw)
        # Each point's value, or a value it is known to exceed (a replay stopped once
        # its error passed what the trial had to beat: see telesurg_ident.search).
        seen: dict[bytes, tuple[float, bool]] = {}

        def cost(z: np.ndarray, bound: float = math.inf) -> float:
            z = np.clip(z, lo, hi)
            key = z.tobytes()
            known = seen.get(key)  # (its value, exact) or (a value it exceeds, False)
            if known is not None and (known[1] or known[0] >= bound):
                return known[0] if known[1] else math.inf
            sse = self.scored(raw, trial(z), skip=skip, budget=bound)[0]
            seen[key] = (bound, False) if sse == math.inf else (sse, True)
            return sse

        grid: dict[int, tuple[float, ...]] = {}
        for e in spec.effects:
            for key, values in EFFECTS[e].polish_grid().items():
                if key in names:
                    i = names.index(key)
                    grid[i] = tuple(math.log(v) if logged[i] else v for v in values)
        starts = [z0]
        bases = [z0] + ([vector(first)] if physically_valid(first) else [])
        for zb in bases:
            for combo in itertools.product(*grid.values()):
                z = zb.copy()
                z[list(grid)] = combo
                starts.append(np.clip(z, lo, hi))
        # The best start (the first of equals, as min() would pick): each start need
        # only be simulated while it can still beat the best so far.
        start, best_start = starts[0], cost(starts[0])
        for z in starts[1:]:
            value = cost(z, best_start)
            if value < best_start:
                start, best_start = z, value
        # The first simplex: a quarter volt, a fifth of a nonlinear range (of its log for
        # a scale), 50 mV.
        steps = [0.25] * len(levels) + [
            0.2 * (hi[i] - lo[i]) for i in range(len(levels), len(names) - 1)
        ]
        steps.append(0.05)
        simplex = [start] + [
            np.clip(
                start + np.eye(start.size)[i] * s_i * (1 if start[i] + s_i <= hi[i] else -1),
                lo,
                hi,
            )
            for i, s_i in enumerate(steps)
        ]
        res = nelder_mead(
            cost,
            np.array(simplex),
            lo,
            hi,
            maxfev=min(
                self.settings.polish_evaluations,
                self.settings.polish_per_vertex * (start.size + 1),
            ),
            xatol=1e-3,
            fatol=1e-3 * fit.sse,
        )
        z = np.clip(res.x, lo, hi)
        sse, whole = self.scored(raw, trial(z), budget=fit.sse)
        if sse >= fit.sse:
            return fit, motion
        best, best_motion = replace(trial(z), sse=sse), whole.motion
        # The amplitudes and the lag once more by regression, on the polished model's
        # own motion, with its breakaway and threshold held.
        again = fit_model(
            replace(raw, motion=best_motion),
            spec,
            self.constants,
            fixed={**best.theta},
            free_tau=False,
        )
        if physically_valid(again):
            sse_again, sig = self.scored(raw, again, budget=sse)
            if sse_again < sse:
                return replace(again, sse=sse_again), sig.motion
        return best, best_motion

    @staticmethod
    def _to_search(values: np.ndarray, logged: np.ndarray) -> np.ndarray:
        """The polish's coordinates of parameter ``values``: the log of those on a scale
        (``logged``), the others as they are."""
        return np.where(logged, np.log(np.maximum(values, 1e-300)), values)

    def with_model(
        self,
        sig: Signals,
        fit: Fit | None = None,
        skip: np.ndarray | None = None,
        budget: float = math.inf,
    ) -> Signals:
        """Add a fitted model's motion under the recorded input (paper model; default
        the nominal's), computed by the simulator itself and anchored at each window's
        start (:meth:`~telesurg_env.simulator.AxisSimulator.replay`), not simulated
        where ``skip`` (:func:`~telesurg_ident.select.scored_only`), and stopped once
        the kept windows' travel error, ``|e| ** settings.fit_loss_power`` summed,
        exceeds ``budget``."""
        fit = fit or self.nominal_fit
        assert fit is not None, "with_model needs a fit (or the estimator's nominal_fit)"
        assert sig.x_raw is not None
        b = sig.bounds
        windows = np.column_stack([b[:-1], b[1:]])
        if sig.keep is not None:
            windows = windows[sig.keep]
        motion = self.simulator(fit, sig.dt).replay(
            sig.u,
            x0_m=float(sig.x_raw[0]),
            x_meas_m=sig.x_raw,
            anchors=sig.bounds[:-1],
            skip=skip,
            windows=windows,
            # The replay sums the same terms in another order than np.sum: a
            # relative margin far above the rounding of either (about 1e-12 over 1e4
            # windows) makes every stop one that the exact sum would make too.
            budget=budget * (1.0 + 1e-9),
            power=self.settings.fit_loss_power,
        )
        return replace(sig, motion=motion)

    def scored(
        self,
        raw: Signals,
        fit: Fit,
        skip: np.ndarray | None = None,
        budget: float = math.inf,
    ) -> tuple[float, Signals]:
        """The travel error of ``fit``'s simulated motion over ``raw``'s kept windows
        (:func:`~telesurg_ident.models.simulated_travel`), ``|e| **
        settings.fit_loss_power`` summed (the fit's ``sse``), and the signals with
        that motion; ``inf`` (the motion stopped part way) once it is known to exceed
        ``budget``: a trial that must beat a score is not simulated past losing."""
        # (A NaN score to beat, were a replay ever to give one, stops nothing.)
        budget = budget if budget >= 0.0 else math.inf
        sig = self.with_model(raw, fit, skip=skip, budget=budget)
        assert sig.motion is not None
        if sig.motion.stopped_at is not None:
            return math.inf, sig
        y, y_sim = simulated_travel(sig)
        return float(np.sum(np.abs(y - y_sim) ** self.settings.fit_loss_power)), sig

    def simulator(self, fit: Fit, dt: float) -> AxisSimulator:
        """The simulator of a fitted model: the axis parameters and effect plug-ins that
        :meth:`~telesurg_ident.diagnose.Diagnoser.model_params` hands to ``gym.make``;
        with the record's single-channel encoder at ``single_channel_res`` once the
        encoder test has found one."""
        phys = physical(fit.beta, "paper", fit.theta)
        params = axis_params(self.base_params, phys, fit.theta["deadzone_v"])
        res = self.single_channel_res
        if res is None:
            return AxisSimulator(params, dt=dt, effects=effects_of(fit))
        sectors = max(1, round(params.pitch_m / res))
        params = replace(params, encoder_sectors_per_rev=sectors)
        return AxisSimulator(params, dt=dt, effects=effects_of(fit), encoder="single_channel")
