"""'Measured' recordings with one hidden effect, made by the simulator itself.

Each case runs the paper's z axis in closed loop under the paper's PI (Kp = 55 V/m,
Ki = 150 V/(m.s): the gains are known, so the loop can be re-simulated) at 1 kHz for
60 s, tracking a surgeon-like, point-to-point or multi-sine reference, with one effect
from the library drawn at random (seeded), its parameters drawn from the ranges below,
or no effect (then the plant's D and mass may be off by up to ±30 %: a parameter
mismatch alone is not an effect). The recorded position is the encoder's reading (the
paper's 0.3125 mm encoder, or a fine 1 um one with 2 um of noise); the recorded input is
the controller's output, known exactly (noise on it would also misplace samples across
the deadzone threshold, where the paper's integrating PI spends much of its time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.pi import PaperPI
from telesurg.ident.data import Recording
from telesurg.ident.resim import closed_loop
from telesurg_env.effects import EFFECTS, Effect
from telesurg_env.params import paper_axis
from telesurg_env.references import Surgeon

__all__ = ["HIDDEN_EFFECTS", "HiddenCase", "draw_effect", "make_case"]

#: The identification library's effects (issue's fixed names) and "no effect".
HIDDEN_EFFECTS = (*EFFECTS, None)


@dataclass(frozen=True)
class HiddenCase:
    """A generated recording and the truth behind it."""

    recording: Recording
    effect: Effect | None
    mismatch: dict[str, float]
    reference: str
    encoder: str


def draw_effect(name: str, rng: np.random.Generator, center_range: tuple[float, float]) -> Effect:
    """An effect ``name`` with parameters drawn from the issue's ranges."""
    cls = EFFECTS[name]
    if name == "coulomb_friction":
        return cls(level_v=float(rng.uniform(0.5, 3.0)))
    if name == "stribeck_friction":
        return cls(
            running_v=float(rng.uniform(0.3, 1.0)),
            breakaway_excess_v=float(rng.uniform(1.0, 3.0)),
            stribeck_velocity_m_s=float(rng.uniform(5e-3, 20e-3)),
        )
    if name == "asymmetric_friction":
        low = float(rng.uniform(0.5, 1.5))
        high = low * float(rng.uniform(1.4, 3.0))
        return (
            cls(positive_v=high, negative_v=low)
            if rng.random() < 0.5
            else cls(positive_v=low, negative_v=high)
        )
    if name == "transport_delay":
        return cls(delay_s=float(rng.uniform(0.010, 0.060)))
    if name == "position_dependent_friction":
        return cls(
            extra_v=float(rng.uniform(1.5, 4.0)),
            center_m=float(rng.uniform(*center_range)),
            width_m=float(rng.uniform(0.010, 0.040)),
        )
    if name == "current_limit":
        return cls(limit_a=float(rng.uniform(4.0, 12.0)))
    return cls()


def _reference(kind: str, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    if kind == "surgeon":
        return Surgeon(rms_m=0.05, max_speed_m_s=0.2).realize(rng)(t)
    if kind == "point_to_point":
        # Moves between targets; about one in two is aborted mid-way for a target on
        # the far side (the surgeon changes their mind): the reference jumps against
        # the motion, so the command reverses while the carriage moves.
        hold = rng.uniform(1.0, 2.5, size=64)
        targets = rng.uniform(-0.08, 0.08, size=64)
        abort = rng.random(64) < 0.5
        for i in range(1, 64):
            if abort[i - 1]:
                hold[i - 1] = rng.uniform(0.15, 0.4)
                far = -np.sign(targets[i - 1] - (targets[i - 2] if i > 1 else 0.0))
                targets[i] = far * rng.uniform(0.08, 0.12)
        edges = np.cumsum(hold)
        idx = np.searchsorted(edges, t)
        return np.where(t < 0.5, 0.0, targets[np.minimum(idx, 63)])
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
) -> HiddenCase:
    """Generate case ``seed``. ``effect="random"`` draws one of :data:`HIDDEN_EFFECTS`;
    a name (or None) fixes it. ``mismatch``: relative error of D and mass (drawn in
    ±30 % for no-effect cases when None)."""
    rng = np.random.default_rng(seed)
    if effect == "random":
        effect = HIDDEN_EFFECTS[int(rng.integers(len(HIDDEN_EFFECTS)))]
    ref_kind = reference or ("surgeon", "point_to_point", "multisine")[int(rng.integers(3))]
    if effect == "encoder_direction_error" and reference is None:
        # The error shows only while the carriage moves against the command; under the
        # paper's PI that needs the aborted moves of the point-to-point reference (on
        # the others the recording is bit-identical to a no-effect one: tested).
        ref_kind = "point_to_point"
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    ref = np.clip(_reference(ref_kind, rng, t), -0.15, 0.15)
    eff = (
        None
        if effect is None
        else draw_effect(
            effect, rng, (float(np.percentile(ref, 20)), float(np.percentile(ref, 80)))
        )
    )
    if mismatch is None:
        mismatch = float(rng.uniform(-0.3, 0.3)) if eff is None else 0.0
    base = paper_axis("z")
    sectors = 4 if encoder == "paper" else int(round(base.pitch_m / 1e-6))
    params = base.with_(
        viscous_friction_n_s_m=base.viscous_friction_n_s_m * (1 + mismatch),
        carriage_mass_kg=base.carriage_mass_kg * (1 + mismatch),
        encoder_sectors_per_rev=sectors,
    )
    effects = [] if eff is None else [eff]
    u_rec, x_rec = closed_loop(
        params, effects, ref, dt, kp_v_m=PaperPI.KP_V_M, ki_v_m_s=PaperPI.KI_V_M_S, seed=seed
    )
    noise = np.random.default_rng(seed + 1_000_003)
    u_meas = u_rec  # the controller's own output: known exactly (not a measurement)
    x_meas = x_rec + (noise.normal(0.0, 2e-6, size=x_rec.shape) if encoder != "paper" else 0.0)
    ctrl = {"kind": "pi", "kp_v_m": PaperPI.KP_V_M, "ki_v_m_s": PaperPI.KI_V_M_S}
    rec = Recording(t, u_meas, x_meas, ref, controller=ctrl, name=f"hidden-{seed}")
    return HiddenCase(rec, eff, {"D_and_mass": mismatch}, ref_kind, encoder)
