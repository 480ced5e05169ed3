"""Physical effects beyond the paper's model, as plug-ins of the simulator.

Each effect is one small frozen dataclass with named parameters (units in the names)
and a fixed ``name`` that tools read (the identification workflow reports these
names). The simulator asks each effect for one of four things:

* ``kernel_terms()``: its friction, as terms of the compiled plant's friction law
  (:data:`telesurg_env.plant.FRICTION_TERMS`: a level per direction, a Stribeck bump, a
  band of the travel; volts of armature-voltage equivalent, V = R_a/K_a x torque),
  opposing the motion;
* ``current_limit_a``: a limit on the armature current (the driver's);
* ``input_delay_s``: a dead time on the input (added to the actuation latency);
* ``single_channel_encoder``: the paper's encoder that counts in the direction of
  the command.

The same objects are used by the simulator and by the identification code, so an
identified model goes straight back into ``gym.make(..., effects=[...])``.

The friction effects act on top of the paper's deadzone, which stays in place.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

if TYPE_CHECKING:
    from telesurg_env.params import AxisParams

__all__ = [
    "CANDIDATES",
    "EFFECTS",
    "EXTRA_EFFECTS",
    "AsymmetricFriction",
    "CoastingDriver",
    "CoulombFriction",
    "CurrentLimit",
    "Effect",
    "EncoderChatter",
    "EncoderDirectionError",
    "FastDecayDriver",
    "PositionDependentFriction",
    "StribeckFriction",
    "TransportDelay",
    "make_effect",
]


@dataclass(frozen=True)
class Effect:
    """Base class: an effect that changes nothing until a subclass says so."""

    name: ClassVar[str] = "none"
    #: Whether the effect makes the dynamics state dependent (needs substeps).
    needs_substeps: ClassVar[bool] = False
    #: Whether the effect replaces the encoder by the paper's single-channel one.
    single_channel_encoder: ClassVar[bool] = False
    #: Whether the driver leaves the motor open (not shorted) while the PWM is off.
    open_circuit_when_off: ClassVar[bool] = False
    #: The driver mode the effect sets in the plant (0: the paper's, the terminals at
    #: V_m; 1: open inside the deadzone; 2: a fast-decay bridge). One driver per axis.
    driver_mode: ClassVar[int] = 0

    @property
    def chatter_rate_hz(self) -> float:
        """Rate of spurious encoder-edge bounces this effect adds (1/s; 0: none)."""
        return 0.0

    @property
    def input_delay_s(self) -> float:
        """Dead time this effect adds on the input (s)."""
        return 0.0

    def kernel_terms(self) -> dict[str, float]:
        """The effect's friction as terms of the plant's friction law
        (:func:`telesurg_env.plant.friction_v`; names in
        :data:`~telesurg_env.plant.FRICTION_TERMS`); none for an effect without friction."""
        return {}

    @property
    def current_limit_a(self) -> float | None:
        """Armature current limit this effect imposes (A), or None."""
        return None

    # ----------------------------------------------- identification hooks
    #: Whether the identification library fits this effect as a candidate.
    identifiable: ClassVar[bool] = False
    #: Regression amplitudes, ``(column name, field)``: friction levels (V) that enter
    #: the model linearly, each with the column :meth:`columns` returns.
    amplitudes: ClassVar[tuple[tuple[str, str], ...]] = ()
    #: Amplitude columns that must each be a measurable level for a fit to be this
    #: effect (at least the identification's ``min_level_v``; below it a level sits at
    #: the bottom of its range, 0 V): empty, any one of :attr:`amplitudes` suffices.
    essential: ClassVar[tuple[str, ...]] = ()
    #: Effects of one family are nested in its simplest member (a constant friction
    #: level is Stribeck friction without the bump, asymmetric friction with equal
    #: sides): pairs within a family say nothing new, and a bigger member must beat
    #: the simplest one clearly.
    family: ClassVar[str | None] = None
    #: Friction that differs by direction: on a self-locking screw it is confounded
    #: with the weight term, which the identification then pins at the known mass.
    direction_dependent: ClassVar[bool] = False
    #: Acts on the terminal voltage (the regression takes the simulator's own), so it
    #: needs the paper's voltage-driven model.
    acts_on_terminal_voltage: ClassVar[bool] = False
    #: Shows mostly in when the carriage starts (a breakaway level): the regression,
    #: which sees the moving carriage, cannot place it, so its parameters are polished
    #: on the simulator's own travel (output error), from the best of the starts in
    #: :meth:`polish_grid`.
    polish_on_motion: ClassVar[bool] = False

    @classmethod
    def polish_grid(cls) -> dict[str, tuple[float, ...]]:
        """Starting values of the output-error polish, by amplitude column (V) or
        nonlinear field; the others start where the regression left them."""
        return {}

    @classmethod
    def profile_grid(cls) -> dict[str, tuple[float, ...]]:
        """Values of nonlinear parameters at which the whole fit is redone with the
        parameter held (regression, then its refinement on that model's own motion),
        before the polish: for a parameter the regression cannot place because it
        changes the motion it is judged on (a current limit slows the carriage the
        nominal's motion does not). Empty: the regression's grid places it."""
        return {}

    @classmethod
    def nested_levels(cls, level_v: float) -> dict[str, float]:
        """A member of a friction family: the amplitudes (by column) that make it a
        constant level ``level_v`` in both directions, the family's simplest member (a
        start for its fit that is never worse than that member)."""
        raise NotImplementedError(f"{cls.__name__} is not a member of a friction family")

    @classmethod
    def search_ranges(
        cls, positions_m: tuple[float, float], dt: float
    ) -> dict[str, tuple[float, float]]:
        """The search range of each nonlinear parameter (a fit at an end of one is not
        a measurement); ``positions_m`` is where the record's carriage was."""
        return {}

    @classmethod
    def grid(cls, positions_m: tuple[float, float], dt: float) -> dict[str, list[float]]:
        """The starting grid of each nonlinear parameter (within its search range)."""
        return {}

    @classmethod
    def columns(
        cls, theta: dict[str, float], moving: np.ndarray, speed: np.ndarray, x: np.ndarray
    ) -> list[np.ndarray]:
        """One regression column per amplitude, per integration piece: the motion
        switch ``moving`` (direction times the fraction of the piece spent moving) times
        the friction's shape at ``speed`` and ``x``, with ``theta`` the nonlinear
        parameters. The fitted amplitude is minus the level over K1."""
        return []

    @classmethod
    def nonlinear_fields(cls) -> list[str]:
        """The fields searched on a grid or in a range (not fitted linearly)."""
        return list(_nonlinear_fields(cls))

    @classmethod
    def hint(cls, params: dict[str, float], axis: AxisParams) -> str:
        """A one-line warning when this effect, found with ``params`` on ``axis``, is
        more likely a sign of something else (a wrong axis, a unit); "" otherwise."""
        return ""

    @classmethod
    def absent_note(cls, levels_v: dict[str, float], min_level_v: float) -> str:
        """Why a fit with these friction ``levels_v`` (V, by amplitude column) is not
        this effect, in words, when a level is under ``min_level_v``."""
        low = ", ".join(f"{c} {v + 0.0:.3g} V" for c, v in levels_v.items() if v < min_level_v)
        return f"a friction level under {min_level_v:g} V ({cls.name}: {low})"

    @classmethod
    def unsupported(cls, theta: dict[str, float], excitation: Any) -> str:
        """Why the record cannot support this fitted value of the effect's parameters
        (``theta``; "" when it can): an effect whose fit acts only where the record
        never goes is a stand-in for some other misfit, not a measurement."""
        return ""

    @classmethod
    def cannot_decide(cls, excitation: Any, settings: Any) -> str:
        """Why a record cannot decide this effect ("" when it can). ``excitation`` has
        ``reversals``, ``starts``, ``span_m`` and ``peak_current_a``; ``settings`` the
        matching ``min_*`` thresholds (:mod:`telesurg_ident.select`)."""
        # Friction that differs by direction needs both directions, several times; a
        # level that does not, both directions once (one way only, it trades with the
        # weight term and the deadzone).
        needs = settings.min_reversals if cls.direction_dependent else settings.min_reversals_level
        if cls.family is not None and excitation.reversals < needs:
            return f"too few reversals of the motion ({excitation.reversals}; needs {needs})"
        return ""

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        """An instance with parameters drawn from the test library's ranges (the hidden-
        effect generator's sampler); ``center_range_m`` is where the record's motion
        lies, for effects that sit at a place on the travel."""
        return cls()

    @property
    def params(self) -> dict[str, float]:
        """The effect's parameters, by field name."""
        return {k: float(v) for k, v in asdict(self).items()}

    def _check_range(self, field_name: str, lo: float, hi: float) -> None:
        value = getattr(self, field_name)
        if not isinstance(value, (int, float)) or not lo <= value <= hi:
            raise ValueError(
                f"{type(self).__name__}.{field_name} must be in [{lo}, {hi}], got {value!r}"
            )


@functools.cache
def _nonlinear_fields(cls: type[Effect]) -> tuple[str, ...]:
    """:meth:`Effect.nonlinear_fields`, worked out once per class (the identification
    asks tens of thousands of times a fit; the answer is the declared ranges' and
    grids' names, whatever the record)."""
    probe = ((0.0, 0.0), 1e-3)
    return tuple(dict.fromkeys([*cls.search_ranges(*probe), *cls.grid(*probe)]))


@dataclass(frozen=True)
class CoulombFriction(Effect):
    """Kinetic (Coulomb) friction of constant magnitude opposing the velocity.

    Parameters
    ----------
    level_v : float
        Friction as armature-voltage equivalent (V); the test library draws 0.5-3 V.
    """

    name: ClassVar[str] = "coulomb_friction"
    needs_substeps: ClassVar[bool] = True
    identifiable: ClassVar[bool] = True
    amplitudes: ClassVar[tuple[tuple[str, str], ...]] = (("level", "level_v"),)
    family: ClassVar[str | None] = "level"
    #: Polished like the family's bigger members, so that nested fits compete on equal
    #: terms (a polished Stribeck fit beat an unpolished Coulomb one on Coulomb data).
    polish_on_motion: ClassVar[bool] = True
    level_v: float = 1.0

    @classmethod
    def columns(
        cls, theta: dict[str, float], moving: np.ndarray, speed: np.ndarray, x: np.ndarray
    ) -> list[np.ndarray]:
        return [moving]

    def __post_init__(self) -> None:
        self._check_range("level_v", 0.0, 13.8)

    @classmethod
    def nested_levels(cls, level_v: float) -> dict[str, float]:
        return {"level": level_v}

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        return cls(level_v=float(rng.uniform(0.5, 3.0)))

    def kernel_terms(self) -> dict[str, float]:
        return {"level_positive_v": self.level_v, "level_negative_v": self.level_v}


@dataclass(frozen=True)
class StribeckFriction(Effect):
    """Friction falling from a breakaway level to a lower running level with speed.

    ``f(v) = running_v + breakaway_excess_v * exp(-(|v| / stribeck_velocity_m_s)^2)``
    (the classic Stribeck curve; Armstrong-Helouvry et al., Automatica 30(7), 1994).

    Parameters
    ----------
    running_v : float
        Running (Coulomb) level, V equivalent.
    breakaway_excess_v : float
        Breakaway minus running level, V (the test library draws 1-3 V).
    stribeck_velocity_m_s : float
        Stribeck velocity (the test library draws 5-20 mm/s).
    """

    name: ClassVar[str] = "stribeck_friction"
    needs_substeps: ClassVar[bool] = True
    identifiable: ClassVar[bool] = True
    amplitudes: ClassVar[tuple[tuple[str, str], ...]] = (
        ("running", "running_v"),
        ("breakaway_excess", "breakaway_excess_v"),
    )
    family: ClassVar[str | None] = "level"
    #: A breakaway under ``min_level_v`` is no Stribeck curve: it is Coulomb friction
    #: (its own candidate) with the curve's other parameters free to bend the fit (a
    #: false 0.13 V "Stribeck" with no breakaway at all, benchmark seed 2095).
    essential: ClassVar[tuple[str, ...]] = ("breakaway_excess",)
    polish_on_motion: ClassVar[bool] = True
    #: The Stribeck velocity's search range (m/s), and its grid's size (log-spaced).
    VELOCITY_RANGE_M_S: ClassVar[tuple[float, float]] = (2e-3, 0.2)
    VELOCITY_GRID: ClassVar[int] = 14
    running_v: float = 0.5
    breakaway_excess_v: float = 2.0
    stribeck_velocity_m_s: float = 0.01

    def __post_init__(self) -> None:
        self._check_range("running_v", 0.0, 13.8)
        self._check_range("breakaway_excess_v", 0.0, 13.8)
        self._check_range("stribeck_velocity_m_s", 1e-5, 1.0)

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        return cls(
            running_v=float(rng.uniform(0.3, 1.0)),
            breakaway_excess_v=float(rng.uniform(1.0, 3.0)),
            stribeck_velocity_m_s=float(rng.uniform(5e-3, 20e-3)),
        )

    def kernel_terms(self) -> dict[str, float]:
        return {
            "level_positive_v": self.running_v,
            "level_negative_v": self.running_v,
            "stribeck_excess_v": self.breakaway_excess_v,
            "stribeck_velocity_m_s": self.stribeck_velocity_m_s,
        }

    @classmethod
    def nested_levels(cls, level_v: float) -> dict[str, float]:
        return {"running": level_v, "breakaway_excess": 0.0}

    @classmethod
    def polish_grid(cls) -> dict[str, tuple[float, ...]]:
        # The breakaway is what the regression cannot see: 0.5-4 V above the running
        # level, over a decade of Stribeck velocities, a factor of about 1.6 apart (at
        # 4, 10 and 25 mm/s benchmark seed 2001's 8.3 mm/s curve was polished from the
        # 4 mm/s start, stayed there, and was named Coulomb friction).
        return {
            "breakaway_excess": (0.5, 1.0, 2.0, 3.0, 4.0),
            "stribeck_velocity_m_s": (0.004, 0.0065, 0.01, 0.016, 0.025),
        }

    @classmethod
    def search_ranges(
        cls, positions_m: tuple[float, float], dt: float
    ) -> dict[str, tuple[float, float]]:
        return {"stribeck_velocity_m_s": cls.VELOCITY_RANGE_M_S}

    @classmethod
    def grid(cls, positions_m: tuple[float, float], dt: float) -> dict[str, list[float]]:
        vs = np.geomspace(*cls.VELOCITY_RANGE_M_S, cls.VELOCITY_GRID)
        return {"stribeck_velocity_m_s": vs.tolist()}

    @classmethod
    def columns(
        cls, theta: dict[str, float], moving: np.ndarray, speed: np.ndarray, x: np.ndarray
    ) -> list[np.ndarray]:
        r = speed / theta["stribeck_velocity_m_s"]
        return [moving, moving * np.exp(-r * r)]

    @classmethod
    def cannot_decide(cls, excitation: Any, settings: Any) -> str:
        if excitation.starts < settings.min_starts:
            return f"too few starts from rest ({excitation.starts}; needs {settings.min_starts})"
        return super().cannot_decide(excitation, settings)


@dataclass(frozen=True)
class AsymmetricFriction(Effect):
    """Coulomb friction that differs by direction of motion.

    Parameters
    ----------
    positive_v, negative_v : float
        Friction (V equivalent) moving in +x and in -x; the test library draws a
        ratio >= 1.4 between them.
    """

    name: ClassVar[str] = "asymmetric_friction"
    needs_substeps: ClassVar[bool] = True
    identifiable: ClassVar[bool] = True
    amplitudes: ClassVar[tuple[tuple[str, str], ...]] = (
        ("positive", "positive_v"),
        ("negative", "negative_v"),
    )
    #: Both sides: friction one way only is not a friction that differs by direction
    #: but an offset of the drive, which the weight's term (on z) or the deadzone
    #: stands in for (:meth:`hint`).
    essential: ClassVar[tuple[str, ...]] = ("positive", "negative")
    family: ClassVar[str | None] = "level"
    direction_dependent: ClassVar[bool] = True
    polish_on_motion: ClassVar[bool] = True
    positive_v: float = 1.5
    negative_v: float = 0.5

    def __post_init__(self) -> None:
        self._check_range("positive_v", 0.0, 13.8)
        self._check_range("negative_v", 0.0, 13.8)

    @classmethod
    def nested_levels(cls, level_v: float) -> dict[str, float]:
        return {"positive": level_v, "negative": level_v}

    @classmethod
    def hint(cls, params: dict[str, float], axis: AxisParams) -> str:
        # On a horizontal axis a friction one way only is what a carriage's weight looks
        # like: a z record diagnosed as x gave 0.20 V up and 0 down.
        lo, hi = sorted((params["positive_v"], params["negative_v"]))
        if axis.gravity_v == 0.0 and lo < 0.1 * hi:
            return (
                f"asymmetric friction of {hi:.3g} V one way and {lo:.2g} V the other on a "
                "horizontal axis is what the weight of a vertical one looks like: is this "
                "record from the z axis (--axis z)?"
            )
        return ""

    @classmethod
    def absent_note(cls, levels_v: dict[str, float], min_level_v: float) -> str:
        (lo_c, lo), (hi_c, hi) = sorted(levels_v.items(), key=lambda kv: kv[1])
        if lo >= min_level_v:
            return ""
        if hi < min_level_v:
            return super().absent_note(levels_v, min_level_v)
        # A new user's record (asymmetric 0.5 / 1.5 V) came out 0.09 / 1.15 V: the
        # deadzone's threshold, which is fitted, took the level both sides share.
        return (
            f"friction one way only ({hi_c} {hi:.3g} V, {lo_c} {lo + 0.0:.3g} V, under "
            f"{min_level_v:g} V): the same as an offset of the drive (or, on z, of the "
            "weight), so not reported as friction; a threshold fitted higher than the "
            "deadzone's can hold a level both directions share"
        )

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        low = float(rng.uniform(0.5, 1.5))
        high = low * float(rng.uniform(1.4, 3.0))
        if rng.random() < 0.5:
            return cls(positive_v=high, negative_v=low)
        return cls(positive_v=low, negative_v=high)

    def kernel_terms(self) -> dict[str, float]:
        return {"level_positive_v": self.positive_v, "level_negative_v": self.negative_v}

    @classmethod
    def columns(
        cls, theta: dict[str, float], moving: np.ndarray, speed: np.ndarray, x: np.ndarray
    ) -> list[np.ndarray]:
        return [np.maximum(moving, 0.0), np.minimum(moving, 0.0)]


@dataclass(frozen=True)
class PositionDependentFriction(Effect):
    """A tight spot: extra friction over a band of the travel.

    Parameters
    ----------
    extra_v : float
        Extra friction inside the band, V equivalent (test library: 1.5-4 V).
    center_m : float
        Centre of the band.
    width_m : float
        Width of the band (test library: 10-40 mm).
    """

    name: ClassVar[str] = "position_dependent_friction"
    needs_substeps: ClassVar[bool] = True
    identifiable: ClassVar[bool] = True
    amplitudes: ClassVar[tuple[tuple[str, str], ...]] = (("extra", "extra_v"),)
    family: ClassVar[str | None] = "band"
    #: The band's grid: centres every 2.5 mm over the travel the record covers (its
    #: 1st to 99th percentile, the search range), and these widths (m).
    CENTER_STEP_M: ClassVar[float] = 2.5e-3
    WIDTHS_M: ClassVar[tuple[float, ...]] = (0.01, 0.015, 0.02, 0.03, 0.04)
    extra_v: float = 2.0
    center_m: float = 0.0
    width_m: float = 0.02

    def __post_init__(self) -> None:
        self._check_range("extra_v", 0.0, 13.8)
        self._check_range("center_m", -1.0, 1.0)
        self._check_range("width_m", 1e-4, 1.0)

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        return cls(
            extra_v=float(rng.uniform(1.5, 4.0)),
            center_m=float(rng.uniform(*center_range_m)),
            width_m=float(rng.uniform(0.010, 0.040)),
        )

    def kernel_terms(self) -> dict[str, float]:
        return {
            "band_extra_v": self.extra_v,
            "band_center_m": self.center_m,
            "band_width_m": self.width_m,
        }

    @classmethod
    def search_ranges(
        cls, positions_m: tuple[float, float], dt: float
    ) -> dict[str, tuple[float, float]]:
        return {"center_m": positions_m}

    @classmethod
    def grid(cls, positions_m: tuple[float, float], dt: float) -> dict[str, list[float]]:
        return {
            "center_m": np.arange(positions_m[0], positions_m[1], cls.CENTER_STEP_M).tolist(),
            "width_m": list(cls.WIDTHS_M),
        }

    @classmethod
    def columns(
        cls, theta: dict[str, float], moving: np.ndarray, speed: np.ndarray, x: np.ndarray
    ) -> list[np.ndarray]:
        return [moving * (np.abs(x - theta["center_m"]) <= 0.5 * theta["width_m"])]

    @classmethod
    def cannot_decide(cls, excitation: Any, settings: Any) -> str:
        if excitation.span_m < settings.min_span_m:
            return (
                f"the carriage covers only {excitation.span_m * 1e3:.1f} mm (needs "
                f"{settings.min_span_m * 1e3:.0f} mm)"
            )
        # A band shows where the carriage passes it, in either direction: no reversal
        # needed.
        return ""


@dataclass(frozen=True)
class CurrentLimit(Effect):
    """The motor driver limits the armature current to ``limit_a``.

    While ``|V_m - (K_b/K) v| > R_a limit_a`` the driver holds the current at
    ``±limit_a``: the terminal voltage follows the back-EMF, ``V = (K_b/K) v ± R_a
    limit_a``, and the state equation becomes ``K2 xdd + (K1 - K_b/K) xd = ±R_a limit_a
    - K3 g`` (integrated exactly over each substep in which the limit holds).

    Parameters
    ----------
    limit_a : float
        Current limit (A); the test library draws 4-12 A. (The unlimited motor
        draws up to 13.8 V / 0.205 ohm = 67 A at stall.)
    """

    name: ClassVar[str] = "current_limit"
    needs_substeps: ClassVar[bool] = True
    identifiable: ClassVar[bool] = True
    acts_on_terminal_voltage: ClassVar[bool] = True
    #: The regression sees the limit only on its 0.5 A grid, and only through the
    #: armature voltage of the model's own motion: the limit is polished on the
    #: simulated travel.
    polish_on_motion: ClassVar[bool] = True
    #: The limit's grid (A), whose ends are its search range.
    GRID_A: ClassVar[tuple[float, ...]] = tuple(np.arange(2.0, 16.01, 0.5).tolist())
    limit_a: float = 8.0

    def __post_init__(self) -> None:
        self._check_range("limit_a", 1e-3, 1e3)

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        return cls(limit_a=float(rng.uniform(4.0, 12.0)))

    @property
    def current_limit_a(self) -> float | None:
        return float(self.limit_a)

    @classmethod
    def search_ranges(
        cls, positions_m: tuple[float, float], dt: float
    ) -> dict[str, tuple[float, float]]:
        return {"limit_a": (cls.GRID_A[0], cls.GRID_A[-1])}

    @classmethod
    def grid(cls, positions_m: tuple[float, float], dt: float) -> dict[str, list[float]]:
        return {"limit_a": list(cls.GRID_A)}

    @classmethod
    def profile_grid(cls) -> dict[str, tuple[float, ...]]:
        # The regression judges the limit on the nominal's motion, which accelerates
        # faster than a limited motor: a limit of 9 A came out at the grid's 16 A with
        # K1 and the weight bent to fit (seed 2037). Across the test library's 4-12 A.
        return {"limit_a": (3.0, 4.5, 6.0, 8.0, 10.5, 13.5)}

    @classmethod
    def unsupported(cls, theta: dict[str, float], excitation: Any) -> str:
        # A limit at or above the largest current the record shows clips nothing the
        # record has: a false limit of 15.2 A on a record peaking at 15.1 A stood in
        # for a lag the nominal's regression had short (benchmark seed 2116).
        limit = theta.get("limit_a")
        if limit is not None and limit >= excitation.peak_current_a:
            return (
                f"its limit {limit:.1f} A is over the record's peak current "
                f"({excitation.peak_current_a:.1f} A)"
            )
        return ""

    @classmethod
    def cannot_decide(cls, excitation: Any, settings: Any) -> str:
        if excitation.peak_current_a < cls.GRID_A[0]:
            return (
                f"the current never reaches the searched limits (peak "
                f"{excitation.peak_current_a:.1f} A)"
            )
        return ""


@dataclass(frozen=True)
class TransportDelay(Effect):
    """A dead time on the input: the armature sees the command ``delay_s`` late.

    Parameters
    ----------
    delay_s : float
        Dead time (s); the test library draws 10-60 ms.
    """

    name: ClassVar[str] = "transport_delay"
    identifiable: ClassVar[bool] = True
    #: Search range (s): from 5 ms (shorter dead times are indistinguishable from the
    #: lag of a coarse encoder's counts: 0.3125 mm at 0.1 m/s is one count per 3 ms)
    #: to 80 ms, on a grid of the sample period (at least 1 ms).
    RANGE_S: ClassVar[tuple[float, float]] = (0.005, 0.08)
    delay_s: float = 0.02

    def __post_init__(self) -> None:
        self._check_range("delay_s", 0.0, 10.0)

    @classmethod
    def sample(cls, rng: np.random.Generator, center_range_m: tuple[float, float]) -> Effect:
        return cls(delay_s=float(rng.uniform(0.010, 0.060)))

    @property
    def input_delay_s(self) -> float:
        return float(self.delay_s)

    @classmethod
    def search_ranges(
        cls, positions_m: tuple[float, float], dt: float
    ) -> dict[str, tuple[float, float]]:
        return {"delay_s": cls.RANGE_S}

    @classmethod
    def grid(cls, positions_m: tuple[float, float], dt: float) -> dict[str, list[float]]:
        lo, hi = cls.RANGE_S
        return {"delay_s": np.arange(lo, hi + 1e-4, max(dt, 1e-3)).tolist()}


@dataclass(frozen=True)
class EncoderDirectionError(Effect):
    """The paper's single-channel encoder: it counts every sector edge in the
    direction of the commanded voltage, so counts go the wrong way while the carriage
    coasts against the command ([1]: the cause of the accumulated drift)."""

    name: ClassVar[str] = "encoder_direction_error"
    single_channel_encoder: ClassVar[bool] = True


@dataclass(frozen=True)
class CoastingDriver(Effect):
    """The driver leaves the motor open-circuited while the command is inside the
    deadzone (PWM off), instead of driving it at 0 V.

    No current flows, so there is no back-EMF braking: the carriage coasts on its
    mechanical damping and the weight, ``K2 xdd + (K1 - K_b/K) xd + K3 g = 0`` in the
    screw's mode (time constant about 0.26 s on z instead of 3.5 ms; 27.6 mm up from
    the top speed). A candidate cause of the paper's accumulated drift: the single-
    channel encoder counts a long coast the wrong way. (Going down on z it settles at
    ``m g / D``, where the thread carries no force and cannot lock: it runs to the stop.)
    """

    name: ClassVar[str] = "coasting_driver"
    open_circuit_when_off: ClassVar[bool] = True
    driver_mode: ClassVar[int] = 1


@dataclass(frozen=True)
class FastDecayDriver(Effect):
    """A sign-magnitude H-bridge in fast-decay mode ([1]'s "logic and PWM channels").

    In the PWM's off phase the current dies through the freewheel diodes, so the
    current flows only in the commanded direction. While it does, the averaged model is
    [1]'s (terminals at ``V_m``); wherever the back-EMF exceeds the terminal voltage
    (a reversal, a drop of the command inside the deadzone while moving) the current
    would reverse, and instead the motor floats: no back-EMF braking, the carriage
    coasts on its mechanical damping and the weight until the speed falls back under
    ``V_m / (K_b / K)``. An exact 0 V (the paper's power-save rule: PWM off) floats it
    too. The paper's default, the brake (slow-decay) bridge, shorts the motor instead:
    the plant without this effect. A competing candidate cause of the drift, beside
    :class:`CoastingDriver` (open whenever the command is inside the deadzone).
    """

    name: ClassVar[str] = "fast_decay_driver"
    driver_mode: ClassVar[int] = 2


@dataclass(frozen=True)
class EncoderChatter(Effect):
    """Encoder-edge chatter from vibration, counted in the direction of the command.

    [1] reports "mechanical vibrations and resonance" (the screw spins at up to
    17000 rpm) and PWM "logic" channels that keep switching inside the deadzone. A
    vibrating carriage that sits on a sector edge makes the edge bounce: the light
    path closes and opens again. A quadrature encoder counts such a bounce +1 then
    -1 (nothing); the paper's single-channel encoder counts both edges in the
    direction of the command, so the reading moves by two counts while the carriage
    does not move (with ``encoder="quadrature"`` the effect is therefore a no-op).
    Bounces arrive as a Poisson process of rate ``rate_hz`` while the
    PWM is on (command not 0 V) and the carriage is stationary (speed below
    ``still_speed_m_s`` at the period's end); the count is drawn from the episode's
    own ``encoder_chatter`` stream, so a seed replays it exactly. A competing
    explanation of the paper's accumulated drift (Table 2) to
    :class:`CoastingDriver`.

    Encoder-side only (the carriage's motion is unchanged): implemented in
    :class:`telesurg_env.simulator.AxisSimulator` for one axis; the batched
    simulators and :meth:`~telesurg_env.simulator.AxisSimulator.replay` refuse it.

    Parameters
    ----------
    rate_hz : float
        Bounces per second while the carriage rests with the PWM on (0-1000).
    still_speed_m_s : float
        Speed below which the carriage counts as stationary (default 1 mm/s, the
        deadzone-time threshold of :func:`telesurg.metrics.deadzone_time`).
    """

    name: ClassVar[str] = "encoder_chatter"
    rate_hz: float = 5.0
    still_speed_m_s: float = 1e-3

    def __post_init__(self) -> None:
        self._check_range("rate_hz", 0.0, 1000.0)
        self._check_range("still_speed_m_s", 0.0, 1.0)

    @property
    def chatter_rate_hz(self) -> float:
        return float(self.rate_hz)


#: The effect library, by the names tools read.
EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (
        CoulombFriction,
        StribeckFriction,
        AsymmetricFriction,
        TransportDelay,
        PositionDependentFriction,
        CurrentLimit,
        EncoderDirectionError,
    )
}


#: The effects the identification fits as candidates (the rest it decides otherwise,
#: like the encoder's direction error, or not at all).
CANDIDATES: tuple[str, ...] = tuple(n for n, c in EFFECTS.items() if c.identifiable)


#: Further effects, outside the identification library (extensions of the model).
EXTRA_EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls for cls in (CoastingDriver, FastDecayDriver, EncoderChatter)
}


def make_effect(spec: Effect | str | dict[str, Any]) -> Effect:
    """An effect from an instance, a name, or ``{"name": ..., **params}``."""
    if isinstance(spec, Effect):
        return spec
    if isinstance(spec, str):
        spec = {"name": spec}
    if not isinstance(spec, dict) or "name" not in spec:
        raise TypeError(
            f"effects entries must be Effect objects, names or dicts with 'name', got {spec!r}"
        )
    params = dict(spec)
    name = params.pop("name")
    known = {**EFFECTS, **EXTRA_EFFECTS}
    if name not in known:
        raise ValueError(f"unknown effect {name!r}; known effects: {sorted(known)}")
    try:
        return known[name](**params)
    except TypeError as err:
        raise TypeError(f"bad parameters for effect {name!r}: {err}") from None
