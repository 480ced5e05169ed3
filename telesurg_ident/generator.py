"""'Measured' recordings with one hidden effect, and their nuisances.

By default (no :class:`Nuisances`) each case runs the paper's z axis in closed loop
under the paper's PI (Kp = 55 V/m, Ki = 150 V/(m.s): the gains are known, so the loop
can be re-simulated) at 1 kHz for 60 s, tracking a surgeon-like, point-to-point or
multi-sine reference, with one effect from the library drawn at random (seeded), its
parameters drawn by the effect's own sampler, or no effect (then the plant's D and mass
may be off by up to ±30 %: a parameter mismatch alone is not an effect). The recorded
position is the encoder's reading (the paper's 0.3125 mm encoder, or a fine 1 um one
with 2 um of noise); the recorded input is the controller's output, known exactly (noise
on it would also misplace samples across the deadzone threshold, where the paper's
integrating PI spends much of its time).

With :class:`Nuisances` (drawn by :meth:`Nuisances.draw`) every departure a real
recording has is drawn instead: the independent implementation of the plant
(:mod:`telesurg_ident.independent`) or the project's simulator, a smooth or hard
Coulomb law, the screw's relation (the back-driven one or the paper's equation both
ways), the axis, the sample rate, the duration, noise on the recorded input and
position, the encoder's resolution, the PI's gains (stated or not), and mismatches of
D, mass and deadzone. The effects' parameters come from their plug-ins' samplers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, ClassVar

import numpy as np

from baselines.pi import PaperPI
from telesurg_env.effects import EFFECTS, Effect
from telesurg_env.params import AxisParams, paper_axis
from telesurg_env.references import SurgeonSines
from telesurg_ident.data import Recording
from telesurg_ident.independent import closed_loop_independent
from telesurg_ident.resim import closed_loop

__all__ = ["HIDDEN_EFFECTS", "HiddenCase", "Nuisances", "draw_effect", "make_case"]

#: The identification library's effects (the names tools read) and "no effect".
HIDDEN_EFFECTS = (*EFFECTS, None)


@dataclass(frozen=True)
class HiddenCase:
    """A generated recording and the truth behind it."""

    recording: Recording
    effect: Effect | None
    mismatch: dict[str, float]
    reference: str
    encoder: str
    #: The axis that made the recording (with its mismatches).
    params: AxisParams | None = None


def draw_effect(name: str, rng: np.random.Generator, center_range: tuple[float, float]) -> Effect:
    """An effect ``name`` with parameters drawn by its own sampler (its plug-in's
    :meth:`~telesurg_env.effects.Effect.sample`)."""
    return EFFECTS[name].sample(rng, center_range)


@dataclass(frozen=True)
class Nuisances:
    """What a real recording has and the generator's clean default does not.

    Attributes
    ----------
    plant : {"telesurg", "independent"}
        Which implementation makes the recording: the project's simulator, or the
        independent one (:mod:`telesurg_ident.independent`: another integrator, another
        stick law, another PI).
    friction_law : {"hard", "smooth"}
        The independent plant's Coulomb law (Karnopp stick or tanh); the project's
        simulator is always "hard".
    screw : {"back_driven", "paper"}
        The independent plant's thread: the power-screw relation both ways, as the
        project's simulator has it, or the paper's raising equation in both directions
        (:data:`~telesurg_ident.independent.SCREWS`: how a reader who codes the paper's
        model literally makes the weight act).
    axis : {"x", "y", "z"}
        The paper's axis (the mismatches below apply on top).
    rate_hz, duration_s : float
        Sample (and control) rate, and the record's length.
    input_noise_v : float
        Gaussian noise (V RMS) on the recorded ``u``; the plant got the clean command.
    resolution_m, position_noise_m : float
        Encoder count, and Gaussian noise (m RMS) on the recorded position.
    kp_v_m, ki_v_m_s : float
        The PI's gains; ``gains_known`` says whether the recording states them.
    d_mismatch, mass_mismatch, deadzone_mismatch : float
        Relative errors of D, the carriage mass and the deadzone threshold against the
        paper's axis (not effects: the nominal re-fits them).
    """

    plant: str = "telesurg"
    friction_law: str = "hard"
    screw: str = "back_driven"
    axis: str = "z"
    rate_hz: float = 1000.0
    duration_s: float = 60.0
    input_noise_v: float = 0.0
    resolution_m: float = 0.3125e-3
    position_noise_m: float = 0.0
    kp_v_m: float = PaperPI.KP_V_M
    ki_v_m_s: float = PaperPI.KI_V_M_S
    gains_known: bool = True
    d_mismatch: float = 0.0
    mass_mismatch: float = 0.0
    deadzone_mismatch: float = 0.0

    #: The ranges :meth:`draw` draws from (the benchmark's specification), in one place.
    RATES_HZ: ClassVar[tuple[float, ...]] = (100.0, 200.0, 250.0, 500.0, 1000.0)
    DURATION_S: ClassVar[tuple[float, float]] = (20.0, 120.0)
    INPUT_NOISE_V: ClassVar[tuple[float, float]] = (0.0, 0.1)
    RESOLUTION_M: ClassVar[tuple[float, float]] = (1e-6, 0.375e-3)
    POSITION_NOISE_M: ClassVar[tuple[float, float]] = (0.0, 5e-6)
    KP_V_M: ClassVar[tuple[float, float]] = (30.0, 300.0)
    KI_V_M_S: ClassVar[tuple[float, float]] = (0.0, 500.0)
    MISMATCH: ClassVar[float] = 0.3

    @classmethod
    def draw(cls, rng: np.random.Generator) -> Nuisances:
        """Every nuisance drawn from its range: half the recordings from the independent
        plant (half of those with the smooth law, and independently half with the
        paper's screw), a fifth without input noise, a fifth P-only, half without the
        gains. (The screw is drawn last, so that adding it left every other draw of a
        seed as it was.)"""
        independent = bool(rng.random() < 0.5)
        noise = 0.0 if rng.random() < 0.2 else float(rng.uniform(*cls.INPUT_NOISE_V))
        lo, hi = np.log(cls.RESOLUTION_M)
        ki = 0.0 if rng.random() < 0.2 else float(rng.uniform(*cls.KI_V_M_S))
        m = cls.MISMATCH
        nz = cls(
            plant="independent" if independent else "telesurg",
            friction_law="smooth" if independent and rng.random() < 0.5 else "hard",
            axis=("x", "y", "z")[int(rng.integers(3))],
            rate_hz=float(cls.RATES_HZ[int(rng.integers(len(cls.RATES_HZ)))]),
            duration_s=float(rng.uniform(*cls.DURATION_S)),
            input_noise_v=noise,
            resolution_m=float(np.exp(rng.uniform(lo, hi))),
            position_noise_m=float(rng.uniform(*cls.POSITION_NOISE_M)),
            kp_v_m=float(np.exp(rng.uniform(*np.log(cls.KP_V_M)))),
            ki_v_m_s=ki,
            gains_known=bool(rng.random() < 0.5),
            d_mismatch=float(rng.uniform(-m, m)),
            mass_mismatch=float(rng.uniform(-m, m)),
            deadzone_mismatch=float(rng.uniform(-m, m)),
        )
        paper_screw = independent and rng.random() < 0.5
        return replace(nz, screw="paper") if paper_screw else nz

    def summary(self) -> dict[str, Any]:
        """The JSON-able fields."""
        return asdict(self)


def _reference(kind: str, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    if kind == "surgeon":
        return SurgeonSines(rms_m=0.05, max_speed_m_s=0.2).realize(rng)(t)
    if kind == "point_to_point":
        # Moves between targets; about one in two is aborted mid-way for a target on
        # the far side (the surgeon changes their mind): the reference jumps against
        # the motion, so the command reverses while the carriage moves.
        # Blocks of 64 moves (a 60 s record needs one), drawn until the record is covered.
        holds, targets_all = [], []
        covered = 0.0
        while covered <= t[-1]:
            hold = rng.uniform(1.0, 2.5, size=64)
            targets = rng.uniform(-0.08, 0.08, size=64)
            abort = rng.random(64) < 0.5
            for i in range(1, 64):
                if abort[i - 1]:
                    hold[i - 1] = rng.uniform(0.15, 0.4)
                    far = -np.sign(targets[i - 1] - (targets[i - 2] if i > 1 else 0.0))
                    targets[i] = far * rng.uniform(0.08, 0.12)
            holds.append(hold)
            targets_all.append(targets)
            covered += float(hold.sum())
        edges = np.cumsum(np.concatenate(holds))
        targets = np.concatenate(targets_all)
        idx = np.searchsorted(edges, t)
        return np.where(t < 0.5, 0.0, targets[np.minimum(idx, targets.size - 1)])
    freqs = rng.uniform(0.05, 0.6, size=3)
    amps = rng.uniform(0.02, 0.05, size=3)
    phases = rng.uniform(0, 2 * np.pi, size=3)
    s = np.sum(amps * (np.sin(2 * np.pi * freqs * t[:, None] + phases) - np.sin(phases)), axis=1)
    return s * np.clip(t, 0, 1)


def make_case(
    seed: int,
    *,
    effect: str | Any | None = "random",
    encoder: str = "paper",
    reference: str | None = None,
    duration_s: float = 60.0,
    dt: float = 1e-3,
    mismatch: float | None = None,
    nuisances: Nuisances | None = None,
) -> HiddenCase:
    """Generate case ``seed``. ``effect="random"`` draws one of :data:`HIDDEN_EFFECTS`;
    a name (or None) fixes it, its parameters drawn; an :class:`Effect` is used as given.

    Without ``nuisances``: the paper's z axis under the paper's PI, on the project's
    simulator, ``encoder`` "paper" (0.3125 mm) or "fine" (1 um, 2 um noise), and
    ``mismatch`` the relative error of D and mass (drawn in ±30 % for no-effect cases
    when None). With ``nuisances`` those four arguments are ignored and every departure
    comes from it (:class:`Nuisances`). The same seed, reference and nuisances with the
    effect removed make the case's no-effect twin.
    """
    rng = np.random.default_rng(seed)
    if effect == "random":
        effect = HIDDEN_EFFECTS[int(rng.integers(len(HIDDEN_EFFECTS)))]
    # Drawn even when given, so that a case and its twin share the stream.
    drawn = ("surgeon", "point_to_point", "multisine")[int(rng.integers(3))]
    ref_kind = reference or drawn
    if effect == "encoder_direction_error" and reference is None:
        # The error shows only while the carriage moves against the command; under the
        # paper's PI that needs the aborted moves of the point-to-point reference (on
        # the others the recording is bit-identical to a no-effect one: tested).
        ref_kind = "point_to_point"
    if nuisances is not None:
        dt, duration_s = 1.0 / nuisances.rate_hz, nuisances.duration_s
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    ref = np.clip(_reference(ref_kind, rng, t), -0.15, 0.15)
    if effect is None or isinstance(effect, Effect):
        eff = effect  # given whole: nothing drawn (the reference is drawn before)
    else:
        eff = draw_effect(
            effect, rng, (float(np.percentile(ref, 20)), float(np.percentile(ref, 80)))
        )
    effects = [] if eff is None else [eff]
    noise = np.random.default_rng(seed + 1_000_003)
    if nuisances is None:
        if mismatch is None:
            mismatch = float(rng.uniform(-0.3, 0.3)) if eff is None else 0.0
        base = paper_axis("z")
        sectors = 4 if encoder == "paper" else int(round(base.pitch_m / 1e-6))
        params = base.with_(
            viscous_friction_n_s_m=base.viscous_friction_n_s_m * (1 + mismatch),
            carriage_mass_kg=base.carriage_mass_kg * (1 + mismatch),
            encoder_sectors_per_rev=sectors,
        )
        u_rec, x_rec = closed_loop(
            params, effects, ref, dt, kp_v_m=PaperPI.KP_V_M, ki_v_m_s=PaperPI.KI_V_M_S, seed=seed
        )
        u_meas = u_rec  # the controller's own output: known exactly (not a measurement)
        x_meas = x_rec + (noise.normal(0.0, 2e-6, size=x_rec.shape) if encoder != "paper" else 0.0)
        ctrl = {"kind": "pi", "kp_v_m": PaperPI.KP_V_M, "ki_v_m_s": PaperPI.KI_V_M_S}
        rec = Recording(t, u_meas, x_meas, ref, controller=ctrl, name=f"hidden-{seed}")
        return HiddenCase(rec, eff, {"D_and_mass": mismatch}, ref_kind, encoder, params)
    nz = nuisances
    base = paper_axis(nz.axis)
    # Sectors per revolution from the resolution: the count is pitch / sectors, so the
    # drawn resolution is met to within a rounding of the sector count.
    sectors = max(1, int(round(base.pitch_m / nz.resolution_m)))
    params = base.with_(
        viscous_friction_n_s_m=base.viscous_friction_n_s_m * (1 + nz.d_mismatch),
        carriage_mass_kg=base.carriage_mass_kg * (1 + nz.mass_mismatch),
        deadzone_v=base.deadzone_v * (1 + nz.deadzone_mismatch),
        encoder_sectors_per_rev=sectors,
    )
    if nz.plant == "independent":
        u_rec, x_rec = closed_loop_independent(
            params,
            effects,
            ref,
            dt,
            kp_v_m=nz.kp_v_m,
            ki_v_m_s=nz.ki_v_m_s,
            resolution_m=params.encoder_resolution_m,
            friction_law=nz.friction_law,
            screw=nz.screw,
        )
    else:
        u_rec, x_rec = closed_loop(
            params, effects, ref, dt, kp_v_m=nz.kp_v_m, ki_v_m_s=nz.ki_v_m_s, seed=seed
        )
    u_meas = u_rec + noise.normal(0.0, 1.0, size=u_rec.shape) * nz.input_noise_v
    x_meas = x_rec + noise.normal(0.0, 1.0, size=x_rec.shape) * nz.position_noise_m
    ctrl = {"kind": "pi", "kp_v_m": nz.kp_v_m, "ki_v_m_s": nz.ki_v_m_s} if nz.gains_known else None
    rec = Recording(t, u_meas, x_meas, ref, controller=ctrl, name=f"hidden-{seed}")
    mis = {"D": nz.d_mismatch, "mass": nz.mass_mismatch, "deadzone": nz.deadzone_mismatch}
    return HiddenCase(rec, eff, mis, ref_kind, f"{params.encoder_resolution_m * 1e6:.1f}um", params)
