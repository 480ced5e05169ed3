"""Physical parameters of the telesurgery arm, in one place.

Every constant of the simulator lives in a frozen dataclass whose field names carry
their units. Derived quantities (the paper's ``alpha``, ``gamma``, ``J_l``, ``K1``,
``K2``, ``K3``...) are properties computed from those constants, never pasted numbers,
with the paper's equation cited beside each.

References
----------
.. [1] S. Dinger, J. Dickens, A. Pantanowitz, "Robotic Arm for Remote Surgery",
   Journal of Medical Engineering, 2012. Section "System Modeling" (equations for
   ``tau_mech``, ``alpha``, ``gamma``, ``J_l``, ``K1``, ``K2``, ``K3``), Section
   "Controller design", Table 1 and Table 2. Cited below as [1].

Choices where [1] is silent or inconsistent (each is a field default; pass another
value to change it):

* **z pitch.** The text says 1.5 mm for x and z and 1.25 mm for y, but the model
  section computes ``alpha``, ``gamma`` and ``K`` with ``l = 1.25 mm`` for the z axis,
  and Table 1's encoder resolutions (0.375 / 0.313 / 0.313 mm = pitch / 4) imply
  1.5 mm for x and 1.25 mm for y and z. We follow the model and Table 1.
* **x and y carriage masses.** [1] gives only the z mass (1.3 kg). We assume the
  x stage carries the y and z stages (3.0 kg) and the y stage carries z (2.0 kg).
  The mass term is < 10 % of ``K2`` (the screw inertia dominates), so the choice
  barely moves the dynamics.
* **y motor.** [1] says y uses a different, faster motor with a fan and gives no
  constants. We keep ``R_a`` = 0.205 ohm and solve the torque constant
  ``K_a = K_b`` from [1]'s own identification condition: D = 575.6 N.s/m and the
  measured top speed 0.262 m/s at 13.8 V (``K_a`` = 9.37e-3 N.m/A, a higher-speed
  motor, as [1] says). See :func:`torque_constant_for_top_speed`.
* **Screw lengths** of x and y: [1] gives 0.54 m (z); we use it for all axes.
* **Travel.** ±0.2 m around the centre of each 0.54 m screw (the paper's drift
  waveforms have a 0.1 m amplitude), with the calibration (home) switch 10 mm
  inside the negative end stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = [
    "AXIS_NAMES",
    "PAPER_PI",
    "ArmParams",
    "AxisParams",
    "IRCameraParams",
    "PaperPIGains",
    "StepperParams",
    "paper_axis",
    "torque_constant_for_top_speed",
]

#: The arm's translational axes, in the order used by every array in the package.
AXIS_NAMES: tuple[str, ...] = ("x", "y", "z")


@dataclass(frozen=True)
class AxisParams:
    """Constants of one lead-screw axis (DC motor + screw + carriage), SI units.

    Parameters
    ----------
    name : str
        Axis name, ``"x"``, ``"y"`` or ``"z"`` (free text for identified models).
    armature_resistance_ohm : float
        ``R_a``, 0.205 ohm from the motor data sheet [1].
    torque_constant_n_m_a : float
        ``K_a``, 10.25e-3 N.m/A [1]; the back-EMF constant ``K_b`` equals it [1].
    pitch_m : float
        Screw lead ``l`` (m/rev): 1.25 mm (z, y), 1.5 mm (x); see module notes.
    screw_radius_m : float
        ``r``, 4 mm (standard 8 mm screw) [1].
    screw_length_m : float
        ``L``, 0.54 m [1].
    steel_density_kg_m3 : float
        ``rho_steel``, 7850 kg/m^3 [1].
    thread_friction_coefficient : float
        ``mu``, 0.06 (lubricated metals) [1].
    carriage_mass_kg : float
        ``m``, 1.3 kg on z [1]; x, y assumed (module notes).
    viscous_friction_n_s_m : float
        ``D``, 81 / 80 / 575.6 N.s/m for z / x / y [1].
    gravity_m_s2 : float
        9.8 m/s^2 on the vertical z axis [1], 0 on x and y.
    deadzone_v : float
        Static-friction deadzone on the armature voltage: 5 / 3 / 3.4 V (z / x / y) [1].
    supply_v : float
        Saturation of the PWM-averaged armature voltage, 13.8 V [1].
    travel_min_m, travel_max_m : float
        Mechanical end stops (carriage position, m; 0 is the centre of travel).
    home_switch_m : float
        Position of the calibration (home) switch.
    encoder_sectors_per_rev : int
        Opaque sectors of the low-cost optical encoder, 4 [1] (resolution = pitch/4).
    """

    name: str = "z"
    armature_resistance_ohm: float = 0.205
    torque_constant_n_m_a: float = 10.25e-3
    pitch_m: float = 1.25e-3
    screw_radius_m: float = 4e-3
    screw_length_m: float = 0.54
    steel_density_kg_m3: float = 7850.0
    thread_friction_coefficient: float = 0.06
    carriage_mass_kg: float = 1.3
    viscous_friction_n_s_m: float = 81.0
    gravity_m_s2: float = 9.8
    deadzone_v: float = 5.0
    supply_v: float = 13.8
    travel_min_m: float = -0.2
    travel_max_m: float = 0.2
    home_switch_m: float = -0.19
    encoder_sectors_per_rev: int = 4

    def __post_init__(self) -> None:
        positive = (
            "armature_resistance_ohm",
            "torque_constant_n_m_a",
            "pitch_m",
            "screw_radius_m",
            "screw_length_m",
            "steel_density_kg_m3",
            "carriage_mass_kg",
            "supply_v",
        )
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "name":
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"AxisParams.{f.name} must be a finite number, got {value!r}")
            if f.name in positive and value <= 0:
                raise ValueError(f"AxisParams.{f.name} must be > 0, got {value!r}")
        for name in ("thread_friction_coefficient", "viscous_friction_n_s_m", "gravity_m_s2"):
            if getattr(self, name) < 0:
                raise ValueError(f"AxisParams.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 <= self.deadzone_v < self.supply_v:
            raise ValueError(
                f"AxisParams.deadzone_v must be in [0, supply_v={self.supply_v}), "
                f"got {self.deadzone_v!r}"
            )
        if not self.travel_min_m < self.home_switch_m < self.travel_max_m:
            raise ValueError(
                "AxisParams needs travel_min_m < home_switch_m < travel_max_m, got "
                f"{self.travel_min_m}, {self.home_switch_m}, {self.travel_max_m}"
            )
        if int(self.encoder_sectors_per_rev) != self.encoder_sectors_per_rev or (
            self.encoder_sectors_per_rev < 1
        ):
            raise ValueError("AxisParams.encoder_sectors_per_rev must be an integer >= 1")

    # --- the paper's intermediate quantities ([1], System Modeling) ---------------
    @property
    def lead_angle_rad(self) -> float:
        """``alpha = arctan(l / (2 pi r))`` [1]; 2.847 deg for l = 1.25 mm, r = 4 mm."""
        return math.atan(self.pitch_m / (2 * math.pi * self.screw_radius_m))

    @property
    def gamma_m(self) -> float:
        """``gamma = r (sin a + mu cos a) / (cos a - mu sin a)`` [1], so that
        ``tau_mech = gamma F_w``; 0.4403e-3 m for z."""
        a, mu = self.lead_angle_rad, self.thread_friction_coefficient
        return (
            self.screw_radius_m
            * (math.sin(a) + mu * math.cos(a))
            / (math.cos(a) - mu * math.sin(a))
        )

    @property
    def gamma_back_m(self) -> float:
        """``gamma_b = r (sin a - mu cos a) / (cos a + mu sin a)``: the same relation
        ``tau_mech = gamma_b F_w`` while the load back-drives the screw (``F_w v < 0``:
        braking, lowering). The friction torque then opposes the load's, so for a
        self-locking screw ``gamma_b < 0``: even lowering the weight takes motor torque
        in the direction of motion. The power-screw relations of Shigley's *Mechanical
        Engineering Design* (10th ed., section 8-2: raising and lowering torque), with
        [1]'s lead angle and ``mu``; -4.09e-5 m for z, against ``gamma = 4.403e-4 m``."""
        a, mu = self.lead_angle_rad, self.thread_friction_coefficient
        return (
            self.screw_radius_m
            * (math.sin(a) - mu * math.cos(a))
            / (math.cos(a) + mu * math.sin(a))
        )

    @property
    def self_locking(self) -> bool:
        """True when the load cannot back-drive the screw: ``alpha < arctan(mu)``."""
        return self.lead_angle_rad < math.atan(self.thread_friction_coefficient)

    @property
    def pitch_constant_m_rad(self) -> float:
        """``K = l / (2 pi)`` [1]: carriage travel per radian of screw; 0.1989e-3 m/rad."""
        return self.pitch_m / (2 * math.pi)

    @property
    def back_emf_v_s_rad(self) -> float:
        """``K_b = K_a`` (windage and motor friction neglected) [1]."""
        return self.torque_constant_n_m_a

    @property
    def screw_mass_kg(self) -> float:
        """``M = pi r^2 L rho_steel`` [1]; 0.213 kg."""
        return math.pi * self.screw_radius_m**2 * self.screw_length_m * self.steel_density_kg_m3

    @property
    def screw_inertia_kg_m2(self) -> float:
        """``J_l = M r^2 / 2`` [1]; 1.71e-6 kg.m^2."""
        return 0.5 * self.screw_mass_kg * self.screw_radius_m**2

    @property
    def k1_v_s_m(self) -> float:
        """``K1 = D R_a gamma / K_a + K_b / K`` [1] (velocity coefficient)."""
        return (
            self.viscous_friction_n_s_m
            * self.armature_resistance_ohm
            * self.gamma_m
            / self.torque_constant_n_m_a
            + self.back_emf_v_s_rad / self.pitch_constant_m_rad
        )

    @property
    def k2_v_s2_m(self) -> float:
        """``K2 = R_a J_l / (K_a K) + R_a m gamma / K_a`` [1] (acceleration coefficient)."""
        ra, ka = self.armature_resistance_ohm, self.torque_constant_n_m_a
        return (
            ra * self.screw_inertia_kg_m2 / (ka * self.pitch_constant_m_rad)
            + ra * self.carriage_mass_kg * self.gamma_m / ka
        )

    @property
    def k3_v_s2_m(self) -> float:
        """``K3 = R_a gamma m / K_a`` [1] (multiplies g in the state equation)."""
        return (
            self.armature_resistance_ohm
            * self.gamma_m
            * self.carriage_mass_kg
            / self.torque_constant_n_m_a
        )

    @property
    def gravity_v(self) -> float:
        """``K3 g``: armature voltage that holds the carriage's weight (V)."""
        return self.k3_v_s2_m * self.gravity_m_s2

    @property
    def k1_back_v_s_m(self) -> float:
        """``K1`` with ``gamma_b`` for ``gamma``: the velocity coefficient while the load
        back-drives the screw (see :attr:`gamma_back_m`)."""
        return (
            self.viscous_friction_n_s_m
            * self.armature_resistance_ohm
            * self.gamma_back_m
            / self.torque_constant_n_m_a
            + self.back_emf_v_s_rad / self.pitch_constant_m_rad
        )

    @property
    def k2_back_v_s2_m(self) -> float:
        """``K2`` with ``gamma_b`` for ``gamma`` (back-driven; see :attr:`gamma_back_m`)."""
        ra, ka = self.armature_resistance_ohm, self.torque_constant_n_m_a
        return (
            ra * self.screw_inertia_kg_m2 / (ka * self.pitch_constant_m_rad)
            + ra * self.carriage_mass_kg * self.gamma_back_m / ka
        )

    @property
    def gravity_back_v(self) -> float:
        """``K3 g`` with ``gamma_b`` for ``gamma``: the weight's term while the load
        back-drives the screw; negative for a self-locking screw (lowering takes
        torque), -0.0104 V on z against +0.112 V raising."""
        return (
            self.armature_resistance_ohm
            * self.gamma_back_m
            * self.carriage_mass_kg
            * self.gravity_m_s2
            / self.torque_constant_n_m_a
        )

    @property
    def screw_inertia_v_s2_m(self) -> float:
        """``R_a J_l / (K_a K)``: the screw's share of ``K2`` (the same in both modes)."""
        return (
            self.armature_resistance_ohm
            * self.screw_inertia_kg_m2
            / (self.torque_constant_n_m_a * self.pitch_constant_m_rad)
        )

    @property
    def time_constant_s(self) -> float:
        """Mechanical time constant ``K2 / K1`` of the velocity (s); about 3.5 ms on z."""
        return self.k2_v_s2_m / self.k1_v_s_m

    @property
    def top_speed_m_s(self) -> float:
        """Steady speed at full supply upwards, ``(V_max - K3 g) / K1`` [1]: 0.262 m/s on z."""
        return (self.supply_v - self.gravity_v) / self.k1_v_s_m

    @property
    def equivalent_mass_kg(self) -> float:
        """Mass whose kinetic energy ``m_eq v^2 / 2`` equals carriage + screw rotation."""
        return self.carriage_mass_kg + self.screw_inertia_kg_m2 / self.pitch_constant_m_rad**2

    @property
    def screw_efficiency(self) -> float:
        """Forward efficiency ``K / gamma`` of the screw (load power / shaft power)."""
        return self.pitch_constant_m_rad / self.gamma_m

    @property
    def encoder_resolution_m(self) -> float:
        """Encoder resolution = pitch / opaque sectors [1]: 0.3125 mm (z, y), 0.375 mm (x)."""
        return self.pitch_m / self.encoder_sectors_per_rev

    def with_(self, **changes: Any) -> AxisParams:
        """Return a copy with some fields changed (validated like the original)."""
        return replace(self, **changes)


def torque_constant_for_top_speed(
    top_speed_m_s: float,
    *,
    viscous_friction_n_s_m: float,
    armature_resistance_ohm: float,
    pitch_m: float,
    screw_radius_m: float = 4e-3,
    thread_friction_coefficient: float = 0.06,
    supply_v: float = 13.8,
) -> float:
    """Solve ``K1(K_a) = V / v_max`` for the torque constant of a horizontal axis.

    [1] identifies ``D`` from the measured top speed: ``V = K1 v_max`` with
    ``K1 = D R_a gamma / K_a + K_a / K``. Given ``D``, this is a quadratic in ``K_a``;
    the larger root is the physical one (the smaller one puts almost all of ``K1`` into
    friction). Used for the y motor, whose constants [1] does not give.
    """
    probe = AxisParams(
        pitch_m=pitch_m,
        screw_radius_m=screw_radius_m,
        thread_friction_coefficient=thread_friction_coefficient,
    )
    k = probe.pitch_constant_m_rad
    b = supply_v / top_speed_m_s * k
    c = viscous_friction_n_s_m * armature_resistance_ohm * probe.gamma_m * k
    disc = b * b - 4 * c
    if disc < 0:
        raise ValueError("no torque constant reaches that top speed with that friction")
    return (b + math.sqrt(disc)) / 2


#: Top speed measured in [1] at 13.8 V, used to identify D (and here the y motor).
PAPER_TOP_SPEED_M_S = 0.262


def paper_axis(name: str) -> AxisParams:
    """The paper's parameters for axis ``"x"``, ``"y"`` or ``"z"`` ([1], Table 1)."""
    if name == "z":
        return AxisParams()
    if name == "x":
        return AxisParams(
            name="x",
            pitch_m=1.5e-3,
            carriage_mass_kg=3.0,
            viscous_friction_n_s_m=80.0,
            gravity_m_s2=0.0,
            deadzone_v=3.0,
        )
    if name == "y":
        ka = torque_constant_for_top_speed(
            PAPER_TOP_SPEED_M_S,
            viscous_friction_n_s_m=575.6,
            armature_resistance_ohm=0.205,
            pitch_m=1.25e-3,
        )
        return AxisParams(
            name="y",
            torque_constant_n_m_a=ka,
            carriage_mass_kg=2.0,
            viscous_friction_n_s_m=575.6,
            gravity_m_s2=0.0,
            deadzone_v=3.4,
        )
    raise ValueError(f"axis must be one of {AXIS_NAMES}, got {name!r}")


@dataclass(frozen=True)
class IRCameraParams:
    """The Wii-remote infrared camera that tracks the surgeon's forearm [1].

    Parameters
    ----------
    resolution_mm_per_px : float
        0.586 mm/pixel (x, z) and 0.576 mm/pixel (y), from [1]'s text. (Table 1 of [1]
        swaps y and z; we follow the text, which explains the geometry.)
    width_px, height_px : int
        1024 x 768 sensor [1]; the field of view is centred on the travel centre and
        measurements are clipped to it.
    frame_rate_hz : float
        100 Hz, the Wii remote's IR report rate (not stated in [1]).
    noise_px : float
        Standard deviation of the Gaussian blob-centroid noise, in pixels.
    dropout_prob : float
        Probability that a frame has no blob (the receiver holds the last value).
    outlier_prob : float
        Probability that a frame locks onto a stray infrared source ([1] lists IR
        noise as a weakness): the reading is then uniform over the field of view.
    """

    resolution_mm_per_px: float = 0.586
    width_px: int = 1024
    height_px: int = 768
    frame_rate_hz: float = 100.0
    noise_px: float = 0.5
    dropout_prob: float = 0.01
    outlier_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("resolution_mm_per_px", "frame_rate_hz"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not (0 < value < math.inf):
                raise ValueError(f"IRCameraParams.{name} must be finite and > 0, got {value!r}")
        for name in ("width_px", "height_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"IRCameraParams.{name} must be an int >= 1, got {value!r}")
        if not self.noise_px >= 0:
            raise ValueError(f"IRCameraParams.noise_px must be >= 0, got {self.noise_px!r}")
        for name in ("dropout_prob", "outlier_prob"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(
                    f"IRCameraParams.{name} must be in [0, 1), got {getattr(self, name)!r}"
                )

    @property
    def resolution_m(self) -> float:
        """One pixel, in metres."""
        return self.resolution_mm_per_px * 1e-3

    @property
    def field_of_view_m(self) -> float:
        """Width of the view along the axis (the 1024-pixel side), m."""
        return self.width_px * self.resolution_m

    @staticmethod
    def for_axis(name: str, **changes: Any) -> IRCameraParams:
        """The paper's camera for axis ``name`` (0.576 mm/px on y, 0.586 elsewhere)."""
        res = 0.576 if name == "y" else 0.586
        return IRCameraParams(resolution_mm_per_px=res, **changes)


@dataclass(frozen=True)
class StepperParams:
    """Open-loop geared stepper for the forearm rotation theta [1].

    Parameters
    ----------
    step_deg : float
        1.5 deg per step [1].
    step_rate_hz : float
        125 Hz maximum step rate, i.e. 31.25 rpm [1].
    missed_step_prob : float
        Probability that a commanded step is not taken (open loop: nobody notices).
    travel_deg : float
        Rotation range ±travel_deg (forearm pronation/supination is about ±90 deg).
    """

    step_deg: float = 1.5
    step_rate_hz: float = 125.0
    missed_step_prob: float = 0.0
    travel_deg: float = 90.0

    def __post_init__(self) -> None:
        if not self.step_deg > 0 or not self.step_rate_hz > 0 or not self.travel_deg > 0:
            raise ValueError("StepperParams step_deg, step_rate_hz and travel_deg must be > 0")
        if not 0 <= self.missed_step_prob < 1:
            raise ValueError(
                f"StepperParams.missed_step_prob must be in [0, 1), got {self.missed_step_prob!r}"
            )

    @property
    def max_speed_deg_s(self) -> float:
        """``step_deg * step_rate_hz``: 187.5 deg/s = 31.25 rpm [1]."""
        return self.step_deg * self.step_rate_hz


@dataclass(frozen=True)
class ArmParams:
    """The whole arm: the three lead-screw axes and the theta stepper."""

    x: AxisParams = field(default_factory=lambda: paper_axis("x"))
    y: AxisParams = field(default_factory=lambda: paper_axis("y"))
    z: AxisParams = field(default_factory=lambda: paper_axis("z"))
    theta: StepperParams = field(default_factory=StepperParams)

    @property
    def axes(self) -> tuple[AxisParams, AxisParams, AxisParams]:
        """The translational axes in :data:`AXIS_NAMES` order."""
        return (self.x, self.y, self.z)


@dataclass(frozen=True)
class PaperPIGains:
    """The paper's controller, as published ([1], "Controller design").

    [1]: "a proportional gain and integrator, with gain constants of Ki = 150 V/m/s
    and Kp = 55 V/m ... All of the axes are controlled with identical controllers ...
    switching the PWM off when the position error is within a 1 mm error band for a
    duration of 5 s." Every controller, design and generator that means "the paper's
    PI" reads these fields (:data:`PAPER_PI`), never a pasted number.

    Parameters
    ----------
    kp_v_m : float
        Proportional gain, 55 V/m [1].
    ki_v_m_s : float
        Integral gain, 150 V/(m.s) [1].
    power_save_band_m : float
        PWM-off error band, ±1 mm [1].
    power_save_after_s : float
        Time inside the band before the PWM goes off, 5 s [1].
    """

    kp_v_m: float = 55.0
    ki_v_m_s: float = 150.0
    power_save_band_m: float = 1e-3
    power_save_after_s: float = 5.0


#: The paper's PI gains and power-saving rule [1].
PAPER_PI = PaperPIGains()
