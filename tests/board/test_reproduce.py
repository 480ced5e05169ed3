"""``telesurg reproduce`` (the paper's Tables 1 and 2 as measured data), the encoder
chatter plug-in it compares, and the command line's ``reproduce`` and ``demo``.

The reproduction runs once for the module in ``--quick`` mode on three variants
(nominal, gain, coasting_driver: about 15 s). Its CSVs store every number with 6
significant digits, so recomputed values are compared with a tolerance that covers
that rounding.
"""

from __future__ import annotations

import csv
import math
import os
import stat
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from telesurg.cli import main
from telesurg.evaluate import Trajectory, rollout
from telesurg.reproduce import (
    PAPER,
    PAPER_PEAK_POWER_W,
    SINE_PATH_M,
    TABLE1,
    TABLE2,
    VARIANTS,
    FigureValue,
    ReproductionResult,
    arm_peak_power_w,
    evaluate,
    log_error,
    reproduce,
    table_score,
)
from telesurg_env.params import paper_axis
from telesurg_env.simulator import AxisSimulator, BatchedAxisSimulator

AXES = ("x", "y", "z")
FIRST_COLUMNS = ["figure", "axis", "paper", "simulation", "difference_pct", "hit_end_stop"]
PNGS = ("paper_vs_simulated.png", "z_step_response.png", "z_drift_sine_response.png")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
UMASK = 0o022
QUICK_VARIANTS = ["nominal", "gain", "coasting_driver"]
LABELS = (
    "nominal@none",
    "nominal@table1",
    "gain@table1",
    "gain@table2",
    "coasting_driver@none",
    "coasting_driver@table1",
)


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
        res = reproduce(out, quick=True, variants=QUICK_VARIANTS, progress=False)
    finally:
        os.umask(old)
    yield res


@pytest.fixture(scope="module")
def table(repro: ReproductionResult) -> list[dict[str, str]]:
    return read_csv(repro.csv_path)[1]


@pytest.fixture(scope="module")
def scores(repro: ReproductionResult) -> dict[str, dict[str, str]]:
    return {f"{r['model']}@{r['calibrated_on']}": r for r in read_csv(repro.scores_path)[1]}


def row(table: list[dict[str, str]], figure: str, axis: str) -> dict[str, str]:
    found = [r for r in table if r["figure"] == figure and r["axis"] == axis]
    assert len(found) == 1, (figure, axis)
    return found[0]


# ------------------------------------------------------------------- the CSV
def test_csv_keeps_its_columns_and_gains_one_per_variant(repro: ReproductionResult) -> None:
    assert repro.csv_path == repro.csv_path.parent / "reproduction.csv"
    header, _ = read_csv(repro.csv_path)
    assert header[:6] == FIRST_COLUMNS
    assert [e.label for e in repro.evaluations] == list(LABELS)
    for label in LABELS:
        i = header.index(label)
        assert header[i + 1 : i + 3] == [f"{label}_std", f"{label}_hit_end_stop"]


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
    assert float(row(table, "peak_power_w", "arm")["paper"]) == PAPER_PEAK_POWER_W == 360.0
    assert len(repro.rows) == len(table)


def test_paper_column_is_the_paper_tables() -> None:
    """Spot checks of [1] Tables 1 and 2 (x, y, z)."""
    assert PAPER["rise_time_s"] == (0.35, 0.28, 0.41)
    assert PAPER["overshoot_pct"] == (16.0, 16.3, 11.9)
    assert PAPER["settling_time_2pct_s"] == (1.31, 0.95, 1.21)
    assert PAPER["steady_state_error_mm"] == (0.9, 0.313, 0.9)
    assert PAPER["drift_triangle_offset_mm"] == (11.6, 7.34, 24.1)
    # The resolutions are the model's inputs: not scored.
    assert "encoder_resolution_mm" not in TABLE1 and "camera_resolution_mm_per_px" not in TABLE1
    assert len(TABLE1) * 3 == 15 and len(TABLE2) * 3 == 18


def test_difference_pct_is_relative_to_the_paper(table: list[dict[str, str]]) -> None:
    for r in table:
        paper, sim, diff = float(r["paper"]), float(r["simulation"]), float(r["difference_pct"])
        if math.isnan(sim):
            assert math.isnan(diff)
            continue
        assert diff == pytest.approx(
            100.0 * (sim - paper) / paper, rel=1e-5, abs=1e-3 * max(1.0, abs(sim / paper))
        )
        assert float(r["nominal@none"]) == pytest.approx(sim, rel=1e-9)


# ------------------------------------------------------------------ end stops
def test_a_variant_that_drives_into_a_stop_is_flagged_and_not_scored(
    repro: ReproductionResult, table: list[dict[str, str]]
) -> None:
    """The coasting driver at the published gains runs z into its end stop (gravity
    and no braking inside the deadzone): every figure of those runs is NaN, flagged,
    and a miss in the score, never a number from the partial run."""
    ev = repro.evaluation("coasting_driver@none")
    assert ev.runs["drift_sine"]["z"].terminated
    for fig in (f for f in TABLE2 if f.startswith("drift_sine")):
        r = row(table, fig, "z")
        assert r["coasting_driver@none_hit_end_stop"] == "True"
        assert math.isnan(float(r["coasting_driver@none"]))
        assert ev.values[(fig, "z")].hit_end_stop
    assert row(table, "drift_sine_offset_mm", "z")["hit_end_stop"] == "False"  # the nominal
    assert ev.hit_end_stop and not ev.tracks_sine
    # Not scored: the stopped figures count as misses (+inf), not as their values.
    errs = [
        log_error(ev.values[(f, a)].mean, PAPER[f][i]) for f in TABLE2 for i, a in enumerate(AXES)
    ]
    assert sum(math.isinf(e) for e in errs) >= 3
    assert ev.score("table2") == pytest.approx(float(np.median(errs)))


def test_a_stopped_figure_is_a_miss_in_the_median() -> None:
    good = {
        (f, a): FigureValue(PAPER[f][i], 0.0, False, 1) for f in TABLE2 for i, a in enumerate(AXES)
    }
    assert table_score(good, "table2") == 0.0
    stopped = dict(good)
    for f in TABLE2:
        for a in AXES:
            if f.startswith("drift_sine"):
                stopped[(f, a)] = FigureValue(math.nan, math.nan, True, 1)
    # 9 of 18 figures missed: the median is the mean of a 0 and an inf.
    assert table_score(stopped, "table2") == math.inf
    assert log_error(math.nan, 1.0) == math.inf and log_error(0.0, 1.0) == math.inf
    assert log_error(2.0, 1.0) == pytest.approx(math.log(2.0))


# ---------------------------------------------------------------- definitions
def test_steady_state_error_is_read_from_the_encoder(repro: ReproductionResult) -> None:
    """The paper's y value, 0.313 mm, is one encoder count: the rig read the encoder.
    The figure is |step - mean encoder reading over the last 0.5 s| (the true position
    gives another number, 0.673 mm on z for the 50 mm step)."""
    ev = repro.evaluation("nominal@none")
    step_m = ev.params["step_mm"] * 1e-3
    for axis in AXES:
        tr = ev.runs["step"][axis]
        tail = tr.t_s >= tr.t_s[-1] - 0.5
        from_encoder = abs(step_m - float(np.mean(tr.encoder_m[tail]))) * 1e3
        from_truth = abs(step_m - float(np.mean(tr["true_position_m"][tail]))) * 1e3
        got = ev.values[("steady_state_error_mm", axis)].mean
        assert got == pytest.approx(from_encoder, abs=1e-6)
        # The arm rests at the end: the reading is a whole number of counts.
        counts = float(np.mean(tr.encoder_m[tail])) / paper_axis(axis).encoder_resolution_m
        assert counts == pytest.approx(round(counts), abs=1e-6)
        assert abs(from_truth - from_encoder) > 1e-3  # not the true-position error


def test_peak_power_is_the_arms_simultaneous_peak(repro: ReproductionResult) -> None:
    """The three axes run the same protocol together: the arm's peak is the largest
    per-period sum of the axes' peaks, not the sum of per-axis maxima taken from
    different runs (the old definition, which exceeds it)."""
    ev = repro.evaluation("nominal@none")
    per_protocol = {p: arm_peak_power_w(runs) for p, runs in ev.runs.items()}
    assert set(per_protocol) == {"step", "sine", "drift_sine", "drift_triangle"}
    got = ev.values[("peak_power_w", "arm")].mean
    assert got == pytest.approx(max(per_protocol.values()), rel=1e-12)
    old = sum(
        max(float(np.max(runs[a]["peak_power_w"])) for runs in ev.runs.values()) for a in AXES
    )
    assert got < 0.95 * old


def test_arm_peak_power_sums_on_the_common_time_grid() -> None:
    def tr(p: list[float]) -> Trajectory:
        n = len(p)
        return Trajectory(
            np.arange(n) * 0.01, np.zeros(n), {"peak_power_w": np.array(p)}, 0.01, False
        )

    runs = {"x": tr([100.0, 0.0, 0.0]), "y": tr([0.0, 100.0, 10.0]), "z": tr([0.0, 50.0])}
    assert arm_peak_power_w(runs) == 150.0  # y + z at the second period, not 100 + 100 + 50


# --------------------------------------------------------------- the variants
def test_scores_csv_has_the_models_and_their_fitted_parameters(
    repro: ReproductionResult, scores: dict[str, dict[str, str]]
) -> None:
    header, _ = read_csv(repro.scores_path)
    assert header[:4] == ["model", "calibrated_on", "score_table1", "score_table2"]
    assert {"gain_factor", "coulomb_v", "chatter_hz", "step_mm"} <= set(header)
    assert set(scores) == set(LABELS)
    assert {r["calibrated_on"] for r in scores.values()} == {"none", "table1", "table2"}
    # A parameter a model does not use is blank; the Table-2 fit leaves the step alone.
    assert scores["nominal@none"]["gain_factor"] == ""
    assert scores["gain@table1"]["fitted"] == "gain_factor step_mm"
    assert scores["gain@table2"]["fitted"] == "gain_factor"
    assert float(scores["gain@table2"]["step_mm"]) == 50.0
    for label, r in scores.items():
        ev = repro.evaluation(label)
        assert float(r["score_table1"]) == pytest.approx(ev.score("table1"), rel=1e-5)
        assert float(r["score_table2"]) == pytest.approx(ev.score("table2"), rel=1e-5)


def test_calibrating_the_gain_on_table1_fits_table1_better_than_nominal(
    scores: dict[str, dict[str, str]],
) -> None:
    """Measured: the published gains are slow (z rise 0.76 s for 50 mm vs the paper's
    0.41 s) and barely overshoot; a gain factor fitted on Table 1 alone fits it better."""
    assert float(scores["gain@table1"]["score_table1"]) < float(
        scores["nominal@none"]["score_table1"]
    )
    assert float(scores["gain@table1"]["gain_factor"]) > 2.0


def test_the_sine_anchor_the_nominal_does_not_track_the_calibrated_gain_does(
    scores: dict[str, dict[str, str]], repro: ReproductionResult
) -> None:
    """The paper's 6.8 m sine displacement is the reference's own path (4 A f T); with
    the published gains the simulated arm overshoots the sine and travels ~12 m. The
    gain fitted on Table 1 alone (held out from Table 2) tracks it within 10 %."""
    assert SINE_PATH_M == pytest.approx(6.8)
    nominal = repro.evaluation("nominal@none")
    assert not nominal.tracks_sine
    assert min(nominal.sine_displacement_m) > 1.5 * SINE_PATH_M
    assert scores["gain@table1"]["tracks_sine"] == "True"
    for a in AXES:
        d = float(scores["gain@table1"][f"sine_displacement_{a}_m"])
        assert abs(d / SINE_PATH_M - 1) <= 0.10


def test_the_published_model_drifts_far_less_than_the_paper(repro: ReproductionResult) -> None:
    """Measured: with the exact plant and no random element, nominal and calibrated gain
    end every drift run within about one encoder count of the truth, tens of times below
    the paper's Table 2 offsets (0.9-24 mm): those need another mechanism."""
    for label in ("nominal@none", "gain@table1"):
        ev = repro.evaluation(label)
        for i, a in enumerate(AXES):
            for fig in ("drift_sine_offset_mm", "drift_triangle_offset_mm"):
                assert ev.values[(fig, a)].mean < PAPER[fig][i] / 5


def test_a_deterministic_variant_gives_the_same_figures_on_every_seed() -> None:
    """Nothing in the nominal's runs is random: two seeds, zero spread."""
    nominal = next(v for v in VARIANTS if v.name == "nominal")
    assert not nominal.random
    values, _ = evaluate(nominal, {"step_mm": 50.0}, ("table1",), seeds=(3, 4))
    for fig in TABLE1:
        for a in AXES:
            assert values[(fig, a)].std == 0.0 and values[(fig, a)].n_seeds == 2


# ------------------------------------------------------ the chatter plug-in
class Constant:
    """A controller that holds one action (V / 13.8)."""

    def __init__(self, action: float) -> None:
        self.action = np.array([action], dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, state


def _chatter_run(
    volts: float, seed: int, encoder: str = "single_channel", rate: float = 10.0
) -> Trajectory:
    return rollout(
        Constant(volts / 13.8),
        seed=seed,
        duration_s=10.0,
        axis="z",
        reference={"kind": "step", "amplitude_m": 0.0},
        ir_camera="ideal",
        encoder=encoder,
        effects=[{"name": "encoder_chatter", "rate_hz": rate}],
    )


def test_chatter_moves_the_reading_two_counts_per_bounce_in_the_commands_direction() -> None:
    """At 2 V on z (inside its 5 V deadzone) the carriage rests and the PWM is on:
    bounces at 10/s for 10 s, 2 counts each, in the command's direction; the carriage
    itself does not move."""
    res = paper_axis("z").encoder_resolution_m
    for volts, sign in ((2.0, 1.0), (-2.0, -1.0)):
        tr = _chatter_run(volts, seed=7)
        assert np.all(tr["true_position_m"] == 0.0)
        counts = tr.encoder_m / res
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
        steps = np.diff(np.r_[0.0, np.round(counts)])
        assert np.all(steps * sign >= 0) and np.all(steps % 2 == 0)
        bounces = counts[-1] * sign / 2
        assert abs(bounces - 100) < 5 * math.sqrt(100)  # Poisson(10/s x 10 s)


def test_chatter_is_seeded_and_needs_the_single_channel_encoder_and_the_pwm_on() -> None:
    a, b, c = (_chatter_run(2.0, s) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.encoder_m, b.encoder_m)
    assert not np.array_equal(a.encoder_m, c.encoder_m)
    # Quadrature counts a bounce +1 -1; a 0 V command (PWM off) does not vibrate.
    assert np.all(_chatter_run(2.0, 1, encoder="quadrature").encoder_m == 0.0)
    assert np.all(_chatter_run(0.0, 1).encoder_m == 0.0)


def test_chatter_is_refused_where_it_is_not_implemented() -> None:
    from telesurg_env.effects import EncoderChatter

    with pytest.raises(ValueError, match="rate_hz"):
        EncoderChatter(rate_hz=-1.0)
    with pytest.raises(ValueError, match=r"encoder_chatter.*batched"):
        BatchedAxisSimulator([paper_axis("z")] * 2, dt=0.01, effects=[EncoderChatter()])
    sim = AxisSimulator(
        paper_axis("z"), dt=0.01, effects=[EncoderChatter()], encoder="single_channel"
    )
    with pytest.raises(ValueError, match=r"encoder_chatter.*replay"):
        sim.replay(np.zeros(10))
    env = gym.make("TeleSurg/Arm4DOF-v0", effects=[{"name": "encoder_chatter"}])  # 3 single axes
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.close()


# --------------------------------------------------------- markdown and PNGs
def test_markdown_has_the_scores_table(repro: ReproductionResult) -> None:
    assert repro.markdown_path.name == "reproduction.md"
    lines = repro.markdown_path.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("| model | calibrated on | score Table 1")]
    assert len(header) == 1
    i = lines.index(header[0])
    body = [ln for ln in lines[i + 2 : i + 2 + len(LABELS)]]
    for ln, ev in zip(body, repro.evaluations, strict=True):
        cells = [c.strip() for c in ln.strip("|").split("|")]
        assert cells[:2] == [ev.variant.name, ev.calibrated_on]
        assert float(cells[3]) == pytest.approx(ev.score("table2"), abs=1e-3)


def test_pngs_exist_and_are_non_empty(repro: ReproductionResult) -> None:
    out = repro.csv_path.parent
    assert {p.name for p in repro.figures} == set(PNGS)
    for p in repro.figures:
        assert p.parent == out
        data = p.read_bytes()
        assert len(data) > 10_000
        assert data[:8] == PNG_MAGIC


def test_outputs_respect_the_umask(repro: ReproductionResult) -> None:
    expected = 0o666 & ~UMASK
    assert stat.S_IMODE(repro.figures[0].stat().st_mode) == expected  # matplotlib's file
    for path in (repro.csv_path, repro.scores_path, repro.markdown_path):
        assert stat.S_IMODE(path.stat().st_mode) == expected


def test_reproduce_rejects_bad_arguments_before_writing(tmp_path: Path) -> None:
    for step in (0.0, -0.01, 0.5, math.nan):
        with pytest.raises(ValueError, match="step_m"):
            reproduce(tmp_path / "bad", step_m=step)
    with pytest.raises(ValueError, match="variants must be a non-empty subset"):
        reproduce(tmp_path / "bad", variants=["nominal", "magic"])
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
    assert "150" in err  # the allowed range, (0, 150] mm, in the flag's own unit
    assert not out.exists()


def test_cli_reproduce_bad_variant_returns_2_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "repro"
    assert main(["reproduce", "--out", str(out), "--quick", "--variants", "gain,magic"]) == 2
    err = capsys.readouterr().err
    assert "variants" in err and "coasting_driver" in err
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
    assert "--duration-s must be in [0.02, 3600] s" in capsys.readouterr().err
    assert not out.exists()


def test_an_interrupted_run_keeps_the_models_it_finished(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each model's figures are written as it finishes: a run stopped in the second
    model leaves the first one's CSV, scores and Markdown (the plots come at the end)."""
    import telesurg.reproduce as rp

    real, calls = rp.evaluate, {"n": 0}

    def evaluate_then_stop(*args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] > 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(rp, "evaluate", evaluate_then_stop)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        rp.reproduce(out, quick=True, variants=["nominal"], progress=False)
    header, _ = read_csv(out / "reproduction.csv")
    assert "nominal@none" in header
    assert "| nominal | none |" in (out / "reproduction.md").read_text()
    assert (out / "scores.csv").exists() and not list(out.glob("*.png"))
