"""The paper's intermediate values ([1], System Modeling and Table 1), computed from
the constants in :mod:`telesurg_env.params` (never pasted), and parameter validation.

Relative tolerances follow the number of digits the paper prints (e.g. 2.847 deg is
given to 4 significant figures, so 2e-4 relative; 1.71e-6 to 3, so 5e-3).
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from helpers import RES_X_M, RES_YZ_M

from telesurg_env.params import (
    PAPER_TOP_SPEED_M_S,
    AxisParams,
    IRCameraParams,
    StepperParams,
    paper_axis,
    torque_constant_for_top_speed,
)

G = 9.8
SUPPLY_V = 13.8


def rel(x: float, y: float) -> float:
    return abs(x - y) / abs(y)


# --------------------------------------------------------------------------- z axis
def test_lead_angle_is_2_847_deg() -> None:
    p = paper_axis("z")
    # alpha = atan(l / (2 pi r)), l = 1.25 mm, r = 4 mm
    assert p.lead_angle_rad == pytest.approx(math.atan(1.25e-3 / (2 * math.pi * 4e-3)), rel=1e-15)
    assert rel(math.degrees(p.lead_angle_rad), 2.847) < 2e-4


def test_gamma_is_0_4403e_3_m() -> None:
    p = paper_axis("z")
    a, mu, r = p.lead_angle_rad, 0.06, 4e-3
    expected = r * (math.sin(a) + mu * math.cos(a)) / (math.cos(a) - mu * math.sin(a))
    assert p.gamma_m == pytest.approx(expected, rel=1e-14)
    assert rel(p.gamma_m, 0.4403e-3) < 2e-4


def test_screw_mass_inertia_and_pitch_constant() -> None:
    p = paper_axis("z")
    # M = pi r^2 L rho = 0.213 kg; J_l = M r^2 / 2 = 1.71e-6; J_l / K = 8.57e-3
    assert rel(p.screw_mass_kg, 0.213) < 5e-3
    assert p.screw_mass_kg == pytest.approx(math.pi * 4e-3**2 * 0.54 * 7850.0, rel=1e-14)
    assert rel(p.screw_inertia_kg_m2, 1.71e-6) < 5e-3
    assert rel(p.pitch_constant_m_rad, 0.1989e-3) < 5e-4
    assert rel(p.screw_inertia_kg_m2 / p.pitch_constant_m_rad, 8.57e-3) < 5e-4


def test_k1_k2_k3_follow_the_paper_formulas() -> None:
    p = paper_axis("z")
    ra, ka, kb, d, m = 0.205, 10.25e-3, 10.25e-3, 81.0, 1.3
    gam, k, jl = p.gamma_m, p.pitch_constant_m_rad, p.screw_inertia_kg_m2
    assert p.k1_v_s_m == pytest.approx(d * ra * gam / ka + kb / k, rel=1e-14)
    assert p.k2_v_s2_m == pytest.approx(ra * jl / (ka * k) + ra * m * gam / ka, rel=1e-14)
    assert p.k3_v_s2_m == pytest.approx(ra * gam * m / ka, rel=1e-14)
    assert p.time_constant_s == pytest.approx(p.k2_v_s2_m / p.k1_v_s_m, rel=1e-14)
    # The equivalent mass carries the screw's rotation: m + J_l / K^2.
    assert p.equivalent_mass_kg == pytest.approx(m + jl / k**2, rel=1e-14)


def test_z_top_speed_is_0_262() -> None:
    p = paper_axis("z")
    top = (SUPPLY_V - p.k3_v_s2_m * G) / p.k1_v_s_m
    assert p.top_speed_m_s == pytest.approx(top, rel=1e-14)
    # [1] identified D = 81 N.s/m from 0.262 m/s at 13.8 V (three digits).
    assert rel(top, 0.262) < 2e-3


def test_y_torque_constant_solves_the_top_speed() -> None:
    p = paper_axis("y")
    assert p.viscous_friction_n_s_m == 575.6
    assert p.gravity_m_s2 == 0.0
    # K1(K_a) = D R_a gamma / K_a + K_a / K must equal 13.8 / 0.262.
    k1 = p.viscous_friction_n_s_m * 0.205 * p.gamma_m / p.torque_constant_n_m_a + (
        p.torque_constant_n_m_a / p.pitch_constant_m_rad
    )
    assert k1 * PAPER_TOP_SPEED_M_S == pytest.approx(SUPPLY_V, rel=1e-12)
    assert p.top_speed_m_s == pytest.approx(0.262, rel=1e-12)
    # The physical root is the larger one (a faster motor than z's: K_a < 10.25e-3).
    assert 5e-3 < p.torque_constant_n_m_a < 10.25e-3


def test_torque_constant_for_top_speed_rejects_unreachable() -> None:
    with pytest.raises(ValueError, match="torque constant"):
        torque_constant_for_top_speed(
            10.0, viscous_friction_n_s_m=1e5, armature_resistance_ohm=0.205, pitch_m=1.25e-3
        )


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_screws_are_self_locking(axis: str) -> None:
    p = paper_axis(axis)
    assert p.lead_angle_rad < math.atan(0.06)
    assert p.self_locking
    # A coarse thread (lead angle above atan(mu)) is not.
    steep = p.with_(pitch_m=2 * math.pi * 4e-3 * 0.1)  # tan(alpha) = 0.1 > 0.06
    assert not steep.self_locking


def test_a_shifted_deadzone_could_not_reach_the_measured_top_speed() -> None:
    """[1]'s deadzone blocks voltages below 5 V but does not subtract 5 V above it:
    a model with ``V - 5`` would top out far below the measured 0.262 m/s."""
    p = paper_axis("z")
    shifted = (SUPPLY_V - p.deadzone_v - p.gravity_v) / p.k1_v_s_m
    assert shifted < 0.7 * 0.262
    assert p.top_speed_m_s == pytest.approx(0.262, rel=2e-3)


def test_deadzones_match_the_paper() -> None:
    assert paper_axis("z").deadzone_v == 5.0
    assert paper_axis("x").deadzone_v == 3.0
    assert paper_axis("y").deadzone_v == 3.4


@pytest.mark.parametrize(("axis", "res_m"), [("x", RES_X_M), ("y", RES_YZ_M), ("z", RES_YZ_M)])
def test_encoder_resolution(axis: str, res_m: float) -> None:
    # Table 1: pitch / 4 opaque sectors.
    assert paper_axis(axis).encoder_resolution_m == pytest.approx(res_m, rel=1e-15)


def test_only_z_has_gravity() -> None:
    assert paper_axis("z").gravity_v == pytest.approx(paper_axis("z").k3_v_s2_m * G, rel=1e-15)
    assert paper_axis("x").gravity_v == 0.0
    assert paper_axis("y").gravity_v == 0.0


def test_unknown_axis_name() -> None:
    with pytest.raises(ValueError, match="axis"):
        paper_axis("w")


def test_camera_resolutions() -> None:
    assert IRCameraParams.for_axis("x").resolution_mm_per_px == 0.586
    assert IRCameraParams.for_axis("z").resolution_mm_per_px == 0.586
    assert IRCameraParams.for_axis("y").resolution_mm_per_px == 0.576
    cam = IRCameraParams.for_axis("x")
    assert cam.field_of_view_m == pytest.approx(1024 * 0.586e-3, rel=1e-15)


def test_stepper_speed_is_31_25_rpm() -> None:
    st = StepperParams()
    assert st.max_speed_deg_s == pytest.approx(187.5, rel=1e-15)
    assert st.max_speed_deg_s / 360.0 * 60.0 == pytest.approx(31.25, rel=1e-15)


# ----------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("changes", "field_name"),
    [
        ({"armature_resistance_ohm": -0.205}, "armature_resistance_ohm"),
        ({"armature_resistance_ohm": 0.0}, "armature_resistance_ohm"),
        ({"torque_constant_n_m_a": 0.0}, "torque_constant_n_m_a"),
        ({"pitch_m": -1e-3}, "pitch_m"),
        ({"carriage_mass_kg": float("nan")}, "carriage_mass_kg"),
        ({"supply_v": float("inf")}, "supply_v"),
        ({"viscous_friction_n_s_m": -1.0}, "viscous_friction_n_s_m"),
        ({"thread_friction_coefficient": -0.1}, "thread_friction_coefficient"),
        ({"gravity_m_s2": -9.8}, "gravity_m_s2"),
        ({"deadzone_v": 13.8}, "deadzone_v"),
        ({"deadzone_v": 20.0}, "deadzone_v"),
        ({"deadzone_v": -1.0}, "deadzone_v"),
        ({"home_switch_m": 0.3}, "home_switch_m"),
        ({"travel_min_m": 0.3}, "travel_min_m"),
        ({"encoder_sectors_per_rev": 2.5}, "encoder_sectors_per_rev"),
        ({"encoder_sectors_per_rev": 0}, "encoder_sectors_per_rev"),
        ({"screw_radius_m": "4 mm"}, "screw_radius_m"),
    ],
)
def test_bad_axis_params_name_the_field(changes: dict[str, Any], field_name: str) -> None:
    with pytest.raises(ValueError, match=field_name):
        AxisParams(**changes)
    # with_() validates like the constructor.
    with pytest.raises(ValueError, match=field_name):
        paper_axis("z").with_(**changes)


@pytest.mark.parametrize(
    ("changes", "field_name"),
    [
        ({"resolution_mm_per_px": 0.0}, "resolution_mm_per_px"),
        ({"frame_rate_hz": -100.0}, "frame_rate_hz"),
        ({"noise_px": -0.5}, "noise_px"),
        ({"noise_px": float("nan")}, "noise_px"),
        ({"dropout_prob": 1.0}, "dropout_prob"),
        ({"outlier_prob": -0.1}, "outlier_prob"),
    ],
)
def test_bad_camera_params_name_the_field(changes: dict[str, Any], field_name: str) -> None:
    with pytest.raises(ValueError, match=field_name):
        IRCameraParams(**changes)


@pytest.mark.parametrize(
    "changes",
    [{"width_px": 0}, {"width_px": -1024}, {"resolution_mm_per_px": float("inf")}],
)
def test_camera_geometry_is_validated(changes: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match=next(iter(changes))):
        IRCameraParams(**changes)


def test_bad_stepper_params() -> None:
    with pytest.raises(ValueError, match="missed_step_prob"):
        StepperParams(missed_step_prob=1.0)
    with pytest.raises(ValueError, match="step_deg"):
        StepperParams(step_deg=0.0)
