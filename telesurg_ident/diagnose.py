"""What the simulation gets wrong about a recording, why, and what fixing it gains.

:class:`Diagnoser` (scikit-learn style: ``fit`` / ``predict`` / ``score``; fitted
attributes end in ``_``):

1. fits the nominal structure by least squares with standard errors: the paper's model
   as an output error on the travel over short windows of the encoder's own counts
   (:mod:`telesurg_ident.models`), or a linear inertia + viscous + offset model on the
   force channel;
2. keeps its residuals for the analysis (against velocity, its sign, position, time
   since the last reversal, lagged input) and the plots;
3. fits every candidate effect the data can decide (:mod:`telesurg_ident.select`)
   on top of the re-fitted nominal, one by one and in pairs of the best three; a
   state-dependent candidate of the paper's model is refined on its own motion, which
   the simulator computes (:meth:`Diagnoser._refine`); every model is judged by the
   simulator's own travel against the held-out data (the last 30 %, or a second
   recording);
4. reports the best one only if it is physical, not at the edge of a search range,
   and lowers the held-out error by at least ``min_gain`` with the lower end of a
   block-bootstrap interval over held-out segments above zero;
5. reports the held-out gain on the force channel and, when the recording says which
   PI produced it, in closed-loop re-simulation (:mod:`telesurg_ident.resim`).

The paper's encoder direction error is not a force-channel effect: it is decided by
whether the measured position keeps moving the old way after the command reverses
while the carriage moves (a quadrature encoder sees the coasting; the paper's
single-channel encoder counts it backwards).
"""

from __future__ import annotations

import inspect
import itertools
import math
import numbers
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from telesurg_env.effects import EFFECTS, Effect, EncoderDirectionError
from telesurg_env.params import AxisParams, paper_axis
from telesurg_env.simulator import AxisSimulator, Replay
from telesurg_ident.data import DataError, Recording, Undecidable, check_plausible, validate
from telesurg_ident.encoder import EncoderTest, encoder_test
from telesurg_ident.inputs import InputEstimate, input_noise_v, reconstruct_input
from telesurg_ident.models import (
    CANDIDATES,
    DEADZONE_RANGE_V,
    Fit,
    ModelSpec,
    Signals,
    channel_residual,
    effect_params,
    effects_of,
    evaluate,
    fit_model,
    physical,
    physically_valid,
    pins_gravity,
    search_ranges,
    signals,
    simulated_travel,
)
from telesurg_ident.resim import axis_params, encoder_resolution, resimulate
from telesurg_ident.search import nelder_mead
from telesurg_ident.select import (
    Settings,
    at_edge,
    cannot_decide,
    excitation,
    heldout_windows,
    is_nested,
    scored_only,
    segment_gain,
    window_loss,
)

__all__ = ["MODELS", "Diagnoser", "NotFittedError"]


class NotFittedError(ValueError, AttributeError):
    """``predict``/``score``/``report`` called before ``fit``.

    A :class:`ValueError` and an :class:`AttributeError`, like scikit-learn's
    ``sklearn.exceptions.NotFittedError``: ``except ValueError`` catches it, and
    ``hasattr`` on a fitted-only result is ``False``.
    """


#: The models a fitted Diagnoser can predict with.
MODELS = ("extended", "nominal")

#: The valid range of each :class:`~telesurg_ident.select.Settings` field, from how it is
#: used: (low, high, low included, high included, integer).
_SETTINGS_RANGES: dict[str, tuple[float, float, bool, bool, bool]] = {
    # a share of the nominal's held-out error; 1 or more could never be gained
    "min_gain": (0.0, 1.0, True, False, False),
    # the bootstrap resamples segments: one segment has no spread
    "n_segments": (2, math.inf, True, False, True),
    # something must be fitted and something held out in every cycle
    "heldout_fraction": (0.0, 1.0, False, False, False),
    # (the interval's ends move by < 0.01 beyond 2000; each resample costs memory)
    "n_bootstrap": (1, 100_000, True, True, True),
    "bootstrap_segments": (2, math.inf, True, False, True),
    # a two-sided interval's confidence ("alpha" = 1 - confidence)
    "confidence": (0.0, 1.0, False, False, False),
    # within this share of either end: half the range or more would be all edge
    "edge_fraction": (0.0, 0.5, True, False, False),
    "min_level_v": (0.0, math.inf, True, False, False),
    "nested_v": (0.0, math.inf, True, False, False),
    # a share of the level; 1 or more would call every member its simplest one
    "nested_fraction": (0.0, 1.0, True, False, False),
    # a share of the simplest member's held-out error; 1 or more could never be gained
    "nested_gain": (0.0, 1.0, True, False, False),
    "min_moving_fraction": (0.0, 1.0, True, True, False),
    "min_reversals": (0, math.inf, True, False, True),
    "min_reversals_level": (0, math.inf, True, False, True),
    "min_starts": (0, math.inf, True, False, True),
    "min_span_m": (0.0, math.inf, True, False, False),
    "polish_evaluations": (1, math.inf, True, False, True),
    "polish_per_vertex": (1, math.inf, True, False, True),
    # between the absolute and the squared error
    "heldout_loss_power": (1.0, 2.0, True, True, False),
    "fit_loss_power": (1.0, 2.0, True, True, False),
    # a probability
    "encoder_p_value": (0.0, 1.0, True, True, False),
    # counts of coasting: none expected decides nothing
    "encoder_min_expected_counts": (0.0, math.inf, False, False, False),
    # a share of the expected coasting; above 1 a quadrature encoder would be "present"
    "encoder_present_share": (0.0, 1.0, False, True, False),
    # a share of the input's variance; 1 would refuse every law but an exact one
    "input_min_r2": (0.0, 1.0, True, True, False),
    # an autocorrelation's magnitude
    "input_max_residual_correlation": (0.0, 1.0, True, True, False),
    "input_exact_v": (0.0, math.inf, True, False, False),
    "input_off_min_s": (0.0, math.inf, True, False, False),
    "still_m_s": (0.0, math.inf, True, False, False),
}


def _check_range(
    name: str, value: Any, low: float, high: float, low_in: bool, high_in: bool, integer: bool
) -> None:
    """Raise a ValueError naming ``name`` and its range unless ``value`` is in it."""
    ok_type = isinstance(value, numbers.Integral if integer else numbers.Real) and not (
        isinstance(value, bool | np.bool_)
    )
    inside = ok_type and (
        (value >= low if low_in else value > low) and (value <= high if high_in else value < high)
    )
    if not inside:
        kind = "an integer" if integer else "a number"
        if math.isinf(high):
            where = f"{'>=' if low_in else '>'} {low:g}" + (
                "" if high_in or integer else " and finite"
            )
        else:
            where = f"in {'[' if low_in else '('}{low:g}, {high:g}{']' if high_in else ')'}"
        raise ValueError(f"{name} must be {kind} {where}, got {value!r}")


def _check_settings(settings: Settings) -> None:
    """Every known field of ``settings`` within the range its use allows."""
    if not isinstance(settings, Settings):
        raise TypeError(
            f"settings must be a telesurg_ident.select.Settings, got {type(settings).__name__}"
        )
    for name, bounds in _SETTINGS_RANGES.items():
        if hasattr(settings, name):
            _check_range(f"settings.{name}", getattr(settings, name), *bounds)


def _check_recording(recording: Any, where: str) -> None:
    """A clear error for what is not a :class:`~telesurg_ident.data.Recording`."""
    if not isinstance(recording, Recording):
        got = type(recording).__name__
        if isinstance(recording, np.ndarray):
            got = f"a bare numpy array of shape {recording.shape}"
        raise TypeError(
            f"Diagnoser.{where} expects a Recording (time t in s, input u in V, position x "
            "in m, optional ref in m: Recording(t=..., u=..., x=...) or "
            f"load_recording(path)), got {got}"
        )
    # The same checks a loaded file gets (a Recording built in Python skips the loader).
    validate(recording)


def _same(a: Any, b: Any) -> bool:
    """``a == b`` for a repr's purposes (False when they do not compare)."""
    try:
        return bool(a == b)
    except Exception:
        return False


def _check_model(model: Any) -> None:
    if model not in MODELS:
        raise ValueError(f"model must be one of {MODELS}, got {model!r}")


def members_by_gain(chosen: dict[str, Any], singles: list[dict[str, Any]]) -> list[str]:
    """The chosen row's effects, best first: a pair's members by their own held-out gain
    as singles (the order the report names them in)."""
    gain = {r["spec"].effects[0]: r["heldout_gain"] for r in singles}
    return sorted(chosen["spec"].effects, key=lambda e: -gain.get(e, 0.0))


def _bic(sse: float, n: int, k: int, n_eff_factor: float) -> float:
    ne = max(n * n_eff_factor, k + 2.0)
    return ne * math.log(max(sse, 1e-300) / n) + k * math.log(ne)


#: A fitted K1 this many times above or below the axis's own is not a mismatch of D or
#: the mass (the benchmark draws +-30 %) but a unit error of the recorded input.
PLAUSIBLE_K1_FACTOR = 5.0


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
    min_gain : float
        Smallest relative drop of the held-out error that counts (default: that of
        ``settings``, 0.05).
    cutoff_hz : float, optional
        Low-pass cutoff of the derivative filter (``"linear"``).
    window_s : float
        Window of the position-increment form of the paper's model (default 0.05 s):
        long enough that an encoder count's rounding is small beside the travel, short
        enough that the input's detail is not averaged away.
    refine : int
        Refinement passes of a state-dependent candidate (default 2): refit with
        the friction switched by the candidate's own simulated motion.
    resimulate_closed_loop : bool
        Also judge nominal and extended models by re-simulating the held-out data in
        closed loop (paper nominal, when the recording has ``ref`` and its PI gains).
    input_model : {"auto", "recorded", "loop_law"}
        How the recorded input is treated (:mod:`telesurg_ident.inputs`): ``"auto"``
        (default) replaces it by the output of the PI law that explains it down to
        white noise, when the recording has ``ref``; ``"recorded"`` uses it as
        recorded; ``"loop_law"`` requires the law.
    settings : Settings, optional
        Every other threshold, each with its reason (:class:`~telesurg_ident.select.
        Settings`).
    """

    def __init__(
        self,
        nominal: str = "paper",
        *,
        candidates: tuple[str, ...] = CANDIDATES,
        base_params: AxisParams | None = None,
        min_gain: float | None = None,
        cutoff_hz: float | None = None,
        window_s: float = 0.05,
        refine: int = 2,
        resimulate_closed_loop: bool = True,
        input_model: str = "auto",
        settings: Settings | None = None,
    ) -> None:
        # Every argument is checked here, before anything is stored (set_params goes
        # through here too), and stored as given, so sklearn.base.clone's identity check
        # holds; None becomes its default (base_params, settings, min_gain).
        if nominal not in ("paper", "linear"):
            raise ValueError(f"nominal must be 'paper' or 'linear', got {nominal!r}")
        if isinstance(candidates, str) or not all(isinstance(c, str) for c in candidates):
            raise TypeError(
                f"candidates must be a sequence of effect names, got {candidates!r}; known: "
                f"{list(CANDIDATES)}"
            )
        unknown = set(candidates) - set(CANDIDATES)
        if unknown:
            raise ValueError(
                f"unknown candidate effects {sorted(unknown)}; known: {list(CANDIDATES)}"
            )
        if base_params is not None and not isinstance(base_params, AxisParams):
            raise TypeError(
                "base_params must be a telesurg_env.params.AxisParams (e.g. paper_axis('z')) "
                f"or None, got {type(base_params).__name__}"
            )
        settings = Settings() if settings is None else settings
        _check_settings(settings)
        min_gain = settings.min_gain if min_gain is None else min_gain
        _check_range("min_gain", min_gain, *_SETTINGS_RANGES["min_gain"])
        if cutoff_hz is not None:
            # The data's Nyquist frequency bounds it from above (the filter says so).
            _check_range("cutoff_hz", cutoff_hz, 0.0, math.inf, False, False, False)
        _check_range("window_s", window_s, 0.0, math.inf, False, False, False)
        _check_range("refine", refine, 0, 10, True, True, True)
        if not isinstance(resimulate_closed_loop, bool | np.bool_):
            raise TypeError(
                f"resimulate_closed_loop must be True or False, got {resimulate_closed_loop!r}"
            )
        if input_model not in ("auto", "recorded", "loop_law"):
            raise ValueError(
                f"input_model must be 'auto', 'recorded' or 'loop_law', got {input_model!r}"
            )
        self.nominal = nominal
        self.candidates = tuple(candidates)
        self.base_params = paper_axis("z") if base_params is None else base_params
        self.settings = settings
        self.min_gain = min_gain
        self.cutoff_hz = cutoff_hz
        self.window_s = window_s
        self.refine = refine
        self.resimulate_closed_loop = resimulate_closed_loop
        self.input_model = input_model

    # ------------------------------------------------- scikit-learn's parameters
    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The constructor's parameter names, sorted (as scikit-learn's BaseEstimator)."""
        sig = inspect.signature(cls.__init__)
        return sorted(
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        )

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor's parameters as stored (scikit-learn's estimator API).

        Parameters
        ----------
        deep : bool
            Accepted for scikit-learn's API; no parameter is itself an estimator.

        Returns
        -------
        dict
            Parameter name to value; ``Diagnoser(**d.get_params())`` is ``d`` unfitted.

        Examples
        --------
        >>> from sklearn.base import clone  # doctest: +SKIP
        >>> clone(Diagnoser(refine=3)).refine  # doctest: +SKIP
        3
        """
        return {name: getattr(self, name) for name in self._get_param_names()}

    def set_params(self, **params: Any) -> Diagnoser:
        """Set constructor parameters, checked as the constructor checks them; no
        parameter changes unless all are valid. A new ``settings`` without ``min_gain``
        brings its own ``min_gain``, unless ``min_gain`` was set apart from the settings.

        Returns
        -------
        Diagnoser
            ``self``.
        """
        valid = self._get_param_names()
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ValueError(f"invalid parameter(s) {unknown} for Diagnoser; valid: {valid}")
        merged = {**self.get_params(), **params}
        if "settings" in params and "min_gain" not in params:
            if self.min_gain == self.settings.min_gain:
                merged["min_gain"] = None
        checked = type(self)(**merged)
        for name in valid:
            setattr(self, name, getattr(checked, name))
        return self

    def __sklearn_tags__(self) -> Any:
        """scikit-learn's tags (read by its own tools, e.g. ``check_is_fitted``; imported
        only then, as scikit-learn is not a dependency): an estimator that must be fitted,
        on a recording, with no target."""
        from sklearn.utils import Tags, TargetTags

        return Tags(estimator_type=None, target_tags=TargetTags(required=False))

    def __sklearn_is_fitted__(self) -> bool:
        """Whether :meth:`fit` has run to its end (scikit-learn's ``check_is_fitted``)."""
        return hasattr(self, "extended_")

    def __repr__(self) -> str:
        """``Diagnoser(...)`` with the parameters that differ from their defaults."""
        defaults = {
            "nominal": "paper",
            "candidates": CANDIDATES,
            "base_params": paper_axis("z"),
            "min_gain": self.settings.min_gain,
            "cutoff_hz": None,
            "window_s": 0.05,
            "refine": 2,
            "resimulate_closed_loop": True,
            "input_model": "auto",
            "settings": Settings(),
        }
        shown = [
            f"{name}={value!r}"
            for name, value in self.get_params().items()
            if name not in defaults or not _same(value, defaults[name])
        ]
        return f"{type(self).__name__}({', '.join(shown)})"

    # ---------------------------------------------------------------- fitting
    def _base(self) -> dict[str, float]:
        p = self.base_params
        return {
            "armature_resistance_ohm": p.armature_resistance_ohm,
            "back_emf_v_s_m": p.back_emf_v_s_rad / p.pitch_constant_m_rad,
            "weight_back": p.gamma_back_m / p.gamma_m,
        }

    def fit(self, recording: Recording, validation: Recording | None = None) -> Diagnoser:
        """Fit on ``recording`` and judge on held-out data: ``validation`` if given,
        else (the paper's model) the last 30 % of each of ``settings.n_segments`` cycles
        of the record's windows, or (the linear model) its last 30 %."""
        _check_recording(recording, "fit")
        if validation is not None:
            _check_recording(validation, "fit (validation)")
        self.warnings_: list[str] = []
        if self.nominal == "paper":
            # Unit errors stop here, before any fitting (the command line says so too).
            for rec in (recording, validation):
                if rec is not None:
                    self.warnings_ += self._implausible(rec, stacklevel=3)
            # The recorded input is a measurement: denoise it through the loop law that
            # made it, when there is one (telesurg_ident.inputs).
            self.input_ = self._input(recording)
            recording = replace(recording, u=self.input_.u)
            if validation is not None:
                validation = replace(validation, u=self._input(validation).u)
        else:
            self.input_ = None
        # Held out: interleaved blocks of the record's windows (the paper's model), so
        # that both parts see the whole record's excitation; a second recording if one
        # is given; the last 30 % for the linear model's per-sample regression. A
        # candidate's first pass switches its friction on the measured velocity, the
        # refinements on the candidate's own simulated motion (Signals.motion).
        self._shared = validation is None and self.nominal == "paper"
        if self._shared:
            fit_rec = ho_rec = recording
            raw = self._raw_signals(recording)
            ho = heldout_windows(raw.bounds.size - 1, self.settings)
            kept = np.ones(ho.size, dtype=bool) if raw.keep is None else raw.keep
            raw_f, raw_h = replace(raw, keep=kept & ~ho), replace(raw, keep=kept & ho)
        else:
            if validation is None:
                fit_rec, ho_rec = recording.split(0.7)
            else:
                fit_rec, ho_rec = recording, validation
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
        # A horizontal axis carries no weight: its K3g is 0, not a free parameter (a free
        # one would take up part of a friction that differs by direction).
        level = self.nominal == "paper" and self.base_params.gravity_v == 0.0
        pinned = {"gravity_v": 0.0} if level else {}
        nominal = fit_model(raw_f, nominal_spec, base, fixed=pinned, n_eff_factor=f_eff)
        fixed = (
            {**pinned, **{k: nominal.theta[k] for k in ("deadzone_v", "tau_s")}}
            if self.nominal == "paper"
            else {}
        )
        self._nominal_fit = nominal
        if self.nominal == "paper" and physically_valid(nominal):
            k1 = physical(nominal.beta, "paper", nominal.theta).k1_v_s_m
            k1_axis = self.base_params.k1_v_s_m
            if not 1 / PLAUSIBLE_K1_FACTOR <= k1 / k1_axis <= PLAUSIBLE_K1_FACTOR:
                # A unit the range checks cannot see: u as a duty cycle or a fraction of
                # the supply moves the carriage with a K1 far below any motor's.
                w = (
                    f"{recording.name}: the fitted K1 is {k1:.3g} V.s/m, {k1 / k1_axis:.2g} "
                    f"times the {self.base_params.name} axis's {k1_axis:.3g}: is u in volts "
                    "(not a duty cycle or a fraction of the supply)?"
                )
                self.warnings_.append(w)
                warnings.warn(w, UserWarning, stacklevel=2)
        self._single_channel_res: float | None = None
        if self.nominal == "paper" and physically_valid(nominal):
            # A single-channel encoder counts every coasting after a reversal backwards,
            # which a friction would otherwise be fitted to explain: when the nominal's
            # own coasting says the record has one, every candidate (the nominal too)
            # is judged with it, and the effects are what is left.
            recs = [recording] if self._shared else [fit_rec, ho_rec]
            pre = self._encoder_test(recs, nominal)
            if (
                pre.present
                and pre.p_value is not None
                and pre.p_value < self.settings.encoder_p_value
            ):
                self._single_channel_res = min(encoder_resolution(r.x) or 5e-6 for r in recs)

        single_theta: dict[str, dict[str, float]] = {}
        #: Each friction family's simplest member's fit (judged first).
        simplest: dict[str, Fit] = {}
        paper = self.nominal == "paper"
        settings = self.settings
        self.excitation_ = excitation(raw_f, self._base(), settings) if paper else None
        undecidable = (
            {
                c: why
                for c in self.candidates
                if (why := cannot_decide(c, self.excitation_, settings))
            }
            if self.excitation_ is not None
            else {}
        )
        if paper:
            # Every verdict is judged on the held-out data: they must move too.
            held = excitation(raw_h, self._base(), settings)
            if held.moving_fraction < settings.min_moving_fraction:
                why = (
                    f"the held-out data hardly move ({100 * held.moving_fraction:.1f} % of the "
                    "time): nothing to judge a fit on"
                )
                undecidable = {c: undecidable.get(c, why) for c in self.candidates}

        def judge(spec: ModelSpec) -> dict[str, Any]:
            # Pairs keep their members' nonlinear parameters from the single fits.
            extra: dict[str, float] = {}
            if len(spec.effects) > 1:
                for e in spec.effects:
                    extra.update(single_theta.get(e, {}))
            fixed_here = {**fixed, **extra}
            if paper:
                # tau is re-fitted for every candidate; it starts from the axis's own
                # (an effect the nominal lacks distorts the nominal's, up to the bound).
                fixed_here["tau_s"] = self.base_params.time_constant_s
            if pins_gravity(spec):
                fixed_here["gravity_v"] = self.base_params.gravity_v
            if spec == nominal_spec:
                fit = nominal
            else:
                fit = fit_model(
                    raw_f, spec, base, fixed=fixed_here, n_eff_factor=f_eff, free_tau=True
                )
            motion = None  # the fitted model's motion over raw_f's record
            if paper and (self._state_dependent(spec) or spec == nominal_spec):
                first = fit
                fit, motion = self._refine(raw_f, fit, fixed_here, f_eff)
                if len(spec.effects) == 1:
                    fit, motion = self._profile(raw_f, fit, motion, fixed_here, f_eff)
                # (Singles only: a pair starts from its members' polished parameters. The
                # nominal's threshold is polished the same way, or every polished
                # candidate would gain what the polish gains, effect or not.)
                if spec == nominal_spec or (
                    len(spec.effects) == 1 and EFFECTS[spec.effects[0]].polish_on_motion
                ):
                    family = EFFECTS[spec.effects[0]].family if spec.effects else None
                    if family is not None and family in simplest and not pins_gravity(spec):
                        # Never worse than the family's simplest member, which it nests,
                        # and polished from there if that simulates better (not for a
                        # member that pins the weight, which Coulomb leaves free).
                        fit, motion = self._nested_start(raw_f, fit, motion, simplest[family])
                    fit, motion = self._output_error(raw_f, fit, motion, first)
            if len(spec.effects) == 1:
                cls = EFFECTS[spec.effects[0]]
                if cls.family is not None and len(cls.amplitudes) == 1 and physically_valid(fit):
                    simplest[cls.family] = fit
                single_theta[spec.effects[0]] = {
                    k: v for k, v in fit.theta.items() if k not in fixed and k != "gravity_v"
                }
            held_sig: Signals | None = None
            if paper and not physically_valid(fit):
                if spec == nominal_spec:
                    moving = excitation(raw_f, base, settings).moving_fraction
                    if moving < settings.min_moving_fraction:
                        # The record does not say how the carriage answers its input.
                        raise Undecidable(
                            f"{recording.name}: the carriage moves {100 * moving:.1f} % of "
                            f"the time (needs {100 * settings.min_moving_fraction:.0f} %): "
                            "not even the nominal model can be fitted, and the data cannot "
                            "decide any effect"
                        )
                    raise DataError(
                        f"{recording.name}: the paper's model cannot be fitted to this record "
                        f"(K1 = {physical(fit.beta, 'paper', fit.theta).k1_v_s_m:.3g} V.s/m): "
                        "is the carriage driven at all?"
                    )
                # Not what it claims to be: nothing to simulate, never chosen.
                n_h = len(raw_h.bounds) - 1 if raw_h.keep is None else int(raw_h.keep.sum())
                y_h = np.zeros(n_h)
                y_sim = np.full(n_h, np.inf)
            elif paper:
                # Judged on the simulator's own motion of the fitted model (one replay
                # of the record serves the fit's refinement and the held-out blocks).
                if self._shared:
                    if motion is None:
                        motion = self._with_model(raw_f, fit).motion
                    held_sig = replace(raw_h, motion=motion)
                else:
                    held_sig = self._with_model(raw_h, fit)
                y_h, y_sim = simulated_travel(held_sig)
            else:
                _, y_h, y_sim = evaluate(raw_h, fit, base)
            loss = window_loss(y_h - y_sim, settings)
            return {
                "spec": spec,
                "fit": fit,
                "heldout": held_sig,
                "sse_heldout": float(np.sum((y_h - y_sim) ** 2)),
                "loss_heldout": loss,
                "n_heldout": y_h.size,
                "bic": _bic(float(np.sum(loss)), y_h.size, fit.n_params, f_eff),
            }

        nominal_row = judge(nominal_spec)
        cands = [
            c
            for c in self.candidates
            if not (EFFECTS[c].acts_on_terminal_voltage and not paper) and c not in undecidable
        ]
        # A family's simplest member first: its fit starts the bigger ones.
        cands.sort(key=lambda c: len(EFFECTS[c].amplitudes) if EFFECTS[c].family else 0)
        singles = [judge(ModelSpec(self.nominal, (c,))) for c in cands]
        singles.sort(key=lambda r: r["bic"])
        # Pairs of the best three; the constant-level frictions are nested in one
        # another (Coulomb is Stribeck without the bump, and asymmetric with equal
        # sides), so pairs among them say nothing new.
        top = [r["spec"].effects[0] for r in singles[:3]]
        pairs = [
            judge(ModelSpec(self.nominal, tuple(sorted((ea, eb)))))
            for i, ea in enumerate(top)
            for eb in top[i + 1 :]
            if EFFECTS[ea].family is None or EFFECTS[ea].family != EFFECTS[eb].family
        ]
        results = sorted([*singles, *pairs], key=lambda r: r["bic"])
        if paper:
            nominal_row = self._best_nominal(nominal_row, results, raw_f, raw_h)
        for r in results:
            r["valid"] = physically_valid(r["fit"])
            r["at_edge"] = at_edge(r["fit"], raw_f, settings) if paper else []
        self.weight_note_: str | None = None
        chosen = self._choose(results, singles, nominal_row)
        if self.weight_note_:
            self.warnings_.append(f"{recording.name}: {self.weight_note_}")
            warnings.warn(self.warnings_[-1], UserWarning, stacklevel=2)
        self.undecidable_ = undecidable
        self.nominal_ = nominal_row
        self._singles = singles
        self.ranking_ = results
        self.chosen_ = chosen
        self.extended_ = chosen if chosen is not None else nominal_row
        # The encoder test fits nothing, so it reads all the data.
        recs = [recording] if self._shared else [fit_rec, ho_rec]
        self.encoder_ = (
            self._encoder_test(recs, self.extended_["fit"]) if self.nominal == "paper" else None
        )
        self.signals_ = {"fit": raw_f, "heldout": raw_h}
        self.recordings_ = {"fit": fit_rec, "heldout": ho_rec}
        self.effects_ = self._effects_list()
        for e in self.effects_:
            if e["name"] in EFFECTS and (
                why := EFFECTS[e["name"]].hint(e["params"], self.base_params)
            ):
                self.warnings_.append(f"{recording.name}: {why}")
                warnings.warn(f"{recording.name}: {why}", UserWarning, stacklevel=2)
        self.closed_loop_ = self._closed_loop(ho_rec) if self.resimulate_closed_loop else None
        return self

    def _choose(
        self,
        results: list[dict[str, Any]],
        singles: list[dict[str, Any]],
        nominal_row: dict[str, Any],
    ) -> dict[str, Any] | None:
        """The verdict from the judged rows (each with its held-out window losses,
        ``valid`` and ``at_edge``), best BIC first: the first significant row, kept over
        a smaller one only if it explains clearly more, and checked against the weight.
        It fits and simulates nothing: it reads the rows and the settings, so a rule can
        be tried on rows already judged. Sets each row's ``heldout_gain``, ``gain_ci``
        and ``significant``, ``nested_`` (the comparison of a friction family's bigger
        member with its simplest one, or None) and ``weight_note_`` when the weight
        check changes the verdict (:meth:`_weight_check`)."""
        settings = self.settings
        self.nested_: dict[str, Any] | None = None
        for r in results:
            r["heldout_gain"], r["gain_ci"] = segment_gain(
                nominal_row["loss_heldout"], r["loss_heldout"], settings
            )
            r["significant"] = bool(
                r["valid"]
                and not r["at_edge"]
                and r["heldout_gain"] >= self.min_gain
                and r["gain_ci"][0] > 0.0
            )
        chosen = next((r for r in results if r["significant"]), None)
        # A bigger model is kept over a smaller one only if, held out, it explains
        # enough of the error left (a pair: min_gain of the nominal's error, or half its
        # best member's; a friction family's bigger member: nested_gain of its simplest
        # member's), and the improvement holds across the held-out segments (its lower
        # confidence bound is above zero): a fine encoder leaves Coulomb friction's
        # residual of a Stribeck curve far under 5 % of the nominal's error, but far
        # above its noise.
        loss_nominal = float(np.sum(nominal_row["loss_heldout"]))
        # A pair is kept only if it beats its best single member so
        # (the family's rule is :meth:`_nested_record`).
        if chosen is not None and len(chosen["spec"].effects) == 2:
            single = min(
                (r for r in singles if r["spec"].effects[0] in chosen["spec"].effects),
                key=lambda r: r["bic"],
            )
            loss_single = float(np.sum(single["loss_heldout"]))
            gained = loss_single - float(np.sum(chosen["loss_heldout"]))
            _, ci = segment_gain(single["loss_heldout"], chosen["loss_heldout"], settings)
            needed = min(self.min_gain * loss_nominal, 0.5 * loss_single)
            if single["significant"] and not (gained >= needed and ci[0] > 0.0):
                chosen = single
        # Nested frictions: within a family (Coulomb is Stribeck without the bump and
        # asymmetric friction with equal sides) keep a bigger member only if it beats the
        # simplest one clearly.
        if chosen is not None and len(chosen["spec"].effects) == 1:
            family = EFFECTS[chosen["spec"].effects[0]].family
            simplest = min(
                (r for r in singles if EFFECTS[r["spec"].effects[0]].family == family),
                key=lambda r: len(EFFECTS[r["spec"].effects[0]].amplitudes),
            )
            if family is not None and simplest is not chosen and simplest["significant"]:
                self.nested_ = self._nested_record(chosen, simplest, True)
                if not self.nested_["kept"]:
                    # (A bigger member whose fit is its simplest one under another name,
                    # equal sides or no bump, is the simplest member.)
                    chosen = simplest
            elif family is not None and simplest is chosen:
                # Named first itself: how the best of its family's bigger members fared
                # (for the report; the verdict stands).
                bigger = [
                    r
                    for r in singles
                    if r is not simplest
                    and EFFECTS[r["spec"].effects[0]].family == family
                    and r["valid"]
                ]
                if bigger:
                    best = min(bigger, key=lambda r: r["bic"])
                    self.nested_ = self._nested_record(best, simplest, False)
        return self._weight_check(chosen, singles)

    def _nested_record(
        self, member: dict[str, Any], simplest: dict[str, Any], ranked_first: bool
    ) -> dict[str, Any]:
        """A friction family's bigger member judged against its simplest one: its gain
        over it with the interval, the share of the simplest one's held-out error that
        ``settings.nested_gain`` needs, whether its levels are the simplest one's
        (:func:`~telesurg_ident.select.is_nested`), whether it was significant on its
        own (and what sat at the edge), and whether it is kept (it must be the row
        chosen first and pass both)."""
        settings = self.settings
        gain, ci = segment_gain(simplest["loss_heldout"], member["loss_heldout"], settings)
        same = is_nested(member, settings)
        return {
            "member": member["spec"].effects[0],
            "simplest": simplest["spec"].effects[0],
            "chosen_first": ranked_first,
            "significant": bool(member["significant"]),
            "at_edge": list(member["at_edge"]),
            "gain_over_simplest": gain,
            "gain_over_simplest_ci95": list(ci),
            "needed_share_of_simplest": settings.nested_gain,
            "same_levels": same,
            "kept": bool(
                ranked_first and gain >= settings.nested_gain and ci[0] > 0.0 and not same
            ),
            "overridden_by_weight_check": False,
        }

    def model_params(self, model: str = "extended") -> tuple[AxisParams, list[Effect]]:
        """The fitted model as the simulator takes it: axis parameters (``base_params``
        with the fitted K1, K2, K3g and deadzone) and the found effects' plug-ins, ready
        for ``gym.make("TeleSurg/LeadScrew-v0", params=..., effects=...)``."""
        self._require()
        _check_model(model)
        if self.nominal != "paper":
            raise ValueError("model_params needs the paper's nominal structure")
        fit = (self.extended_ if model == "extended" else self.nominal_)["fit"]
        phys = physical(fit.beta, "paper", fit.theta)
        effects = effects_of(fit)
        if model == "extended" and self.encoder_ is not None and self.encoder_.present:
            effects.append(EncoderDirectionError())
        return axis_params(self.base_params, phys, fit.theta["deadzone_v"]), effects

    def resimulate(self, recording: Recording, *, model: str = "extended") -> np.ndarray:
        """The encoder reading the fitted model predicts for ``recording`` in closed loop
        under the recording's own PI (``recording.ref`` and ``.controller`` needed)."""
        self._require()
        _check_recording(recording, "resimulate")
        params, effects = self.model_params(model)
        return resimulate(recording, params, effects)

    def _closed_loop(self, rec: Recording) -> dict[str, Any] | None:
        """Position error in closed-loop re-simulation, nominal vs. extended (None when
        the recording does not say what tracked what). A closed-loop run needs a
        contiguous stretch: with interleaved held-out blocks it is the whole record
        (``data`` says so), else the held-out recording."""
        if self.nominal != "paper" or rec.ref is None or not rec.controller:
            return None
        out: dict[str, Any] = {
            "data": "whole record (fit and held-out windows)" if self._shared else "held-out"
        }
        for model in ("nominal", "extended"):
            x_sim = self.resimulate(rec, model=model)
            out[f"rms_mm_{model}"] = float(1e3 * np.sqrt(np.mean((x_sim - rec.x) ** 2)))
            out[f"x_{model}"] = x_sim
        out["ratio"] = out["rms_mm_extended"] / max(out["rms_mm_nominal"], 1e-12)
        return out

    def _weight_check(
        self, chosen: dict[str, Any] | None, singles: list[dict[str, Any]]
    ) -> dict[str, Any] | None:
        """A direction-independent friction that needs an implausible weight is an
        asymmetric friction (see :func:`~telesurg_ident.models.pins_gravity`): the
        weight term ``K3 g`` may be off the carriage's by half (at least 0.05 V) before
        the difference counts as friction that depends on direction."""
        if chosen is None or self.nominal != "paper":
            return chosen
        if len(chosen["spec"].effects) != 1:
            return chosen
        cls = EFFECTS[chosen["spec"].effects[0]]
        if cls.family is None or cls.direction_dependent:
            return chosen
        f = chosen["fit"]
        g_fit = physical(f.beta, "paper", f.theta).k3g_v
        g0 = self.base_params.gravity_v
        asym = next(
            (
                r
                for r in singles
                if EFFECTS[r["spec"].effects[0]].direction_dependent
                and EFFECTS[r["spec"].effects[0]].family == cls.family
            ),
            None,
        )
        if (
            asym is not None
            and asym["significant"]
            and abs(g_fit - g0) > max(0.5 * g0, 0.05)
            and not is_nested(asym, self.settings)
        ):
            self.weight_note_ = (
                f"{chosen['spec'].effects[0]} fits best with a weight term K3g = "
                f"{g_fit + 0.0:.3g} V, where the {self.base_params.name} axis's carriage gives "
                f"{g0:.3g} V: with the "
                f"carriage's weight that is {asym['spec'].effects[0]}, which is reported. If "
                "this axis carries no weight (or another one), give its axis (--axis x / y) "
                "or its parameters"
            )
            if self.nested_ is not None:
                self.nested_["overridden_by_weight_check"] = True
            return asym
        return chosen

    def _best_nominal(
        self,
        nominal_row: dict[str, Any],
        rows: list[dict[str, Any]],
        raw_f: Signals,
        raw_h: Signals,
    ) -> dict[str, Any]:
        """The nominal every effect is judged against: the best, on the fit windows'
        simulated travel, of the nominal's own fit and each candidate's fit with its
        effects taken out (its K1, K2, K3 g, threshold and lag kept). A candidate's
        regression fits the nominal's parameters under another structure, and those can
        simulate better than the nominal's own: a Coulomb friction fitted at 0.07 V
        "explained" 29-42 % of the nominal's held-out error on records whose friction,
        taken out again, changed the simulated travel by under 1 % (benchmark seed
        2022). The gain is then the re-fitted parameters', not the effect's, and this
        baseline takes it. One replay per candidate; chosen on the fit data only."""
        best, best_sse = nominal_row, nominal_row["fit"].sse
        keys = ("tau_s", "deadzone_v", "gravity_v")
        for r in rows:
            f = r["fit"]
            if not physically_valid(f):
                continue
            beta = {k: v for k, v in f.beta.items() if k in ("inv_k1", "gravity_over_k1")}
            bare = replace(
                f,
                spec=ModelSpec(self.nominal),
                theta={k: f.theta[k] for k in keys if k in f.theta},
                beta=beta,
                beta_std={k: f.beta_std.get(k, math.nan) for k in beta},
                n_params=nominal_row["fit"].n_params,
                columns=list(beta),
            )
            if not physically_valid(bare):
                continue
            sse, sig = self._scored(raw_f, bare, budget=best_sse)
            if not sse < best_sse:
                continue
            held = (
                replace(raw_h, motion=sig.motion) if self._shared else self._with_model(raw_h, bare)
            )
            y_h, y_hs = simulated_travel(held)
            best_sse = sse
            best = {
                **nominal_row,
                "fit": replace(bare, sse=sse),
                "heldout": held,
                "sse_heldout": float(np.sum((y_h - y_hs) ** 2)),
                "loss_heldout": window_loss(y_h - y_hs, self.settings),
                "bare_of": r["spec"].name,
            }
        return best

    @staticmethod
    def _state_dependent(spec: ModelSpec) -> bool:
        return any(EFFECTS[e].needs_substeps for e in spec.effects)

    def _refine(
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
        base = self._base()
        best: tuple[float, Fit, Replay | None] | None = None
        current = fit
        for i in range(self.refine + 1):
            if not physically_valid(current):
                break  # not what it claims to be: nothing to simulate
            # The last pass's motion is wanted only if it is the best.
            last = i == self.refine and best is not None
            sse, sig = self._scored(raw, current, budget=min(best[0], budget) if last else math.inf)
            if best is None or sse < best[0]:
                best = (sse, current, sig.motion)
            if i == self.refine:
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

    def _profile(
        self,
        raw: Signals,
        fit: Fit,
        motion: Replay | None,
        fixed: dict[str, float],
        f_eff: float,
    ) -> tuple[Fit, Replay | None]:
        """``fit``, or the best (simulated travel) of the fits redone with the effect's
        :meth:`~telesurg_env.effects.Effect.profile_grid` values held, each regressed
        and refined on its own motion."""
        grid = EFFECTS[fit.spec.effects[0]].profile_grid()
        if not grid:
            return fit, motion
        base = self._base()
        for combo in itertools.product(*grid.values()):
            held = {**fixed, **dict(zip(grid, combo, strict=True))}
            trial = fit_model(raw, fit.spec, base, fixed=held, n_eff_factor=f_eff, free_tau=True)
            if not physically_valid(trial):
                continue
            trial, trial_motion = self._refine(raw, trial, held, f_eff, budget=fit.sse)
            if trial_motion is not None and trial.sse < fit.sse:
                fit, motion = trial, trial_motion
        return fit, motion

    def _nested_start(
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
        sse, sig = self._scored(raw, start, budget=fit.sse)
        if sse < fit.sse:
            return replace(start, sse=sse), sig.motion
        return fit, motion

    def _output_error(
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
        bounds = (
            [(0.0, self.base_params.supply_v)] * len(levels)
            + [ranges[k] for k in nonlinear]
            + [DEADZONE_RANGE_V]
        )
        lo = np.array([b[0] for b in bounds])
        hi = np.array([b[1] for b in bounds])

        def vector(f: Fit) -> np.ndarray:
            kf = 1.0 / f.beta["inv_k1"]
            return np.clip(
                np.array(
                    [-f.beta[c] * kf for c in levels]
                    + [f.theta[k] for k in nonlinear]
                    + [f.theta["deadzone_v"]]
                ),
                lo,
                hi,
            )

        z0 = vector(fit)

        def trial(z: np.ndarray) -> Fit:
            beta = {**fit.beta, **{c: -float(z[i]) / k1 for i, c in enumerate(levels)}}
            theta = {
                **fit.theta,
                **{k: float(z[len(levels) + i]) for i, k in enumerate(nonlinear)},
                "deadzone_v": float(z[-1]),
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
            sse = self._scored(raw, trial(z), skip=skip, budget=bound)[0]
            seen[key] = (bound, False) if sse == math.inf else (sse, True)
            return sse

        grid: dict[int, tuple[float, ...]] = {}
        for e in spec.effects:
            for key, values in EFFECTS[e].polish_grid().items():
                if key in names:
                    grid[names.index(key)] = values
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
        # The first simplex: a quarter volt, a fifth of a nonlinear range, 50 mV.
        steps = [0.25] * len(levels) + [0.2 * (ranges[k][1] - ranges[k][0]) for k in nonlinear]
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
        sse, whole = self._scored(raw, trial(z), budget=fit.sse)
        if sse >= fit.sse:
            return fit, motion
        best, best_motion = replace(trial(z), sse=sse), whole.motion
        # The amplitudes and the lag once more by regression, on the polished model's
        # own motion, with its breakaway and threshold held.
        again = fit_model(
            replace(raw, motion=best_motion),
            spec,
            self._base(),
            fixed={**best.theta},
            free_tau=False,
        )
        if physically_valid(again):
            sse_again, sig = self._scored(raw, again, budget=sse)
            if sse_again < sse:
                return replace(again, sse=sse_again), sig.motion
        return best, best_motion

    def _input(self, rec: Recording) -> InputEstimate:
        if self.input_model == "recorded":
            return InputEstimate(rec.u, "recorded", input_noise_v(rec.u), reason="as asked")
        est = reconstruct_input(rec, settings=self.settings, supply_v=self.base_params.supply_v)
        if self.input_model == "loop_law" and est.method != "loop_law":
            # (The reason is written for 'auto', which then goes on with u as recorded.)
            why = est.reason.split(": the recorded input is used")[0].split(": used as")[0]
            raise DataError(
                f"{rec.name}: input_model='loop_law' (--input-model loop_law) needs a PI law "
                f"that explains u down to white noise, but {why}; 'auto' or 'recorded' fits "
                "on u as recorded"
            )
        return est

    def _with_model(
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
        if self.nominal != "paper":
            return sig
        fit = fit or self._nominal_fit
        assert sig.x_raw is not None
        b = sig.bounds
        windows = np.column_stack([b[:-1], b[1:]])
        if sig.keep is not None:
            windows = windows[sig.keep]
        motion = self._simulator(fit, sig.dt).replay(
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

    def _scored(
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
        sig = self._with_model(raw, fit, skip=skip, budget=budget)
        assert sig.motion is not None
        if sig.motion.stopped_at is not None:
            return math.inf, sig
        y, y_sim = simulated_travel(sig)
        return float(np.sum(np.abs(y - y_sim) ** self.settings.fit_loss_power)), sig

    def _simulator(self, fit: Fit, dt: float) -> AxisSimulator:
        """The simulator of a fitted model: the axis parameters and effect plug-ins that
        :meth:`model_params` hands to ``gym.make``; with the record's single-channel
        encoder once the encoder test has found one (:meth:`fit`), at the record's
        resolution."""
        phys = physical(fit.beta, "paper", fit.theta)
        params = axis_params(self.base_params, phys, fit.theta["deadzone_v"])
        res = getattr(self, "_single_channel_res", None)
        if res is None:
            return AxisSimulator(params, dt=dt, effects=effects_of(fit))
        sectors = max(1, round(params.pitch_m / res))
        params = replace(params, encoder_sectors_per_rev=sectors)
        return AxisSimulator(params, dt=dt, effects=effects_of(fit), encoder="single_channel")

    def _raw_signals(self, recording: Recording) -> Signals:
        if self.nominal != "paper":
            return signals(recording, self.cutoff_hz)
        p = self.base_params
        return signals(recording, self.cutoff_hz, self.window_s, (p.travel_min_m, p.travel_max_m))

    def _signals(self, recording: Recording, fit: Fit | None = None) -> Signals:
        return self._with_model(self._raw_signals(recording), fit)

    def _encoder_test(self, recs: list[Recording], fit: Fit) -> EncoderTest:
        """:func:`telesurg_ident.encoder.encoder_test` of ``fit``'s own simulator."""
        return encoder_test(recs, fit, self._simulator, self.settings)

    def _effects_list(self) -> list[dict[str, Any]]:
        """Best first: the fitted effects (a pair's members by their own held-out gain),
        validated on held-out data, then the encoder error, decided on counts."""
        out: list[dict[str, Any]] = []
        if self.chosen_ is not None:
            f = self.chosen_["fit"]
            for name in members_by_gain(self.chosen_, self._singles):
                out.append(
                    {
                        "name": name,
                        "params": {k: float(v) for k, v in effect_params(name, f).items()},
                        "heldout_gain": self.chosen_["heldout_gain"],
                        "heldout_gain_ci95": list(self.chosen_["gain_ci"]),
                        "evidence": (
                            f"explains {100 * self.chosen_['heldout_gain']:.1f} % of the "
                            "nominal's held-out error (95 % interval over held-out "
                            f"segments {100 * self.chosen_['gain_ci'][0]:.1f} to "
                            f"{100 * self.chosen_['gain_ci'][1]:.1f} %)"
                            + self._nested_evidence(name)
                        ),
                    }
                )
        if self.encoder_ is not None and self.encoder_.present:
            out.append(
                {
                    "name": "encoder_direction_error",
                    "params": {},
                    "p_value": self.encoder_.p_value,
                    "evidence": {
                        k: v for k, v in self.encoder_.as_dict().items() if k != "present"
                    },
                }
            )
        return out

    def _nested_evidence(self, name: str) -> str:
        """Why a friction family's bigger member was kept over its simplest one, or its
        simplest one named instead (empty when they were not compared, or when another
        rule, the weight check, named the effect)."""
        n = getattr(self, "nested_", None)
        if (
            n is None
            or n["overridden_by_weight_check"]
            or name
            not in (
                n["member"],
                n["simplest"],
            )
        ):
            return ""
        lo, hi = (100 * v for v in n["gain_over_simplest_ci95"])
        g = 100 * n["gain_over_simplest"]
        share = (
            f"explains {g:.1f} % of {n['simplest']}'s held-out error"
            if g >= 0
            else f"leaves {-g:.1f} % more held-out error than {n['simplest']}"
        )
        over = (
            f"{share} (interval {lo:.1f} to {hi:.1f} %; "
            f"{100 * n['needed_share_of_simplest']:.1f} % needed)"
        )
        if n["kept"]:
            return f"; it {over}"
        if n["same_levels"]:
            why = f"its levels are {n['simplest']}'s under another name"
        elif not n["significant"]:
            edge = ", ".join(n["at_edge"])
            why = "it is not significant on its own" + (
                f" (at the edge of its search range: {edge})" if edge else ""
            )
        else:
            why = f"it {over}"
        if n["chosen_first"]:
            return f"; {n['member']} ranked first, but {why}"
        return f"; {n['member']}: {why}"

    # --------------------------------------------------------------- results
    def _require(self) -> None:
        if not hasattr(self, "extended_"):
            raise NotFittedError("this Diagnoser is not fitted yet: call fit(recording) first")

    def _implausible(self, rec: Recording, stacklevel: int) -> list[str]:
        """Stop on what in ``rec`` is a wrong unit for the paper's axis (u in mV, t in ms:
        a :class:`~telesurg_ident.data.DataError` from
        :func:`~telesurg_ident.data.check_plausible`) and warn of what only looks like
        one; returns the warnings."""
        if self.nominal != "paper":
            return []
        p = self.base_params
        out = []
        for w in check_plausible(
            rec, supply_v=p.supply_v, travel_m=(p.travel_min_m, p.travel_max_m)
        ):
            out.append(f"{rec.name}: {w}")
            warnings.warn(out[-1], UserWarning, stacklevel=stacklevel)
        return out

    def predict(self, recording: Recording, *, model: str = "extended") -> np.ndarray:
        """The channel (V or N) the fitted model predicts for ``recording``'s motion: for
        the paper's model one value per window of ``recording`` (its input over the
        window, from the measured travel), for the linear model one per sample."""
        self._require()
        _check_recording(recording, "predict")
        self._implausible(recording, stacklevel=2)
        _check_model(model)
        row = self.extended_ if model == "extended" else self.nominal_
        r, y = channel_residual(self._signals(recording, row["fit"]), row["fit"], self._base())
        return y - r

    def error_pct(self, recording: Recording, *, model: str = "extended") -> float:
        """Relative channel error ``100 ||y - y_hat|| / ||y||`` (the EMPS measure)."""
        self._require()
        _check_recording(recording, "error_pct")
        self._implausible(recording, stacklevel=2)
        _check_model(model)
        row = self.extended_ if model == "extended" else self.nominal_
        return self._error_pct(self._signals(recording, row["fit"]), row["fit"])

    def _error_pct(self, sig: Signals, fit: Fit) -> float:
        r, y = channel_residual(sig, fit, self._base())
        norm = float(np.linalg.norm(y))
        # A held-out stretch in which the motor is never driven has no channel to
        # compare with: no figure rather than a division by zero.
        return float(100 * np.linalg.norm(r) / norm) if norm > 0.0 else math.nan

    def score(self, recording: Recording) -> float:
        """Coefficient of determination R^2 of the extended model on the channel."""
        self._require()
        _check_recording(recording, "score")
        self._implausible(recording, stacklevel=2)
        fit = self.extended_["fit"]
        r, y = channel_residual(self._signals(recording, fit), fit, self._base())
        return float(1 - np.sum(r**2) / np.sum((y - np.mean(y)) ** 2))

    def report(self) -> dict[str, Any]:
        """The JSON-able result: effects (best first), nominal, extended and the gain."""
        self._require()
        ho = self.recordings_["heldout"]

        def model(row: dict[str, Any], name: str) -> dict[str, Any]:
            f: Fit = row["fit"]
            # The held-out windows with the model's motion (interleaved blocks), else
            # the held-out recording.
            pct = (
                self._error_pct(row["heldout"], f)
                if row.get("heldout") is not None
                else self.error_pct(ho, model=name)
            )
            return {
                "structure": f.spec.name,
                "params": {**physical(f.beta, f.spec.nominal, f.theta).as_dict(), **f.theta},
                "std": f.beta_std,
                "error": {
                    "heldout_rms": math.sqrt(row["sse_heldout"] / row["n_heldout"]),
                    "heldout_pct": pct,
                },
            }

        nom = model(self.nominal_, "nominal")
        ext = model(self.extended_, "extended")
        return {
            "input": None if self.input_ is None else self.input_.summary(),
            "effects": self.effects_,
            "nominal": nom,
            "extended": ext,
            "gain": {
                "heldout_pct_nominal": nom["error"]["heldout_pct"],
                "heldout_pct_extended": ext["error"]["heldout_pct"],
                "ratio": ext["error"]["heldout_pct"] / nom["error"]["heldout_pct"]
                if nom["error"]["heldout_pct"] > 0
                else math.nan,
                "closed_loop": None
                if self.closed_loop_ is None
                else {k: v for k, v in self.closed_loop_.items() if not k.startswith("x_")},
            },
            "ranking": [
                {
                    "structure": r["spec"].name,
                    "bic": r["bic"],
                    "heldout_gain": r["heldout_gain"],
                    "heldout_gain_ci95": list(r["gain_ci"]),
                    "at_edge": r["at_edge"],
                    "physical": r["valid"],
                    "significant": r["significant"],
                }
                for r in self.ranking_
            ],
            "cannot_decide": [
                {"effect": k, "reason": v} for k, v in sorted(self.undecidable_.items())
            ],
            "excitation": None if self.excitation_ is None else self.excitation_.summary(),
            "encoder_test": None if self.encoder_ is None else self.encoder_.as_dict(),
            "nested": getattr(self, "nested_", None),
            "warnings": list(self.warnings_),
        }
