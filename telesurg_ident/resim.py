"""Closed-loop re-simulation: a fitted model put back into the simulator and run under
the recording's own controller.

The fitted amplitudes of the paper's model (K1, K2, K3g, the deadzone) are turned back
into an :class:`~telesurg_env.params.AxisParams` by inverting the paper's formulas
([1], System Modeling) for the quantities the fit sees: ``K1 = D R_a gamma / K_a +
K_b / K`` gives the viscous friction ``D``, ``K2 = R_a J_l / (K_a K) + R_a m gamma /
K_a`` the carriage mass ``m``, and ``K3 g`` the gravity that the mass then implies; the
found effects are the simulator's own plug-ins. The same closed loop makes the
generator's "measured" recordings (:mod:`telesurg_ident.generator`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from baselines.pi import PIController
from telesurg_env.effects import Effect
from telesurg_env.observation import ENCODER, ERROR, MM_PER_M, REFERENCE, ObservationLayout
from telesurg_env.params import AxisParams
from telesurg_env.simulator import AxisSimulator
from telesurg_env.streams import Streams
from telesurg_ident.data import Recording
from telesurg_ident.models import Physical

__all__ = ["ClosedLoop", "axis_params", "closed_loop", "encoder_resolution", "resimulate"]


@dataclass(frozen=True)
class ClosedLoop:
    """A fitted model judged in closed-loop re-simulation: the recorded position against
    the nominal's and the extended model's, each run under the recording's own PI."""

    #: Which stretch was re-simulated (the whole record, or the held-out recording).
    data: str
    #: RMS position error (mm) of each model's re-simulation, and their ratio.
    rms_mm_nominal: float
    rms_mm_extended: float
    ratio: float
    #: The re-simulated positions (m).
    x_nominal: np.ndarray
    x_extended: np.ndarray

    @classmethod
    def of(cls, x: np.ndarray, x_nominal: np.ndarray, x_extended: np.ndarray, data: str):
        """The errors of both re-simulations against the recorded ``x``."""
        nom = float(1e3 * np.sqrt(np.mean((x_nominal - x) ** 2)))
        ext = float(1e3 * np.sqrt(np.mean((x_extended - x) ** 2)))
        return cls(data, nom, ext, ext / max(nom, 1e-12), x_nominal, x_extended)

    def summary(self) -> dict[str, float | str]:
        """The report's ``gain.closed_loop`` entry (the figures, not the positions)."""
        return {
            "data": self.data,
            "rms_mm_nominal": self.rms_mm_nominal,
            "rms_mm_extended": self.rms_mm_extended,
            "ratio": self.ratio,
        }


def axis_params(base: AxisParams, phys: Physical, deadzone_v: float) -> AxisParams:
    """``base`` with ``D``, the mass, gravity and the deadzone set so that its K1, K2,
    K3g and threshold are the fitted ones; where one of them is beyond what ``D`` or the
    mass can give, the motor constant or the screw's inertia takes up the rest (the
    gravity and the deadzone clipped to their physical ranges)."""
    ra, ka = base.armature_resistance_ohm, base.torque_constant_n_m_a
    gamma, k = base.gamma_m, base.pitch_constant_m_rad
    k1 = phys.k1_v_s_m
    d = (k1 - base.back_emf_v_s_rad / k) * ka / (ra * gamma)
    # D >= 1 % of the base's: at D = 0 a current-limited motor would not be damped.
    d_floor = 0.01 * base.viscous_friction_n_s_m
    if d < d_floor:
        # A K1 below the back-EMF term K_b / K: a weaker motor (K_a = K_b), solved from
        # K1 = K_a / K + D R_a gamma / K_a at the floor of D, so that K1 is the fitted one.
        d = d_floor
        c = d * ra * gamma
        ka = k * (k1 + np.sqrt(max(k1 * k1 - 4.0 * c / k, 0.0))) / 2.0
    m = (phys.k2_v_s2_m - ra * base.screw_inertia_kg_m2 / (ka * k)) * ka / (ra * gamma)
    density = base.steel_density_kg_m3
    m_floor = 0.05 * base.carriage_mass_kg
    if m < m_floor:
        # A time constant below what the screw's own inertia allows: a lighter screw
        # (its density scaled; J_l is M r^2 / 2), so that K2 is still the fitted one.
        m = m_floor
        j_needed = (phys.k2_v_s2_m - ra * m * gamma / ka) * ka * k / ra
        density *= max(j_needed, 1e-3 * base.screw_inertia_kg_m2) / base.screw_inertia_kg_m2
    k3 = ra * gamma * m / ka
    return base.with_(
        torque_constant_n_m_a=float(ka),
        steel_density_kg_m3=density,
        viscous_friction_n_s_m=d,
        carriage_mass_kg=m,
        gravity_m_s2=max(phys.k3g_v, 0.0) / k3,
        deadzone_v=float(np.clip(deadzone_v, 0.0, 0.99 * base.supply_v)),
    )


def encoder_resolution(x: np.ndarray) -> float | None:
    """The count size of a quantised position record (every reading a whole number of
    the smallest step), or None when the readings are not quantised."""
    steps = np.abs(np.diff(x))
    steps = steps[steps > 0]
    if steps.size == 0:
        return None
    q = float(np.min(steps))
    counts = x / q
    return q if np.max(np.abs(counts - np.round(counts))) < 1e-6 else None


def closed_loop(
    params: AxisParams,
    effects: Sequence[Effect],
    ref: np.ndarray,
    dt: float,
    *,
    kp_v_m: float,
    ki_v_m_s: float,
    x0_m: float = 0.0,
    u0_v: float | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Run the axis under a PI on its quadrature encoder, tracking ``ref`` (one sample
    per period). Returns ``(u, x)``: the controller's output (V) and the encoder
    reading (m) at each sample time.

    ``u0_v`` starts the integrator where a recording's controller stood (its first
    output is ``u0``); the carriage starts at rest at ``x0_m``.
    """
    sim = AxisSimulator(params, dt=dt, effects=list(effects), encoder="quadrature")
    n = ref.size - 1
    sim.reset(n, Streams(np.random.default_rng(seed)).fresh(), x0_m)
    pi = PIController(kp_v_m, ki_v_m_s, dt=dt, supply_v=params.supply_v)
    pi.reset(1)
    if u0_v is not None and ki_v_m_s > 0:
        # The integral before the first period, so that the first output is u0.
        assert pi._integral is not None
        e0 = ref[0] - x0_m
        lim = pi.integrator_limit_v / ki_v_m_s
        pi._integral[:] = np.clip((u0_v - kp_v_m * e0) / ki_v_m_s - e0 * dt, -lim, lim)
    obs = np.zeros(ObservationLayout().size)
    u = np.zeros(n + 1)
    x = np.zeros(n + 1)
    no_start = np.array([False])
    for k in range(n):
        enc = float(sim.encoder_reading())
        x[k] = enc
        obs[ENCODER] = enc * MM_PER_M
        obs[REFERENCE] = ref[k] * MM_PER_M
        obs[ERROR] = (ref[k] - enc) * MM_PER_M
        a, _ = pi.predict(obs, episode_start=no_start)
        u[k] = float(a[0]) * params.supply_v
        sim.advance(u[k])
    x[n] = float(sim.encoder_reading())
    u[n] = u[n - 1]
    return u, x


def resimulate(rec: Recording, params: AxisParams, effects: Sequence[Effect]) -> np.ndarray:
    """The encoder reading a model predicts for ``rec`` in closed loop under the
    recording's PI (``rec.controller``), from the recorded start; needs ``rec.ref``."""
    ctrl = rec.controller or {}
    if rec.ref is None or ctrl.get("kind") != "pi":
        raise ValueError(
            f"{rec.name}: closed-loop re-simulation needs the column 'ref' and a PI "
            "controller description (kind 'pi', kp_v_m, ki_v_m_s)"
        )
    res = encoder_resolution(rec.x)
    if res is not None:
        params = params.with_(encoder_sectors_per_rev=max(1, round(params.pitch_m / res)))
    else:
        params = params.with_(encoder_sectors_per_rev=max(1, round(params.pitch_m / 1e-6)))
    _, x = closed_loop(
        params,
        effects,
        rec.ref,
        rec.dt,
        kp_v_m=float(ctrl["kp_v_m"]),
        ki_v_m_s=float(ctrl["ki_v_m_s"]),
        x0_m=float(rec.x[0]),
        u0_v=float(rec.u[0]),
    )
    return x
