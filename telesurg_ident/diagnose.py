"""What the simulation gets wrong about a recording, why, and what fixing it gains.

:class:`Diagnoser` (scikit-learn style: ``fit`` / ``predict`` / ``score``; fitted
attributes end in ``_``) runs the stages, one module each:

1. **signals** (:mod:`telesurg_ident.signals`, :mod:`telesurg_ident.inputs`): the
   record's windows of encoder counts, and the recorded input denoised through the loop
   law that made it, when there is one;
2. **structures and regression** (:mod:`telesurg_ident.models`): the nominal structure
   fitted by least squares with standard errors (the paper's model as an output error
   on the travel over short windows, or a linear inertia + viscous + offset model on the
   force channel), then every candidate effect the data can decide
   (:func:`~telesurg_ident.select.cannot_decide`) on top of the re-fitted nominal, one
   by one and in pairs of the best three;
3. **estimation** (:mod:`telesurg_ident.estimate`): a state-dependent candidate of the
   paper's model refined on its own motion, which the simulator computes, and polished
   on the simulated travel;
4. **selection** (:mod:`telesurg_ident.select`, :mod:`telesurg_ident.verdict`): every
   model judged by the simulator's own travel against the held-out data (interleaved
   blocks of the record, or a second recording); the best reported only if it is
   physical, not at the edge of a search range, and lowers the held-out error by at
   least ``min_gain`` with the lower end of a block-bootstrap interval over held-out
   segments above zero;
5. **encoder test** (:mod:`telesurg_ident.encoder`): the paper's encoder direction
   error is not a force-channel effect: it is decided by whether the measured position
   keeps moving the old way after the command reverses while the carriage moves (a
   quadrature encoder sees the coasting; the paper's single-channel encoder counts it
   backwards);
6. **report** (:meth:`Diagnoser.report`, :mod:`telesurg_ident.report`): the held-out
   gain on the force channel and, when the recording says which PI produced it, in
   closed-loop re-simulation (:mod:`telesurg_ident.resim`).

Results travel as typed objects: :class:`~telesurg_ident.verdict.Judged` rows
(``ranking_``, ``singles_``, ``nominal_``, ``extended_``), the
:class:`~telesurg_ident.verdict.Verdict` (``verdict_``),
:class:`~telesurg_ident.verdict.FoundEffect` (``effects_``),
:class:`~telesurg_ident.encoder.EncoderTest` (``encoder_``),
:class:`~telesurg_ident.resim.ClosedLoop` (``closed_loop_``); :meth:`Diagnoser.report`
turns them into JSON.
"""

from __future__ import annotations

import inspect
import math
import warnings
from dataclasses import replace
from typing import Any, NamedTuple

import numpy as np

from telesurg_env.effects import EFFECTS, Effect, EncoderDirectionError
from telesurg_env.params import AxisParams, paper_axis
from telesurg_ident.data import DataError, Recording, Undecidable, check_plausible, validate
from telesurg_ident.encoder import UNQUANTISED_RESOLUTION_M, encoder_test
from telesurg_ident.estimate import Estimator, axis_constants
from telesurg_ident.inputs import InputEstimate, input_noise_v, reconstruct_input
from telesurg_ident.models import (
    CANDIDATES,
    Fit,
    ModelSpec,
    Signals,
    channel_residual,
    effect_params,
    effects_of,
    evaluate,
    fit_model,
    lag_range,
    physical,
    physically_valid,
    pins_gravity,
    signals,
    simulated_travel,
)
from telesurg_ident.resim import ClosedLoop, axis_params, encoder_resolution, resimulate
from telesurg_ident.select import (
    SETTINGS_RANGES,
    Settings,
    at_edge,
    cannot_decide,
    check_range,
    excitation,
    heldout_windows,
    window_loss,
)
from telesurg_ident.verdict import Judged, bic, choose, found_effects

__all__ = ["MODELS", "Diagnoser", "FitHeldout", "NotFittedError"]

#: Noise on a recorded input used as it is above which the diagnosis warns (V RMS):
#: 5 mV misplaces the start of a slow PI ramp through the threshold by tens of ms.
NOISY_INPUT_V = 5e-3


class NotFittedError(ValueError, AttributeError):
    """``predict``/``score``/``report`` called before ``fit``.

    A :class:`ValueError` and an :class:`AttributeError`, like scikit-learn's
    ``sklearn.exceptions.NotFittedError``: ``except ValueError`` catches it, and
    ``hasattr`` on a fitted-only result is ``False``.
    """


class FitHeldout(NamedTuple):
    """A pair of what was fitted and what was held out (recordings or signals)."""

    fit: Any
    heldout: Any


#: The models a fitted Diagnoser can predict with.
MODELS = ("extended", "nominal")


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


#: A fitted K1 this many times above or below the axis's own is not a mismatch of D or
#: the mass (the benchmark draws +-30 %) but a unit error of the recorded input.
PLAUSIBLE_K1_FACTOR = 5.0
#: A weight fitted under this share of the given axis's (its K3 g, the benchmark's mass
#: mismatch is +-30 %), with a threshold nearer another of the paper's axes', is a hint
#: that the record is of that axis (a new user's x record diagnosed as z: 0.00007 V and
#: 3.00 V, against z's 0.112 V and 5 V, and no word of it).
OTHER_AXIS_WEIGHT_SHARE = 0.1
#: The linear model's derivative filter cutoff when none is given (Hz), or a fifth of
#: the Nyquist frequency if lower: EMPS's motion lives under 10 Hz, its encoder's
#: quantisation above.
LINEAR_CUTOFF_HZ = 50.0


#: What ``base_params=None`` and ``settings=None`` stand for (both frozen: shared).
_DEFAULT_AXIS = paper_axis("z")
_DEFAULT_SETTINGS = Settings()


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
        white noise, when the recording has ``ref``, and without ``ref`` averages it
        between its jumps (:func:`~telesurg_ident.inputs.smoothed_input`);
        ``"recorded"`` uses it as recorded; ``"loop_law"`` requires the law.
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
        if settings is not None and not isinstance(settings, Settings):
            raise TypeError(
                "settings must be a telesurg_ident.select.Settings or None, got "
                f"{type(settings).__name__}"
            )
        if min_gain is not None:
            check_range("min_gain", min_gain, *SETTINGS_RANGES["min_gain"])
        if cutoff_hz is not None:
            # The data's Nyquist frequency bounds it from above (the filter says so).
            check_range("cutoff_hz", cutoff_hz, 0.0, math.inf, False, False, False)
        check_range("window_s", window_s, 0.0, math.inf, False, False, False)
        check_range("refine", refine, 0, 10, True, True, True)
        if not isinstance(resimulate_closed_loop, bool | np.bool_):
            raise TypeError(
                f"resimulate_closed_loop must be True or False, got {resimulate_closed_loop!r}"
            )
        if input_model not in ("auto", "recorded", "loop_law"):
            raise ValueError(
                f"input_model must be 'auto', 'recorded' or 'loop_law', got {input_model!r}"
            )
        # Stored as given (None too), as scikit-learn's estimators do; the values a fit
        # uses are _axis, _settings and _min_gain, and after a fit base_params_,
        # settings_ and min_gain_.
        self.nominal = nominal
        self.candidates = candidates
        self.base_params = base_params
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
        parameter changes unless all are valid. (A ``min_gain`` of None is the
        settings' own, whichever settings are set.)

        Returns
        -------
        Diagnoser
            ``self``.
        """
        valid = self._get_param_names()
        unknown = sorted(set(params) - set(valid))
        if unknown:
            raise ValueError(f"invalid parameter(s) {unknown} for Diagnoser; valid: {valid}")
        checked = type(self)(**{**self.get_params(), **params})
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
            "base_params": None,
            "min_gain": None,
            "cutoff_hz": None,
            "window_s": 0.05,
            "refine": 2,
            "resimulate_closed_loop": True,
            "input_model": "auto",
            "settings": None,
        }
        shown = [
            f"{name}={value!r}"
            for name, value in self.get_params().items()
            if name not in defaults or not _same(value, defaults[name])
        ]
        return f"{type(self).__name__}({', '.join(shown)})"

    # ------------------------------------------ the parameters' values in use
    @property
    def _axis(self) -> AxisParams:
        """``base_params``, or the paper's z axis."""
        return _DEFAULT_AXIS if self.base_params is None else self.base_params

    @property
    def _settings(self) -> Settings:
        """``settings``, or the defaults."""
        return _DEFAULT_SETTINGS if self.settings is None else self.settings

    @property
    def _min_gain(self) -> float:
        """``min_gain``, or the settings' own."""
        return self._settings.min_gain if self.min_gain is None else self.min_gain

    # ---------------------------------------------------------------- fitting
    def _base(self) -> dict[str, float]:
        return axis_constants(self._axis)

    def fit(self, recording: Recording, validation: Recording | None = None) -> Diagnoser:
        """Fit on ``recording`` and judge on held-out data: ``validation`` if given,
        else (the paper's model) the last 30 % of each of ``settings.n_segments`` cycles
        of the record's windows, or (the linear model) its last 30 %."""
        _check_recording(recording, "fit")
        if validation is not None:
            _check_recording(validation, "fit (validation)")
        self.warnings_: list[str] = []
        self.base_params_, self.settings_, self.min_gain_ = (
            self._axis,
            self._settings,
            self._min_gain,
        )
        paper = self.nominal == "paper"
        settings = self.settings_
        if paper:
            # Unit errors stop here, before any fitting (the command line says so too).
            for rec in (recording, validation):
                if rec is not None:
                    self.warnings_ += self._implausible(rec, stacklevel=3)
            # The recorded input is a measurement: denoise it through the loop law that
            # made it, when there is one (telesurg_ident.inputs).
            self.input_ = self._input(recording)
            recording = replace(recording, u=self.input_.u)
            est = self.input_
            left = est.noise_left_v if est.method == "smoothed" else est.noise_rms_v
            if (
                est.method in ("recorded", "smoothed")
                and self.input_model == "auto"
                and (left is not None and left > NOISY_INPUT_V)
            ):
                used = "as recorded" if est.method == "recorded" else "smoothed"
                w = (
                    f"{recording.name}: u is used {used} with about {1e3 * left:.0f} mV "
                    "RMS of noise, which moves the starts of motion through the deadzone "
                    f"({est.reason})"
                )
                if recording.ref is None:
                    # Measured on a new user's trial (2026-12-18): 5 of 11 no-effect
                    # records with 10-50 mV of noise on u and no ref had an effect
                    # reported (a current limit, a breakaway without a running level)
                    # with u as recorded, none of the same records with their ref.
                    w += (
                        ". Without a reference no loop law can take the noise out, and "
                        "noise of 10-50 mV has made false effects (a current limit, a "
                        "breakaway). Give the loop's reference (a ref column) if it had "
                        "one"
                    )
                else:
                    # With a reference the law was fitted and did not explain u: what
                    # a user can do about it.
                    w += (
                        ". Effects that turn on the starts of motion may be missed or "
                        "named wrong: log the command before its noise if the logger can, "
                        "or check --kp/--ki if given (the law tried: a PI with its "
                        "integrator clamped or held while the output saturates)"
                    )
                self._warn(w, 2)
            if validation is not None:
                validation = replace(validation, u=self._input(validation).u)
        else:
            self.input_ = None
        # Held out: interleaved blocks of the record's windows (the paper's model), so
        # that both parts see the whole record's excitation; a second recording if one
        # is given; the last 30 % for the linear model's per-sample regression. A
        # candidate's first pass switches its friction on the measured velocity, the
        # refinements on the candidate's own simulated motion (Signals.motion).
        shared = validation is None and paper
        if shared:
            fit_rec = ho_rec = recording
            raw = self._raw_signals(recording)
            ho = heldout_windows(raw.bounds.size - 1, settings)
            kept = np.ones(ho.size, dtype=bool) if raw.keep is None else raw.keep
            raw_f, raw_h = replace(raw, keep=kept & ~ho), replace(raw, keep=kept & ho)
        else:
            if validation is None:
                fit_rec, ho_rec = recording.split(0.7)
            else:
                fit_rec, ho_rec = recording, validation
            raw_f = self._raw_signals(fit_rec)
            raw_h = self._raw_signals(ho_rec)
        # The encoder test fits nothing, so it reads all the data.
        every = [recording] if shared else [fit_rec, ho_rec]
        if paper:
            f_eff = 1.0  # one sample per window
        else:
            fs = 1.0 / fit_rec.dt
            fc = min(LINEAR_CUTOFF_HZ, 0.2 * fs / 2) if self.cutoff_hz is None else self.cutoff_hz
            f_eff = min(1.0, 2 * fc / fs)
        base = self._base()
        nominal_spec = ModelSpec(self.nominal)
        # A horizontal axis carries no weight: its K3g is 0, not a free parameter (a free
        # one would take up part of a friction that differs by direction).
        pinned = {"gravity_v": 0.0} if paper and self._axis.gravity_v == 0.0 else {}
        nominal = fit_model(raw_f, nominal_spec, base, fixed=pinned, n_eff_factor=f_eff)
        fixed = (
            {**pinned, **{k: nominal.theta[k] for k in ("deadzone_v", "tau_s")}} if paper else {}
        )
        est = Estimator(
            self._axis, settings, passes=self.refine, nominal_fit=nominal, shared=shared
        )
        self.estimator_ = est
        if paper and physically_valid(nominal):
            self._check_k1(recording, nominal)
            self._check_axis(recording, nominal)
            # A single-channel encoder counts every coasting after a reversal backwards,
            # which a friction would otherwise be fitted to explain: when the nominal's
            # own coasting says the record has one, every candidate (the nominal too)
            # is judged with it, and the effects are what is left.
            pre = encoder_test(every, nominal, est.simulator, settings)
            if pre.present and pre.p_value is not None and pre.p_value < settings.encoder_p_value:
                est.single_channel_res = min(
                    encoder_resolution(r.x) or UNQUANTISED_RESOLUTION_M for r in every
                )
        self.excitation_ = excitation(raw_f, base, settings) if paper else None
        undecidable = self._undecidable(raw_h) if paper else {}

        single_theta: dict[str, dict[str, float]] = {}
        #: Each friction family's simplest member's fit (judged first).
        simplest: dict[str, Fit] = {}
        #: The nominal's polished fit (judged before any candidate).
        nominal_fits: list[Fit] = []

        def judge(spec: ModelSpec) -> Judged:
            # Pairs keep their members' nonlinear parameters from the single fits.
            extra: dict[str, float] = {}
            if len(spec.effects) > 1:
                for e in spec.effects:
                    extra.update(single_theta.get(e, {}))
            fixed_here = {**fixed, **extra}
            if paper:
                # tau is re-fitted for every candidate; it starts from the axis's own
                # (an effect the nominal lacks distorts the nominal's, up to the bound).
                fixed_here["tau_s"] = self._axis.time_constant_s
            if pins_gravity(spec):
                fixed_here["gravity_v"] = self._axis.gravity_v
            if spec == nominal_spec:
                fit = nominal
            else:
                fit = fit_model(
                    raw_f, spec, base, fixed=fixed_here, n_eff_factor=f_eff, free_tau=True
                )
            motion = None  # the fitted model's motion over raw_f's record
            if paper and (est.state_dependent(spec) or spec == nominal_spec):
                family = EFFECTS[spec.effects[0]].family if len(spec.effects) == 1 else None
                fit, motion = est.polished(
                    raw_f,
                    fit,
                    fixed_here,
                    f_eff,
                    simplest.get(family) if family else None,
                    nominal=nominal_fits[0] if nominal_fits else None,
                )
                if spec == nominal_spec:
                    nominal_fits.append(fit)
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
                    self._unfittable(recording, raw_f, fit)
                # Not what it claims to be: nothing to simulate, never chosen.
                n_h = len(raw_h.bounds) - 1 if raw_h.keep is None else int(raw_h.keep.sum())
                y_h = np.zeros(n_h)
                y_sim = np.full(n_h, np.inf)
            elif paper:
                # Judged on the simulator's own motion of the fitted model (one replay
                # of the record serves the fit's refinement and the held-out blocks).
                if shared:
                    if motion is None:
                        motion = est.with_model(raw_f, fit).motion
                    held_sig = replace(raw_h, motion=motion)
                else:
                    held_sig = est.with_model(raw_h, fit)
                y_h, y_sim = simulated_travel(held_sig)
            else:
                _, y_h, y_sim = evaluate(raw_h, fit, base)
            loss = window_loss(y_h - y_sim, settings)
            return Judged(
                spec=spec,
                fit=fit,
                heldout=held_sig,
                sse_heldout=float(np.sum((y_h - y_sim) ** 2)),
                loss_heldout=loss,
                n_heldout=y_h.size,
                bic=bic(float(np.sum(loss)), y_h.size, fit.n_params, f_eff),
            )

        nominal_row = judge(nominal_spec)
        cands = [
            c
            for c in self.candidates
            if not (EFFECTS[c].acts_on_terminal_voltage and not paper) and c not in undecidable
        ]
        # A family's simplest member first: its fit starts the bigger ones.
        cands.sort(key=lambda c: len(EFFECTS[c].amplitudes) if EFFECTS[c].family else 0)
        singles = [judge(ModelSpec(self.nominal, (c,))) for c in cands]
        singles.sort(key=lambda r: r.bic)
        # Pairs of the best three; the constant-level frictions are nested in one
        # another (Coulomb is Stribeck without the bump, and asymmetric with equal
        # sides), so pairs among them say nothing new.
        top = [r.effects[0] for r in singles[:3]]
        pairs = [
            judge(ModelSpec(self.nominal, tuple(sorted((ea, eb)))))
            for i, ea in enumerate(top)
            for eb in top[i + 1 :]
            if EFFECTS[ea].family is None or EFFECTS[ea].family != EFFECTS[eb].family
        ]
        results = sorted([*singles, *pairs], key=lambda r: r.bic)
        if paper:
            nominal_row = est.best_nominal(nominal_row, results, raw_f, raw_h)
        for r in results:
            r.valid = physically_valid(r.fit)
            r.at_edge = at_edge(r.fit, raw_f, settings) if paper else []
            if paper and self.excitation_ is not None:
                r.unsupported = "; ".join(
                    why
                    for e in r.spec.effects
                    if (why := EFFECTS[e].unsupported(r.fit.theta, self.excitation_))
                )
        verdict = choose(
            results,
            singles,
            nominal_row,
            settings=settings,
            base_params=self._axis,
            min_gain=self._min_gain,
        )
        if verdict.weight_note:
            self._warn(f"{recording.name}: {verdict.weight_note}", 2)
        self.verdict_ = verdict
        self.undecidable_ = undecidable
        self.nominal_ = nominal_row
        self.singles_ = singles
        self.ranking_ = results
        self.chosen_ = verdict.chosen
        self.nested_ = verdict.nested
        self.extended_ = verdict.chosen if verdict.chosen is not None else nominal_row
        self.encoder_ = (
            encoder_test(every, self.extended_.fit, est.simulator, settings) if paper else None
        )
        self.signals_ = FitHeldout(raw_f, raw_h)
        self.recordings_ = FitHeldout(fit_rec, ho_rec)
        self.effects_ = found_effects(verdict, singles, self.encoder_)
        if paper:
            self._check_lag(recording, self.extended_.fit)
        for e in self.effects_:
            if e.name in EFFECTS and (why := EFFECTS[e.name].hint(e.params, self._axis)):
                self._warn(f"{recording.name}: {why}", 2)
        self.closed_loop_ = self._closed_loop(ho_rec) if self.resimulate_closed_loop else None
        return self

    def _warn(self, text: str, stacklevel: int) -> None:
        """Keep ``text`` in ``warnings_`` and issue it as a ``UserWarning``,
        ``stacklevel`` counted from the caller (as :func:`warnings.warn` would)."""
        self.warnings_.append(text)
        warnings.warn(text, UserWarning, stacklevel=stacklevel + 1)

    def _check_k1(self, recording: Recording, nominal: Fit) -> None:
        """Warn of a fitted K1 that says u is not in volts."""
        k1 = physical(nominal.beta, "paper", nominal.theta).k1_v_s_m
        k1_axis = self._axis.k1_v_s_m
        if not 1 / PLAUSIBLE_K1_FACTOR <= k1 / k1_axis <= PLAUSIBLE_K1_FACTOR:
            # A unit the range checks cannot see: u as a duty cycle or a fraction of the
            # supply moves the carriage with a K1 far below any motor's.
            w = (
                f"{recording.name}: the fitted K1 is {k1:.3g} V.s/m, {k1 / k1_axis:.2g} "
                f"times the {self._axis.name} axis's {k1_axis:.3g}: is u in volts "
                "(not a duty cycle or a fraction of the supply)?"
            )
            self._warn(w, 3)

    def _check_axis(self, recording: Recording, nominal: Fit) -> None:
        """Warn when the nominal's weight and threshold look like another of the paper's
        axes than the one given: a weight under :data:`OTHER_AXIS_WEIGHT_SHARE` of the
        axis's own, and a threshold nearer a horizontal axis's (only an axis with a
        weight can tell: x and y carry none, and their thresholds overlap z's within
        the mismatches a real axis has)."""
        own = self._axis.gravity_v
        if not own > 0.0 or "gravity_v" in nominal.theta:
            return
        phys = physical(nominal.beta, "paper", nominal.theta)
        dz = nominal.theta["deadzone_v"]
        if abs(phys.k3g_v) >= OTHER_AXIS_WEIGHT_SHARE * own:
            return
        near = min(("x", "y"), key=lambda a: abs(paper_axis(a).deadzone_v - dz))
        if abs(paper_axis(near).deadzone_v - dz) >= abs(self._axis.deadzone_v - dz):
            return
        w = (
            f"{recording.name}: the fitted weight term K3 g is {phys.k3g_v:.2g} V and the "
            f"threshold {dz:.3g} V, against the {self._axis.name} axis's {own:.3g} V and "
            f"{self._axis.deadzone_v:g} V: is this a record of the {near} axis (no weight, "
            f"a {paper_axis(near).deadzone_v:g} V threshold)? Give --axis {near} (or its "
            "parameters)"
        )
        self._warn(w, 3)

    def _check_lag(self, recording: Recording, extended: Fit) -> None:
        """Warn of an extended model (the one reported) whose lag sits at an end of its
        search range: the axis is slower or faster than any the search covers, or an
        effect no candidate has distorts it, and effects found on it may stand in for
        the lag (a new user's 50 ms plant came out at 9.99 ms, with a dead time and the
        encoder's error reported that its record did not have). The nominal's own lag
        is not the test: a dead time it lacks puts it at 10 ms too (benchmark seed
        2003, whose dead time is found)."""
        tau = extended.theta.get("tau_s")
        lo, hi = lag_range(self._base())
        if tau is None or lo * 1.02 < tau < hi / 1.02:
            return
        w = (
            f"{recording.name}: the extended model's lag K2/K1 is {1e3 * tau:.3g} ms, at "
            f"the end of its {1e3 * lo:g}-{1e3 * hi:g} ms search range (the "
            f"{self._axis.name} axis's is {1e3 * self._axis.time_constant_s:.2g} ms): "
            "either the axis is slower or faster than the search covers, or an effect no "
            "candidate has distorts it; effects found may stand in for the lag"
        )
        self._warn(w, 3)

    def _undecidable(self, raw_h: Signals) -> dict[str, str]:
        """Each candidate the data cannot decide, with the reason (the fit data's
        excitation, ``excitation_``; every candidate when the held-out data hardly
        move, as every verdict is judged on them)."""
        settings = self._settings
        assert self.excitation_ is not None
        out = {
            c: why for c in self.candidates if (why := cannot_decide(c, self.excitation_, settings))
        }
        held = excitation(raw_h, self._base(), settings)
        if held.moving_fraction < settings.min_moving_fraction:
            why = (
                f"the held-out data hardly move ({100 * held.moving_fraction:.1f} % of the "
                "time): nothing to judge a fit on"
            )
            out = {c: out.get(c, why) for c in self.candidates}
        return out

    def _unfittable(self, recording: Recording, raw_f: Signals, fit: Fit) -> None:
        """Raise why the paper's nominal cannot be fitted: the carriage hardly moves
        (:class:`~telesurg_ident.data.Undecidable`), or it moves unlike a driven one."""
        settings = self._settings
        moving = excitation(raw_f, self._base(), settings).moving_fraction
        if moving < settings.min_moving_fraction:
            # The record does not say how the carriage answers its input.
            raise Undecidable(
                f"{recording.name}: the carriage moves {100 * moving:.1f} % of the time "
                f"(needs {100 * settings.min_moving_fraction:.0f} %): not even the nominal "
                "model can be fitted, and the data cannot decide any effect"
            )
        raise DataError(
            f"{recording.name}: the paper's model cannot be fitted to this record "
            f"(K1 = {physical(fit.beta, 'paper', fit.theta).k1_v_s_m:.3g} V.s/m): "
            "is the carriage driven at all?"
        )

    def model_params(self, model: str = "extended") -> tuple[AxisParams, list[Effect]]:
        """The fitted model as the simulator takes it: axis parameters (``base_params``
        with the fitted K1, K2, K3g and deadzone) and the found effects' plug-ins, ready
        for ``gym.make("TeleSurg/LeadScrew-v0", params=..., effects=...)``."""
        self._require()
        _check_model(model)
        if self.nominal != "paper":
            raise ValueError("model_params needs the paper's nominal structure")
        fit = (self.extended_ if model == "extended" else self.nominal_).fit
        phys = physical(fit.beta, "paper", fit.theta)
        effects = effects_of(fit)
        if model == "extended" and self.encoder_ is not None and self.encoder_.present:
            effects.append(EncoderDirectionError())
        return axis_params(self._axis, phys, fit.theta["deadzone_v"]), effects

    def resimulate(self, recording: Recording, *, model: str = "extended") -> np.ndarray:
        """The encoder reading the fitted model predicts for ``recording`` in closed loop
        under the recording's own PI (``recording.ref`` and ``.controller`` needed)."""
        self._require()
        _check_recording(recording, "resimulate")
        params, effects = self.model_params(model)
        return resimulate(recording, params, effects)

    def _closed_loop(self, rec: Recording) -> ClosedLoop | None:
        """Position error in closed-loop re-simulation, nominal vs. extended (None when
        the recording does not say what tracked what). A closed-loop run needs a
        contiguous stretch: with interleaved held-out blocks it is the whole record
        (``data`` says so), else the held-out recording."""
        if self.nominal != "paper" or rec.ref is None or not rec.controller:
            return None
        x_nom = self.resimulate(rec, model="nominal")
        x_ext = self.resimulate(rec, model="extended")
        return ClosedLoop.of(
            rec.x,
            x_nom,
            x_ext,
            "whole record (fit and held-out windows)" if self.estimator_.shared else "held-out",
        )

    def _input(self, rec: Recording) -> InputEstimate:
        if self.input_model == "recorded":
            return InputEstimate(rec.u, "recorded", input_noise_v(rec.u), reason="as asked")
        est = reconstruct_input(rec, settings=self._settings, supply_v=self._axis.supply_v)
        if self.input_model == "loop_law" and est.method != "loop_law":
            # (The reason is written for 'auto', which then goes on with u as recorded.)
            why = est.reason.split(": the recorded input is used")[0].split(": used as")[0]
            raise DataError(
                f"{rec.name}: input_model='loop_law' (--input-model loop_law) needs a PI law "
                f"that explains u down to white noise, but {why}; 'auto' or 'recorded' fits "
                "on u as recorded"
            )
        return est

    def _raw_signals(self, recording: Recording) -> Signals:
        if self.nominal != "paper":
            return signals(recording, self.cutoff_hz)
        p = self._axis
        return signals(recording, self.cutoff_hz, self.window_s, (p.travel_min_m, p.travel_max_m))

    def _signals(self, recording: Recording, fit: Fit) -> Signals:
        """``recording``'s signals, with ``fit``'s simulated motion (the paper's model)."""
        raw = self._raw_signals(recording)
        return self.estimator_.with_model(raw, fit) if self.nominal == "paper" else raw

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
        p = self._axis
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
        fit = (self.extended_ if model == "extended" else self.nominal_).fit
        r, y = channel_residual(self._signals(recording, fit), fit, self._base())
        return y - r

    def error_pct(self, recording: Recording, *, model: str = "extended") -> float:
        """Relative channel error ``100 ||y - y_hat|| / ||y||`` (the EMPS measure)."""
        self._require()
        _check_recording(recording, "error_pct")
        self._implausible(recording, stacklevel=2)
        _check_model(model)
        fit = (self.extended_ if model == "extended" else self.nominal_).fit
        return self._error_pct(self._signals(recording, fit), fit)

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
        fit = self.extended_.fit
        r, y = channel_residual(self._signals(recording, fit), fit, self._base())
        return float(1 - np.sum(r**2) / np.sum((y - np.mean(y)) ** 2))

    def report(self) -> dict[str, Any]:
        """The JSON-able result: effects (best first), nominal, extended and the gain."""
        self._require()
        ho = self.recordings_.heldout

        def model(row: Judged, name: str) -> dict[str, Any]:
            f = row.fit
            # The held-out windows with the model's motion (interleaved blocks), else
            # the held-out recording.
            pct = (
                self._error_pct(row.heldout, f)
                if row.heldout is not None
                else self.error_pct(ho, model=name)
            )
            return {
                "structure": f.spec.name,
                "params": {**physical(f.beta, f.spec.nominal, f.theta).as_dict(), **f.theta},
                "std": f.beta_std,
                "error": {
                    "heldout_rms": math.sqrt(row.sse_heldout / row.n_heldout),
                    "heldout_pct": pct,
                },
            }

        nom = model(self.nominal_, "nominal")
        ext = model(self.extended_, "extended")
        return {
            "input": None if self.input_ is None else self.input_.summary(),
            "effects": [e.as_dict() for e in self.effects_],
            "nominal": nom,
            "extended": ext,
            "gain": {
                "heldout_pct_nominal": nom["error"]["heldout_pct"],
                "heldout_pct_extended": ext["error"]["heldout_pct"],
                "ratio": ext["error"]["heldout_pct"] / nom["error"]["heldout_pct"]
                if nom["error"]["heldout_pct"] > 0
                else math.nan,
                "closed_loop": None if self.closed_loop_ is None else self.closed_loop_.summary(),
            },
            "ranking": [
                {
                    "structure": r.spec.name,
                    # The candidate's fitted effects (what an "absent level" or an
                    # "edge" in ``rejected`` is about).
                    "params": {e: effect_params(e, r.fit) for e in r.spec.effects},
                    "bic": r.bic,
                    "heldout_gain": r.heldout_gain,
                    "heldout_gain_ci95": list(r.gain_ci),
                    "at_edge": r.at_edge,
                    "physical": r.valid,
                    "significant": r.significant,
                    "rejected": r.rejected,
                }
                for r in self.ranking_
            ],
            "cannot_decide": [
                {"effect": k, "reason": v} for k, v in sorted(self.undecidable_.items())
            ],
            "excitation": None if self.excitation_ is None else self.excitation_.summary(),
            "encoder_test": None if self.encoder_ is None else self.encoder_.as_dict(),
            "nested": None if self.nested_ is None else self.nested_.as_dict(),
            "warnings": list(self.warnings_),
        }
