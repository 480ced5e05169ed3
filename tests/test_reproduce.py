"""``telesurg reproduce`` (the paper's Tables 1 and 2 side by side with the simulation)
and the command line's ``reproduce`` and ``demo`` commands.

The reproduction runs once for the module (about 5 s). Its CSV stores every number
with 6 significant digits, so recomputed differences are compared with a tolerance
that covers that rounding; the returned rows (unrounded) are compared exactly.
"""

from __future__ import annotations

import csv
import math
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from telesurg.cli import main
from telesurg.reproduce import PAPER, PAPER_PEAK_POWER_W, ReproductionResult, reproduce

AXES = ("x", "y", "z")
FIRST_COLUMNS = ["figure", "axis", "paper", "simulation", "difference_pct"]
PNGS = ("z_step_response.png", "z_ramp_response.png", "z_sine_response.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
UMASK = 0o022


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        assert reader.fieldnames is not None
        return list(reader.fieldnames), rows


@pytest.fixture(scope="module")
def repro(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ReproductionResult]:
    out = tmp_path_factory.mktemp("reproduce") / "out"
    old = os.umask(UMASK)  # a known umask, for the file-mode test
    try:
        res = reproduce(out)
    finally:
        os.umask(old)
    yield res


@pytest.fixture(scope="module")
def table(repro: ReproductionResult) -> list[dict[str, str]]:
    return read_csv(repro.csv_path)[1]


def row(table: list[dict[str, str]], figure: str, axis: str) -> dict[str, str]:
    found = [r for r in table if r["figure"] == figure and r["axis"] == axis]
    assert len(found) == 1, (figure, axis)
    return found[0]


# ------------------------------------------------------------------- the CSV
def test_csv_columns(repro: ReproductionResult) -> None:
    assert repro.csv_path == repro.csv_path.parent / "reproduction.csv"
    assert repro.csv_path.is_file()
    header, _ = read_csv(repro.csv_path)
    assert header[:5] == FIRST_COLUMNS


def test_one_row_per_paper_figure_and_axis_plus_the_arm_power(
    table: list[dict[str, str]], repro: ReproductionResult
) -> None:
    assert len(table) == len(PAPER) * len(AXES) + 1
    keys = [(r["figure"], r["axis"]) for r in table]
    assert len(set(keys)) == len(keys)
    assert set(keys) == {(f, a) for f in PAPER for a in AXES} | {("peak_power_w", "arm")}
    for fig, values in PAPER.items():
        for i, axis in enumerate(AXES):
            assert float(row(table, fig, axis)["paper"]) == pytest.approx(values[i], rel=1e-6)
    power = row(table, "peak_power_w", "arm")
    assert float(power["paper"]) == PAPER_PEAK_POWER_W == 360.0
    assert float(power["simulation"]) > 0
    assert len(repro.rows) == len(table)


def test_paper_column_is_the_paper_tables() -> None:
    """Spot checks of [1] Tables 1 and 2 (x, y, z)."""
    assert PAPER["rise_time_s"] == (0.35, 0.28, 0.41)
    assert PAPER["overshoot_pct"] == (16.0, 16.3, 11.9)
    assert PAPER["settling_time_2pct_s"] == (1.31, 0.95, 1.21)
    assert PAPER["deadzone_time_s"] == (0.33, 0.35, 0.33)
    assert PAPER["steady_state_error_mm"] == (0.9, 0.313, 0.9)
    assert PAPER["encoder_resolution_mm"] == (0.375, 0.313, 0.313)


def test_difference_pct_is_relative_to_the_paper(
    table: list[dict[str, str]], repro: ReproductionResult
) -> None:
    for r in table:
        paper, sim, diff = float(r["paper"]), float(r["simulation"]), float(r["difference_pct"])
        expected = 100.0 * (sim - paper) / paper
        # 6 significant digits of sim, paper and the difference itself.
        assert diff == pytest.approx(expected, rel=1e-5, abs=1e-3 * max(1.0, abs(sim / paper)))
        cal, cdiff = float(r["calibrated"]), float(r["calibrated_difference_pct"])
        assert cdiff == pytest.approx(
            100.0 * (cal - paper) / paper, rel=1e-5, abs=1e-3 * max(1.0, abs(cal / paper))
        )
    for fig, axis, paper, sim, diff, cal, cdiff, ext, ediff in repro.rows:
        assert diff == pytest.approx(100.0 * (sim - paper) / paper, rel=1e-12, abs=1e-12)
        assert cdiff == pytest.approx(100.0 * (cal - paper) / paper, rel=1e-12, abs=1e-12)
        if not math.isnan(ext):
            assert ediff == pytest.approx(100.0 * (ext - paper) / paper, rel=1e-12, abs=1e-12)
        assert float(row(table, fig, axis)["simulation"]) == pytest.approx(sim, rel=1e-5)


def test_the_coasting_extension_moves_the_z_drift_towards_the_paper(
    repro: ReproductionResult,
) -> None:
    """The paper's model brakes the motor by back-EMF inside the deadzone (tau 3.5 ms)
    and drifts about 100x less than the paper's Table 2; with the driver leaving the
    motor open (coasting, tau about 0.26 s) the single-channel encoder miscounts the
    long coasts and the z drift comes within an order of magnitude of the paper's."""
    rows = {(r[0], r[1]): r for r in repro.rows}
    for fig in ("drift_sine_offset_mm", "drift_triangle_offset_mm"):
        _, _, paper, sim, _, _, _, ext, _ = rows[(fig, "z")]
        assert sim < paper / 20  # the published model's gap
        assert paper / 10 < ext < paper * 10  # the extension's order of magnitude


def test_encoder_resolution_rows_match_the_paper(table: list[dict[str, str]]) -> None:
    for axis, pitch_mm in zip(AXES, (1.5, 1.25, 1.25), strict=True):
        r = row(table, "encoder_resolution_mm", axis)
        assert float(r["simulation"]) == pytest.approx(pitch_mm / 4, rel=1e-9)  # pitch / 4
        assert abs(float(r["difference_pct"])) <= 0.2
        assert float(r["simulation"]) == pytest.approx(float(r["paper"]), rel=2e-3)


def test_calibrated_z_rise_time_is_the_papers(
    table: list[dict[str, str]], repro: ReproductionResult
) -> None:
    r = row(table, "rise_time_s", "z")
    assert float(r["calibrated"]) == pytest.approx(0.41, rel=0.05)
    # The published gains are slower than the paper's arm (measured: 0.77 s for the
    # 50 mm step), so the calibration speeds both gains up.
    assert repro.gain_factor > 1.0
    assert float(r["simulation"]) > float(r["calibrated"])


def test_simulated_figures_are_finite_and_plausible(table: list[dict[str, str]]) -> None:
    for r in table:
        assert math.isfinite(float(r["simulation"])), r
        assert math.isfinite(float(r["calibrated"])), r
    for axis in AXES:
        assert 0 < float(row(table, "rise_time_s", axis)["simulation"]) < 5.0
        assert float(row(table, "drift_triangle_displacement_m", axis)["simulation"]) > 1.0


# --------------------------------------------------------- markdown and PNGs
def test_markdown_has_the_table(repro: ReproductionResult, table: list[dict[str, str]]) -> None:
    assert repro.markdown_path.name == "reproduction.md"
    text = repro.markdown_path.read_text()
    lines = text.splitlines()
    header = [ln for ln in lines if ln.startswith("| figure | axis | paper | simulation")]
    assert len(header) == 1
    i = lines.index(header[0])
    assert set(lines[i + 1].replace("|", "")) <= {"-", " "}  # the separator row
    body = [ln for ln in lines[i + 2 :] if ln.startswith("|")]
    assert len(body) == len(table)
    for ln, r in zip(body, table, strict=True):
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert cells[:2] == [r["figure"], r["axis"]]
        assert float(cells[2]) == pytest.approx(float(r["paper"]), rel=1e-3)
        assert float(cells[3]) == pytest.approx(float(r["simulation"]), rel=1e-3, abs=1e-9)


def test_pngs_exist_and_are_non_empty(repro: ReproductionResult) -> None:
    out = repro.csv_path.parent
    names = {p.name for p in repro.figures}
    assert set(PNGS) | {"step_amplitude.png"} <= names
    for p in repro.figures:
        assert p.parent == out
        data = p.read_bytes()
        assert len(data) > 10_000
        assert data[:8] == PNG_MAGIC


def test_outputs_respect_the_umask(repro: ReproductionResult) -> None:
    expected = 0o666 & ~UMASK
    assert stat.S_IMODE(repro.figures[0].stat().st_mode) == expected  # matplotlib's file
    assert stat.S_IMODE(repro.csv_path.stat().st_mode) == expected
    assert stat.S_IMODE(repro.markdown_path.stat().st_mode) == expected


def test_reproduce_rejects_a_step_outside_the_travel(tmp_path: Path) -> None:
    for step in (0.0, -0.01, 0.5, math.nan):
        with pytest.raises(ValueError, match="step_m"):
            reproduce(tmp_path / "bad", step_m=step)
    assert not (tmp_path / "bad").exists()


# ----------------------------------------------------------------------- CLI
@pytest.mark.parametrize("step_mm", ["500", "0", "-20"])
def test_cli_reproduce_bad_step_returns_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], step_mm: str
) -> None:
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out), "--step-mm", step_mm]) == 2
    err = capsys.readouterr().err
    assert "step" in err
    assert "0.15" in err  # the allowed range, (0, 0.15] m
    assert not out.exists()


def test_cli_unknown_option_is_a_usage_error(tmp_path: Path) -> None:
    assert main(["reproduce", "--out", str(tmp_path), "--step-cm", "5"]) == 2


def test_cli_demo_writes_the_csv_and_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    csv_path, png_path = out / "demo_step_response.csv", out / "demo_step_response.png"
    assert csv_path.is_file() and png_path.is_file()
    header, rows = read_csv(csv_path)
    assert header[:2] == ["time_s", "surgeon_position_m"]
    assert "true_position_m" in header and "encoder_m" in header
    assert len(rows) == 500  # 5 s at 10 ms
    t = np.array([float(r["time_s"]) for r in rows])
    np.testing.assert_allclose(t, np.arange(1, 501) * 0.01, atol=1e-9)
    surgeon = np.array([float(r["surgeon_position_m"]) for r in rows])
    assert surgeon[-1] == pytest.approx(0.05)  # the default 50 mm step
    assert png_path.read_bytes()[:8] == PNG_MAGIC
    assert png_path.stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert str(csv_path) in printed


def test_cli_demo_bad_duration_returns_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--duration-s", "-1"]) == 2
    assert "duration_s" in capsys.readouterr().err
    assert not out.exists()
