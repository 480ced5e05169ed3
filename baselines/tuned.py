"""A well-tuned PI, designed on the linear model with python-control."""

from __future__ import annotations

from dataclasses import dataclass

import control
from scipy.optimize import brentq

from baselines.feedforward import DeadzoneCompensatedPI
from baselines.models import axis_tf
from telesurg_env.params import PAPER_PI, AxisParams

__all__ = ["TunedDesign", "design_tuned_pi", "paper_pi_margins"]


@dataclass(frozen=True)
class TunedDesign:
    """Result of :func:`design_tuned_pi`."""

    kp_v_m: float
    ki_v_m_s: float
    phase_margin_deg: float
    crossover_rad_s: float
    paper_phase_margin_deg: float
    paper_crossover_rad_s: float


def _loop(p: AxisParams, kp: float, ki: float, dt: float) -> control.TransferFunction:
    # The sample-and-hold adds about dt/2 of delay: a first-order Pade approximation.
    num, den = control.pade(dt / 2, 1)
    return control.tf([kp, ki], [1.0, 0.0]) * axis_tf(p) * control.tf(num, den)


def paper_pi_margins(p: AxisParams, dt: float) -> tuple[float, float]:
    """Phase margin (deg) and crossover (rad/s) of the paper's PI on the linear model."""
    _, pm, _, wc = control.margin(_loop(p, PAPER_PI.kp_v_m, PAPER_PI.ki_v_m_s, dt))
    return float(pm), float(wc)


def design_tuned_pi(
    p: AxisParams, dt: float, *, step_m: float = 0.05, phase_margin_deg: float | None = None
) -> TunedDesign:
    """The fastest PI with the paper's phase margin that the voltage limit allows.

    The proportional gain is the largest that keeps a ``step_m`` step inside the
    supply (``Kp step <= V_max``: the loop stays linear at the step, the highest
    bandwidth the voltage limit allows); the integral gain is then solved so that the
    phase margin equals the paper's PI's on the same model (or ``phase_margin_deg``).
    """
    if not step_m > 0:
        raise ValueError(f"step_m must be > 0, got {step_m!r}")
    pm_paper, wc_paper = paper_pi_margins(p, dt)
    target = pm_paper if phase_margin_deg is None else float(phase_margin_deg)
    kp = p.supply_v / step_m

    def pm_of(ki: float) -> float:
        _, pm, _, _ = control.margin(_loop(p, kp, ki, dt))
        return float(pm) - target

    lo, hi = 1e-6 * kp, 1e3 * kp
    if pm_of(lo) < 0:
        raise ValueError(
            f"even a pure P controller (Kp={kp:.1f} V/m) has less than {target:.1f} deg margin"
        )
    ki = brentq(pm_of, lo, hi, xtol=1e-9 * kp) if pm_of(hi) < 0 else hi
    _, pm, _, wc = control.margin(_loop(p, kp, ki, dt))
    return TunedDesign(kp, float(ki), float(pm), float(wc), pm_paper, wc_paper)


def tuned_pi(
    p: AxisParams, dt: float, *, step_m: float = 0.05, **kwargs: object
) -> DeadzoneCompensatedPI:
    """The tuned PI with the deadzone compensation (a strong classic baseline)."""
    d = design_tuned_pi(p, dt, step_m=step_m)
    return DeadzoneCompensatedPI(p, kp_v_m=d.kp_v_m, ki_v_m_s=d.ki_v_m_s, dt=dt, **kwargs)  # type: ignore[arg-type]


__all__ += ["tuned_pi"]
