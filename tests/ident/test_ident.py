"""The identification workflow: validation, the API, EMPS, the CLI, and effects hidden in
generated recordings (a seeded subset; the full 40-case run is
``benchmarks/hidden_effects.py``)."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import fields, replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from telesurg.cli import main
from telesurg_env.effects import EFFECTS
from telesurg_env.params import paper_axis
from telesurg_ident.data import DataError, Recording, load_recording
from telesurg_ident.diagnose import Diagnoser, NotFittedError
from telesurg_ident.generator import HiddenCase, Nuisances, make_case
from telesurg_ident.select import Settings

EMPS = Path(__file__).resolve().parents[3] / "shared" / "data" / "emps"
needs_emps = pytest.mark.skipif(
    not (EMPS / "DATA_EMPS.mat").is_file(),
    reason=f"EMPS benchmark data not found: expected {EMPS / 'DATA_EMPS.mat'} "
    "(../shared/data/emps beside the repository: see the EMPS section of "
    "docs/identification.md)",
)


def write_csv(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return path


def good_rows(n: int = 300) -> list[str]:
    t = np.arange(n) * 1e-3
    x = 0.01 * np.sin(2 * np.pi * 2 * t)
    u = 6.0 * np.sign(np.cos(2 * np.pi * 2 * t))
    return [f"{a},{b},{c}" for a, b, c in zip(t, u, x, strict=True)]


# ---------------------------------------------------------------- validation
def test_a_valid_csv_loads(tmp_path: Path) -> None:
    rec = load_recording(write_csv(tmp_path / "r.csv", "t,u,x", good_rows()))
    assert rec.n == 300 and rec.dt == pytest.approx(1e-3) and rec.ref is None


def test_a_csv_with_a_byte_order_mark_loads_the_same(tmp_path: Path) -> None:
    """A spreadsheet's "CSV UTF-8" export starts with a byte-order mark: the same
    recording as without it."""
    plain = load_recording(write_csv(tmp_path / "r.csv", "t,u,x", good_rows()))
    marked = tmp_path / "bom.csv"
    marked.write_bytes(b"\xef\xbb\xbf" + (tmp_path / "r.csv").read_bytes())
    rec = load_recording(marked)
    np.testing.assert_array_equal(rec.x, plain.x)
    np.testing.assert_array_equal(rec.u, plain.u)


@pytest.mark.parametrize(
    ("header", "edit", "match"),
    [
        ("t,u", None, r"missing column\(s\) \['x'\]"),
        ("t,u,x", (5, "0.005,abc,0.0"), r"data row 6, column 'u': 'abc' is not a number"),
        ("t,u,x", (0, "s,V,m"), r"data row 1, column 't': 's' is not a number \(a row of units"),
        ("t,u,x", (9, "0.009,nan,0.0"), r"'u' has a NaN or infinite value at data row 10: drop"),
        ("t,u,x", (9, "0.009,1.0,inf"), r"column 'x' has a NaN or infinite value at data row 10"),
        ("t,u,x", (10, "0.009,1.0,0.0"), r"not strictly increasing at data row 11.*drop repeated"),
        ("t,u,x", (10, "0.0105,1.0,0.0"), r"irregularly sampled at data row 11.*resample"),
        ("t,u,x,x", None, r"column\(s\) \['x'\] named more than once"),
        ("t,u,x", (7, "0.007,1.0,0.0,5.0"), r"data row 8 has 4 cells, the header 3"),
    ],
)
def test_bad_csvs_name_the_column_and_row(
    tmp_path: Path, header: str, edit: tuple[int, str] | None, match: str
) -> None:
    rows = good_rows()
    if header == "t,u":
        rows = [",".join(r.split(",")[:2]) for r in rows]
    if header == "t,u,x,x":
        rows = [f"{r},0.0" for r in rows]
    if edit is not None:
        rows[edit[0]] = edit[1]
    with pytest.raises(DataError, match=match):
        load_recording(write_csv(tmp_path / "r.csv", header, rows))


@pytest.mark.parametrize(("sep", "named"), [(";", "';'"), ("\t", "a tab")])
def test_a_file_with_another_separator_is_told_so(tmp_path: Path, sep: str, named: str) -> None:
    """Semicolons (a spreadsheet with decimal commas) or tabs read as one column: the
    error says which separator the file has and that commas are needed."""
    rows = [r.replace(",", sep) for r in good_rows()]
    path = write_csv(tmp_path / "r.csv", sep.join("tux"), rows)
    with pytest.raises(DataError, match=f"its separator is {named}, and the columns must be"):
        load_recording(path)


def test_too_few_samples_no_motion_and_no_reversal(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="too few samples"):
        load_recording(write_csv(tmp_path / "a.csv", "t,u,x", good_rows(50)))
    still = [f"{k * 1e-3},1.0,0.0" for k in range(300)]
    with pytest.raises(DataError, match="never moves"):
        load_recording(write_csv(tmp_path / "b.csv", "t,u,x", still))
    # One way only: nothing that depends on the direction of motion can be decided, and
    # the report says so instead of guessing.
    ramp = [f"{k * 1e-3},6.0,{k * 1e-5}" for k in range(2000)]
    rec = load_recording(write_csv(tmp_path / "c.csv", "t,u,x", ramp))
    # (10 mm/s at 6 V is 12 times slower than the paper's z axis: the unit warning.)
    with pytest.warns(UserWarning, match="the fitted K1 is"):
        rep = Diagnoser(resimulate_closed_loop=False).fit(rec).report()
    reasons = {r["effect"]: r["reason"] for r in rep["cannot_decide"]}
    assert "too few reversals" in reasons["coulomb_friction"]
    assert "too few reversals" in reasons["asymmetric_friction"]
    # No friction is guessed. (A current limit may be reported: at 6 V a constant 10 mm/s
    # is what a current-limited motor does, so it is not a guess on this record.)
    assert not any(e["name"].endswith("friction") for e in rep["effects"])


def test_missing_file_and_not_fitted(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no such file"):
        load_recording(tmp_path / "nope.csv")
    with pytest.raises(DataError, match="is a folder"):
        load_recording(tmp_path)
    with pytest.raises(NotFittedError, match="not fitted"):
        Diagnoser().report()
    with pytest.raises(ValueError, match="nominal"):
        Diagnoser("quadratic")
    with pytest.raises(ValueError, match="unknown candidate"):
        Diagnoser(candidates=("magic",))


# --------------------------------------------------------- hidden effects
@pytest.fixture(scope="module")
def no_effect() -> tuple[Diagnoser, Recording]:
    case = make_case(7, effect=None, encoder="fine", mismatch=0.3, reference="point_to_point")
    return Diagnoser().fit(case.recording), case.recording


def test_nominal_recovers_the_paper_constants_despite_a_parameter_mismatch(
    no_effect: tuple[Diagnoser, Recording],
) -> None:
    """+30 % on D and the mass: a parameter mismatch, not an effect. The re-fitted
    nominal finds the deadzone and K1 (dominated by the back-EMF) and reports no effect."""
    from telesurg_env.params import paper_axis

    d, _ = no_effect
    rep = d.report()
    assert rep["effects"] == []
    p = paper_axis("z").with_(viscous_friction_n_s_m=81 * 1.3, carriage_mass_kg=1.3 * 1.3)
    params = rep["nominal"]["params"]
    assert params["deadzone_v"] == pytest.approx(5.0, abs=0.1)
    assert params["K1_v_s_m"] == pytest.approx(p.k1_v_s_m, rel=0.03)
    assert rep["gain"]["ratio"] == 1.0


def test_report_json_has_the_documented_shape(no_effect: tuple[Diagnoser, Recording]) -> None:
    d, rec = no_effect
    rep = d.report()
    assert set(rep) >= {"effects", "nominal", "extended", "gain"}
    assert set(rep["nominal"]) >= {"params", "error", "std"}
    # Each candidate of the ranking carries its fitted effects' parameters, so that a
    # rejection ("a friction level under 0.1 V", an edge) can be read off the fit.
    fields_of = {e: {f.name for f in fields(EFFECTS[e])} for e in EFFECTS}
    for row in rep["ranking"]:
        names = [] if row["structure"] == "nominal" else row["structure"].split("+")
        assert set(row["params"]) == set(names)
        for e, params in row["params"].items():
            assert set(params) <= fields_of[e] and all(np.isfinite(list(params.values())))
    json.dumps(rep, default=float)  # serialisable
    # One value per 50 ms window (the first 0.1 s, where the lags settle, left out).
    assert d.predict(rec).shape == ((rec.n - 1) // 50 - 2,)
    assert 0.5 < d.score(rec) <= 1.0
    cl = rep["gain"]["closed_loop"]
    assert cl is not None and cl["ratio"] == 1.0 and cl["rms_mm_nominal"] < 1.0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("effect", "seed", "encoder", "check"),
    [
        # The clean generator (no nuisances: the paper's z axis and PI at 1 kHz, 60 s).
        # (The Coulomb level of 1000, the current limit of 1005 and the Stribeck bump of
        # 1001, strict xfails once, are recovered within their tolerances on this code;
        # 1001's bump came out at 1.27 V for 2.97 V until the polish searched the
        # Stribeck velocity in log.)
        ("coulomb_friction", 1000, "paper", ("level_v", 0.3)),
        ("stribeck_friction", 1001, "fine", ("breakaway_excess_v", 0.5)),
        ("asymmetric_friction", 1002, "paper", ("negative_v", 0.3)),
        ("transport_delay", 1003, "paper", ("delay_s", 0.003)),
        ("position_dependent_friction", 1004, "fine", ("center_m", 0.006)),
        ("current_limit", 1005, "fine", ("limit_a", 1.0)),
        # (Seed 1006's record expects 8.4 counts of coasting and shows none: p = 0.015,
        # which the report's p < 0.01 calls undecided; this one expects 11.4.)
        ("encoder_direction_error", 1016, "paper", None),
    ],
)
def test_the_hidden_effect_is_named_and_its_parameter_recovered(
    effect: str, seed: int, encoder: str, check: tuple[str, float] | None
) -> None:
    case = make_case(seed, effect=effect, encoder=encoder)
    rep = Diagnoser().fit(case.recording).report()
    assert rep["effects"], "no effect found"
    top = rep["effects"][0]
    assert top["name"] == effect
    cl = rep["gain"]["closed_loop"]
    if check is None:  # the encoder error: decided on counts, not fitted
        enc = rep["encoder_test"]
        assert enc["decided"] and enc["observed_counts"] < 0.4 * enc["expected_counts"]
        # (Its few counts after each reversal are within the closed loop's own
        # divergence: 0.41 mm against 0.41 mm RMS on this record; not compared.)
        return
    assert cl["rms_mm_extended"] < cl["rms_mm_nominal"]
    key, tol = check
    assert top["params"][key] == pytest.approx(case.effect.params[key], abs=tol)
    assert rep["gain"]["ratio"] <= 0.5


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1043, 1048])
def test_a_parameter_mismatch_on_the_paper_encoder_is_not_an_effect(seed: int) -> None:
    case = make_case(seed, effect=None, encoder="paper")
    assert abs(case.mismatch["D_and_mass"]) > 0.05
    rep = Diagnoser(resimulate_closed_loop=False).fit(case.recording).report()
    assert rep["effects"] == []


def test_the_encoder_error_leaves_a_smooth_tracking_record_unchanged() -> None:
    """Under the paper's PI the command passes through the deadzone (where the motor
    brakes to rest in ms) before it reverses, so on a smooth reference the
    single-channel encoder never sees motion against the command: the record is
    bit-identical to one without the error. Hence the generator's point-to-point
    reference for this effect, whose aborted moves reverse the command mid-motion."""
    a = make_case(6, effect="encoder_direction_error", encoder="fine", reference="surgeon")
    b = make_case(6, effect=None, encoder="fine", reference="surgeon", mismatch=0.0)
    assert np.array_equal(a.recording.x, b.recording.x)
    c = make_case(6, effect="encoder_direction_error", encoder="fine")
    d = make_case(6, effect=None, encoder="fine", reference="point_to_point", mismatch=0.0)
    assert c.reference == "point_to_point" and not np.array_equal(c.recording.x, d.recording.x)


def test_fitted_constants_go_back_into_the_simulator_exactly() -> None:
    """``axis_params`` inverts the paper's K1, K2, K3g formulas: the constants of a
    mismatched axis come back out of its own K1, K2, K3g."""
    from telesurg_env.params import paper_axis
    from telesurg_ident.models import Physical
    from telesurg_ident.resim import axis_params

    base = paper_axis("z")
    true = base.with_(viscous_friction_n_s_m=61.0, carriage_mass_kg=1.7, deadzone_v=4.2)
    phys = Physical("paper", true.k1_v_s_m, true.k2_v_s2_m, true.gravity_v)
    got = axis_params(base, phys, 4.2)
    assert got.viscous_friction_n_s_m == pytest.approx(61.0, rel=1e-9)
    assert got.carriage_mass_kg == pytest.approx(1.7, rel=1e-9)
    assert got.gravity_v == pytest.approx(true.gravity_v, rel=1e-9)
    assert got.deadzone_v == 4.2


def test_closed_loop_resimulation_with_the_true_model_reproduces_the_record() -> None:
    """The re-simulation is the generator's own loop: with the true plant it gives the
    recorded encoder reading back, count for count."""
    from telesurg_env.params import paper_axis
    from telesurg_ident.resim import resimulate

    case = make_case(11, effect="coulomb_friction", encoder="paper", duration_s=10.0)
    base = paper_axis("z")
    x = resimulate(case.recording, base, [case.effect])
    assert np.array_equal(x, case.recording.x)
    x_nominal = resimulate(case.recording, base, [])
    assert np.sqrt(np.mean((x_nominal - case.recording.x) ** 2)) > 5e-4


# ------------------------------------------------------------------- EMPS
@needs_emps
def test_emps_linear_model_fails_and_coulomb_with_offset_is_named(tmp_path: Path) -> None:
    """EMPS (Janot et al. 2019): fitted on DATA_EMPS, judged on DATA_EMPS_PULSES. The
    linear model's cross-test force error is far above the published reference model's
    5.98 %; the workflow names Coulomb friction, the parameters come out near the
    published M = 95.11 kg, Fv = 203.50 N.s/m, Fc = 20.39 N, offset = -3.16 N, and the
    extended model beats 5.98 %."""
    fit = load_recording(EMPS / "DATA_EMPS.mat")
    val = load_recording(EMPS / "DATA_EMPS_PULSES.mat")
    assert fit.force_gain == pytest.approx(35.15, abs=0.01)
    d = Diagnoser("linear").fit(fit, validation=val)
    rep = d.report()
    assert rep["gain"]["heldout_pct_nominal"] > 12.0
    assert [e["name"] for e in rep["effects"]] == ["coulomb_friction"]
    p = rep["extended"]["params"]
    assert p["M_kg"] == pytest.approx(95.11, rel=0.02)
    assert p["Fv_n_s_m"] == pytest.approx(203.50, rel=0.03)
    assert p["level"] == pytest.approx(20.39, rel=0.05)
    assert p["offset_n"] == pytest.approx(-3.16, abs=0.5)
    assert rep["gain"]["heldout_pct_extended"] < 5.98


@needs_emps
def test_cli_diagnose_on_emps_writes_json_and_report(tmp_path: Path) -> None:
    out = tmp_path / "emps.json"
    rc = main(
        [
            "diagnose",
            str(EMPS / "DATA_EMPS.mat"),
            "--nominal",
            "linear",
            "--validate",
            str(EMPS / "DATA_EMPS_PULSES.mat"),
            "--json",
            str(out),
            "--report",
            str(tmp_path / "rep"),
        ]
    )
    assert rc == 0
    rep = json.loads(out.read_text())
    assert rep["effects"][0]["name"] == "coulomb_friction"
    assert (tmp_path / "rep" / "residuals.png").stat().st_size > 1000
    text = " ".join((tmp_path / "rep" / "diagnosis.md").read_text().split())
    assert "coulomb_friction" in text
    # The rule it states is the one the verdict applied (its settings' thresholds).
    s = Settings()
    assert f"a gain of {100 * s.min_gain:g} % with its interval above zero" in text
    assert f"its simplest one by {100 * s.nested_gain:g} % of that one's error" in text


def test_cli_diagnose_bad_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = write_csv(tmp_path / "bad.csv", "t,u", ["0,1", "1,2"])
    assert main(["diagnose", str(bad), "--json", str(tmp_path / "o.json")]) == 2
    assert not (tmp_path / "o.json").exists()


def pi_csv(tmp_path: Path, name: str = "r.csv", *, t_scale: float = 1.0, u_scale: float = 1.0,
           x_scale: float = 1.0, cell: tuple[int, str] | None = None,
           t_offset: float = 0.0) -> Path:  # fmt: skip
    """A short generated PI recording as a CSV, with its units scaled (a unit error)."""
    rec = make_case(12, effect=None, encoder="paper", duration_s=3.0).recording
    rows = [
        f"{float(t * t_scale + t_offset)!r},{float(u * u_scale)!r},{float(x * x_scale)!r},"
        f"{float(r)!r}"
        for t, u, x, r in zip(rec.t, rec.u, rec.x, rec.ref, strict=True)
    ]
    if cell is not None:
        rows[cell[0]] = cell[1]
    return write_csv(tmp_path / name, "t,u,x,ref", rows)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cell": (40, "0.04,1e300,0.0,0.0")}, r"column 'u' is 1e\+300 at data row 41"),
        ({"u_scale": 1000.0}, r"column 'u' reaches .* V against a 13.8 V supply: is u in mV"),
        ({"t_scale": 1000.0}, r"column 't' steps by 1 s .*: is t in ms"),
        ({"x_scale": 1000.0}, r"column 'x' spans .* m on a 0.4 m travel: is x in mm"),
        ({"t_offset": 1.7e9}, r"column 't' is 1.7e\+09 .*clock time stamps\? .*t - t\[0\]"),
        # Starting at 0 and still past 1e6: a smaller unit, not a clock (a new user's
        # microseconds were asked for t - t[0]).
        ({"t_scale": 1e6}, r"column 't' is .*: t in microseconds or nanoseconds\? It must be in"),
    ],
)
def test_cli_unit_errors_stop_before_any_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kwargs: dict, match: str
) -> None:
    path = pi_csv(tmp_path, **kwargs)
    assert main(["diagnose", str(path), "--json", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("telesurg diagnose: error:")
    import re

    assert re.search(match, err), err
    assert not (tmp_path / "o.json").exists()


def test_exactly_the_lowest_rate_is_accepted_and_below_it_is_not() -> None:
    """50 Hz from time stamps summed step by step (a logger's clock: the median step
    comes out a hair over 0.02 s, 49.99999999999996 Hz) passes the unit check; 49 Hz
    is stopped with the unit hint."""
    from telesurg_ident.data import MIN_RATE_HZ, check_plausible

    for fs, ok in ((MIN_RATE_HZ, True), (0.98 * MIN_RATE_HZ, False)):
        t = np.cumsum(np.r_[0.0, np.full(3000, 1.0 / fs)])
        rec = Recording(t, 6.0 * np.sin(t), 0.01 * np.sin(t), name="r")
        if ok:
            check_plausible(rec, supply_v=13.8, travel_m=(-0.2, 0.2))
        else:
            with pytest.raises(DataError, match="is t in ms"):
                check_plausible(rec, supply_v=13.8, travel_m=(-0.2, 0.2))


def test_positions_beyond_the_end_stops_are_stopped_with_a_hint() -> None:
    """A record whose x lies beyond the axis's end stops (zeroed elsewhere) is a
    one-line error before any fit, not "the carriage moves 0 % of the time"; an encoder
    zeroed a centimetre off the model's centre passes."""
    from telesurg_ident.data import check_plausible

    t = np.arange(3001) / 100.0
    for offset, ok in ((0.01, True), (0.3, False)):
        rec = Recording(t, 6.0 * np.sin(t), offset + 0.1 * np.sin(t), name="r")
        if ok:
            check_plausible(rec, supply_v=13.8, travel_m=(-0.2, 0.2))
        else:
            with pytest.raises(DataError, match=r"outside the axis's travel \[-0.2, 0.2\] m"):
                check_plausible(rec, supply_v=13.8, travel_m=(-0.2, 0.2))


def test_cli_says_a_plausibility_warning_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """u above the supply is warned about before any fitting, and the fit, which runs
    the same check, does not say it again."""
    path = pi_csv(tmp_path, u_scale=4.0)
    main(["diagnose", str(path), "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    warned = [line for line in err.splitlines() if "above the 13.8 V supply" in line]
    assert len(warned) == 1, err


def test_an_input_logged_as_a_duty_cycle_is_warned_about(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """u divided by the supply (a duty cycle, peak under 1 V) passes every range check;
    the fitted K1, 14 times under the axis's, is what gives it away."""
    path = pi_csv(tmp_path, u_scale=1 / 13.8)
    main(["diagnose", str(path), "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert "is u in volts (not a duty cycle" in err, err
    good = pi_csv(tmp_path, "good.csv")
    main(["diagnose", str(good), "--json", str(tmp_path / "g.json")])
    assert "duty cycle" not in capsys.readouterr().err


def test_cli_unwritable_outputs_and_binary_files_fail_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = pi_csv(tmp_path)
    for args in (["--json", "/proc/x.json"], ["--json", str(tmp_path)], ["--report", str(path)]):
        assert main(["diagnose", str(path), *args]) == 2
        assert "error:" in capsys.readouterr().err
    binary = tmp_path / "b.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    assert main(["diagnose", str(binary)]) == 2
    err = capsys.readouterr().err
    assert "b.csv: not a text CSV file" in err and len(err.strip().splitlines()) == 1


# ------------------------------------ a seeded subset of the nuisance benchmark
def benchmark_case(seed: int, effect: str | None) -> tuple[Nuisances, HiddenCase]:
    """Case ``seed`` of ``benchmarks/hidden_effects.py``: its own nuisances."""
    nz = Nuisances.draw(np.random.default_rng([seed, 1]))
    return nz, make_case(seed, effect=effect, nuisances=nz)


@pytest.mark.parametrize(
    ("seed", "effect", "check"),
    [
        # Short cases of the benchmark, across the nuisances (the plant, the friction law,
        # the axis, the rate, noise on u, the encoder, gains stated or not). Two in the
        # default run (one effect, one without); the full fits behind -m slow.
        pytest.param(2008, "coulomb_friction", ("level_v", 0.15), marks=pytest.mark.slow),
        pytest.param(2010, "asymmetric_friction", ("positive_v", 0.15), marks=pytest.mark.slow),
        pytest.param(
            2012, "position_dependent_friction", ("center_m", 0.005), marks=pytest.mark.slow
        ),
        (2003, "transport_delay", ("delay_s", 0.002)),
        pytest.param(2014, "encoder_direction_error", None, marks=pytest.mark.slow),
        # A 9 A limit the regression alone put at its grid's 16 A (named nothing).
        pytest.param(2037, "current_limit", None, marks=pytest.mark.slow),
        # A 9.4 A limit whose regression bent the weight to a third, polished to 15.8 A
        # and named nothing: found from the nominal's own K1 and weight (a fresh seed).
        (3013, "current_limit", ("limit_a", 0.5)),
        # An 8.3 mm/s Stribeck curve polished from the 4 mm/s start and named Coulomb
        # friction while the velocity grid was 4, 10 and 25 mm/s.
        (2001, "stribeck_friction", ("stribeck_velocity_m_s", 0.002)),
        (2015, None, None),
    ],
)
def test_benchmark_subset_the_right_effect_or_none(
    seed: int, effect: str | None, check: tuple[str, float] | None
) -> None:
    from telesurg_env.params import paper_axis

    nz, case = benchmark_case(seed, effect)
    rep = (
        Diagnoser(base_params=paper_axis(nz.axis), resimulate_closed_loop=False)
        .fit(case.recording)
        .report()
    )
    found = [e["name"] for e in rep["effects"]]
    if effect is None:
        assert found == []
        return
    assert found and found[0] == effect
    if check is not None:
        key, tol = check
        got, true = rep["effects"][0]["params"][key], case.effect.params[key]
        if key.endswith("_v"):
            assert got == pytest.approx(true, rel=tol)
        else:
            assert got == pytest.approx(true, abs=tol)
        lo, hi = rep["effects"][0]["heldout_gain_ci95"]
        assert 0.0 < lo <= rep["effects"][0]["heldout_gain"] <= hi


def _bench() -> ModuleType:
    """``benchmarks/hidden_effects.py`` as a module (it is a script, not a package)."""
    import importlib.util

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "hidden_effects.py"
    spec = importlib.util.spec_from_file_location("hidden_effects_bench", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    return bench


def test_benchmark_oracle_needs_a_stribeck_bump_that_shows() -> None:
    """The benchmark's stricter (oracle) test: a Stribeck case counts only if the truth
    beats its own running level by the workflow's min_gain (2 %) on the replay (else Coulomb is
    the data's answer); other effects need only beat the re-fitted nominal."""
    ok = _bench()._oracle_decidable
    assert ok({"oracle_gain": 0.6, "oracle_bump_gain": None})
    assert ok({"oracle_gain": 0.6, "oracle_bump_gain": 0.2})
    assert not ok({"oracle_gain": 0.6, "oracle_bump_gain": 0.015})
    assert not ok({"oracle_gain": 0.015, "oracle_bump_gain": 0.5})
    assert not ok({"oracle_gain": None})


def test_benchmark_names_why_a_miss_missed() -> None:
    """The benchmark's miss causes, in the order a reader rules them out: not fitted
    (the data cannot decide it), a replay cannot show it (the oracle), nothing to
    compare (the encoder's error), the fits' loss not favouring the truth on the fit
    windows, the fit short of what the truth gains over the nominal there, as good
    there but not held out, or there too and judged otherwise; hits, no-effect and
    undecidable cases have none."""
    cause = _bench().miss_cause
    fit = {"truth_fit_loss": 1.0, "nominal_fit_loss": 11.0}
    miss = {
        "hit": False,
        "truth": "coulomb_friction",
        "decidable": True,
        "cannot_decide": [],
        "oracle_gain": 0.5,
        "oracle_bump_gain": None,
    }
    assert cause({**miss, "hit": True}) is None
    assert cause({**miss, "truth": None}) is None
    assert cause({**miss, "decidable": False}) is None
    not_fitted = {**miss, "cannot_decide": ["coulomb_friction"]}
    assert cause(not_fitted) == "not fitted"
    assert cause({**not_fitted, "oracle_gain": 0.01}) == "not fitted"
    assert cause({**miss, "oracle_gain": 0.015}) == "a replay cannot show it"
    assert cause({**miss, "oracle_gain": -0.2}) == "a replay cannot show it"
    stribeck = {**miss, "truth": "stribeck_friction", "oracle_bump_gain": 0.01}
    assert cause(stribeck) == "a replay cannot show it"
    # The encoder's error is the encoder test's, whatever its oracle says.
    encoder = {**miss, "truth": "encoder_direction_error", "oracle_gain": 0.01}
    assert cause(encoder) == "no fit to compare"
    assert cause({**miss, "oracle_gain": None, "truth_row": {**fit, "fit_loss": 2.0}}) == (
        "no fit to compare"
    )
    assert cause({**miss, "truth_row": None}) == "no fit to compare"
    assert cause({**miss, "truth_row": {**fit, "fit_loss": None}}) == "no fit to compare"
    # The truth no better than the nominal by the fits' loss: nothing draws a fit to it.
    flat = {"truth_fit_loss": 12.0, "nominal_fit_loss": 11.0, "fit_loss": 20.0}
    assert cause({**miss, "truth_row": flat}) == "the fit's loss does not favour the truth"
    # The truth gains 10 over the nominal: a fit gaining 8.9 of it is short, 9.1 not.
    assert cause({**miss, "truth_row": {**fit, "fit_loss": 2.1}}) == "fit short of the truth"
    # Reached on the fit windows: held out, the truth gains 0.5 of the nominal's error.
    reached = {**fit, "fit_loss": 1.9, "heldout_gain": 0.46, "gain_over_simplest": None}
    judged = "as good as the truth held out, judged otherwise"
    assert cause({**miss, "truth_row": reached}) == judged
    short_held = "fits the fit windows, not the held-out data"
    assert cause({**miss, "truth_row": {**reached, "heldout_gain": 0.44}}) == short_held
    # A fit better than the truth on the windows it was fitted to (it is fitted to
    # them, the truth is not) has reached it.
    assert cause({**miss, "truth_row": {**reached, "fit_loss": 0.5}}) == judged
    # A Stribeck fit must also gain, over the family's simplest member's fit, 90 % of
    # what the truth's bump gains over its running level.
    curve = {**miss, "truth": "stribeck_friction", "oracle_bump_gain": 0.2}
    assert cause({**curve, "truth_row": {**reached, "gain_over_simplest": 0.19}}) == judged
    over = {**reached, "gain_over_simplest": 0.17}
    assert cause({**curve, "truth_row": over}) == short_held


def test_benchmark_markdown_tables_the_miss_causes() -> None:
    """``--markdown``: a table of the causes with each seed and what it was named, a
    line instead when nothing was missed, nothing for a JSON made before the causes."""
    bench = _bench()
    rows = [
        {"seed": 1, "truth": "coulomb_friction", "found": None, "hit": False},
        {"seed": 2, "truth": "coulomb_friction", "found": "coulomb_friction", "hit": True},
    ]
    cases = [
        {
            **r,
            "decidable": True,
            "cannot_decide": [],
            "seconds": 1.0,
            "samples": 1000,
            "oracle_gain": 0.01,
            "oracle_bump_gain": None,
            "twin": {},
            "nuisances": {
                "plant": "telesurg",
                "friction_law": "hard",
                "axis": "x",
                "rate_hz": 1000.0,
                "duration_s": 30.0,
                "input_noise_v": 0.0,
                "resolution_m": 1e-6,
                "gains_known": True,
                "ki_v_m_s": 1.0,
                "deadzone_mismatch": 0.0,
            },
        }
        for r in rows
    ]
    out = {"settings": {}, **bench.summarize(cases)}
    text = bench.markdown(out)
    assert "| a replay cannot show it | 1 | 1 (none) |" in text
    hits = {"settings": {}, **bench.summarize(cases[1:])}
    assert "No decidable case with an effect was missed." in bench.markdown(hits)
    old = {k: v for k, v in out.items() if k != "misses_by_cause"}
    assert "Why the misses miss" not in bench.markdown(old)


def test_cli_says_gains_without_a_reference_are_not_used(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_csv(tmp_path / "noref.csv", "t,u,x", good_rows())
    main(["diagnose", str(path), "--kp", "55", "--ki", "150", "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert "warning" in err and "--kp/--ki are not used" in err and "'ref'" in err


def test_the_held_out_plot_breaks_between_blocks() -> None:
    from telesurg_ident.report import break_gaps

    t = np.r_[0.0, 0.05, 0.1, 1.0, 1.05]
    tb, yb = break_gaps(t, np.arange(5.0))
    assert np.isnan(tb[3]) and np.isnan(yb[3]) and tb.size == 6
    assert np.array_equal(tb[[0, 1, 2, 4, 5]], t) and np.array_equal(yb[[4, 5]], [3.0, 4.0])
    same, _ = break_gaps(np.arange(5) * 0.05, np.zeros(5))
    assert not np.isnan(same).any()


def test_a_one_sided_friction_on_a_horizontal_axis_hints_at_the_axis() -> None:
    """Asymmetric friction with one side at zero on x or y is what z's weight looks like
    (a new user's z record diagnosed with --axis x); on z, or with both sides, no hint."""
    from telesurg_env.effects import AsymmetricFriction
    from telesurg_env.params import paper_axis

    one_way = {"positive_v": 0.2, "negative_v": 1e-4}
    assert "--axis z" in AsymmetricFriction.hint(one_way, paper_axis("x"))
    assert AsymmetricFriction.hint(one_way, paper_axis("z")) == ""
    assert AsymmetricFriction.hint({"positive_v": 1.2, "negative_v": 0.6}, paper_axis("y")) == ""


def test_an_x_record_diagnosed_as_z_hints_at_the_axis() -> None:
    """A record of the x axis (no weight, a 3 V threshold) diagnosed with z's constants
    fits a weight of about 0 and a 3 V threshold: a warning asks whether it is x (a new
    user's went unwarned). The same record as x, and a z record as z, get none."""
    from telesurg_ident.generator import Nuisances, make_case

    def hints(axis: str, base: str) -> list[str]:
        nz = Nuisances(axis=axis, duration_s=20.0, rate_hz=500.0, resolution_m=1e-5)
        rec = make_case(3, effect=None, reference="point_to_point", nuisances=nz).recording
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            d = Diagnoser(base_params=paper_axis(base), resimulate_closed_loop=False).fit(rec)
        return [w for w in d.warnings_ if "is this a record of the" in w]

    (hint,) = hints("x", "z")
    assert "the x axis" in hint and "--axis x" in hint and "z axis's 0.112 V and 5 V" in hint
    assert hints("x", "x") == [] and hints("z", "z") == []


def test_headers_with_units_and_capitals_are_read_and_wrong_units_stopped(
    tmp_path: Path,
) -> None:
    """A logger's header ("T [s]", "u (V)") names the columns; a unit other than the SI
    one is an error naming the column (the values are not converted)."""
    from telesurg_ident.data import load_recording

    rec = load_recording(write_csv(tmp_path / "a.csv", "T [s],u (V),X(m)", good_rows()))
    assert rec.n == 300 and rec.dt == pytest.approx(1e-3)
    with pytest.raises(DataError, match=r"column 'x \[mm\]' is in 'mm'; give x in m"):
        load_recording(write_csv(tmp_path / "b.csv", "t [s],u [V],x [mm]", good_rows()))


def test_a_column_that_is_not_read_is_named_in_a_warning(tmp_path: Path) -> None:
    """A misspelt "ref" ("reference") was dropped unseen; now it is named, and the
    columns that are read are said."""
    rows = [f"{r},0.0" for r in good_rows()]
    with pytest.warns(UserWarning, match=r"\['reference'\] not used: the columns read are t, u, x"):
        rec = load_recording(write_csv(tmp_path / "a.csv", "t,u,x,reference", rows))
    assert rec.ref is None and rec.n == 300
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the four it reads: no warning
        load_recording(write_csv(tmp_path / "b.csv", "t,u,x,ref", rows))


def test_a_recording_built_in_python_gets_arrays_and_one_length() -> None:
    """Lists become float arrays, as a loaded file's columns are; columns of different
    lengths are a DataError naming their shapes, before any fitting."""
    t = [k * 1e-3 for k in range(300)]
    rec = Recording(t, [6.0] * 300, [k * 1e-5 for k in range(300)])
    assert isinstance(rec.u, np.ndarray) and rec.u.dtype == np.float64
    short = Recording(np.array(t), np.full(295, 6.0), np.zeros(300))
    with pytest.raises(DataError, match=r"one length.*u \(295,\)"):
        Diagnoser().fit(short)
    with pytest.raises(DataError, match="column 'x' is not numbers"):
        Recording(t, [6.0] * 300, ["a"] * 300)


def test_benchmark_rows_rescore_to_the_answer_the_fit_gave(tmp_path: Path) -> None:
    """``hidden_effects.py --rows`` keeps what the selection decides from, and
    ``--rescore`` re-runs the selection on it: on rows kept from a fit it names what
    the fit named, and a stricter setting changes the answer where it should."""
    import pickle

    bench = _bench()
    case = make_case(
        7,
        effect="coulomb_friction",
        reference="multisine",
        nuisances=Nuisances(duration_s=12.0, rate_hz=250.0, resolution_m=1e-5),
    )
    d = Diagnoser(candidates=("coulomb_friction", "transport_delay"), resimulate_closed_loop=False)
    found = d.fit(case.recording).report()["effects"][0]["name"]
    assert found == "coulomb_friction"
    rows = bench.judged(d)
    assert bench.named(rows) == found
    # The fit of the true effect against the truth on the fit windows: on this clean
    # record of the project's own simulator it gains what the truth gains over the
    # nominal, to within a part in a hundred.
    tr = bench.truth_row(d, case)
    assert tr is not None and tr["rank"] == 0 and tr["significant"]
    assert tr["fit_loss"] == pytest.approx(d.ranking_[0].fit.sse, rel=1e-12)
    assert tr["gain_over_simplest"] is None  # Coulomb friction is its family's simplest
    share = (tr["nominal_fit_loss"] - tr["fit_loss"]) / (
        tr["nominal_fit_loss"] - tr["truth_fit_loss"]
    )
    assert 0.99 < share < 1.01
    # A candidate not refined on its own motion keeps its regression's residual as its
    # sse: the fit's loss is its replay's, as the truth's is.
    from telesurg_env.effects import TransportDelay

    delay = bench.truth_row(d, replace(case, effect=TransportDelay(delay_s=0.004)))
    row = next(r for r in d.singles_ if r.effects == ("transport_delay",))
    assert delay is not None and delay["fit_loss"] != row.fit.sse
    assert delay["fit_loss"] == d.estimator_.scored(d.signals_.fit, row.fit)[0]
    kept = {"seed": 7, "truth": found, "decidable": True, "found": found, "rows": rows}
    (tmp_path / "7.pkl").write_bytes(pickle.dumps(kept))
    assert bench.rescore(tmp_path) == {
        "hit_rate_decidable": 1.0,
        "decidable_cases": 1,
        "effects_on_no_effect_cases": 0,
        "no_effect_cases": 0,
        "changed": [],
        "rows_made_with": [{}],
    }
    strict = bench.rescore(tmp_path, Settings(min_gain=0.999))
    assert strict["hit_rate_decidable"] == 0.0
    assert strict["changed"] == [{"seed": 7, "truth": found, "was": found, "now": None}]
    # Every field is either one --rescore applies or one it refuses, and the refused
    # ones, at the ends of their ranges, leave the selection's answer as it was: they
    # act only in the fit, so refusing them loses nothing. (Whether a rescore field
    # moves the answer depends on the rows; min_gain's does above.)
    extreme = {
        "heldout_loss_power": 2.0,
        "fit_loss_power": 1.0,
        "n_segments": 2,
        "heldout_fraction": 0.9,
        "edge_fraction": 0.49,
        "min_level_v": 100.0,
        "min_moving_fraction": 1.0,
        "min_reversals": 10**6,
        "min_reversals_level": 10**6,
        "min_starts": 10**6,
        "min_span_m": 10.0,
        "polish_per_vertex": 1,
        "polish_evaluations": 1,
        "encoder_p_value": 1.0,
        "encoder_min_expected_counts": 1e9,
        "encoder_present_share": 1.0,
        "encoder_report_p_value": 1e-300,
        "encoder_speed_before_s": 1.0,
        "encoder_min_speed_m_s": 10.0,
        "encoder_window_taus": 100.0,
        "input_min_r2": 1.0,
        "input_max_residual_correlation": 0.0,
        "input_exact_v": 100.0,
        "input_off_min_s": 1e6,
        "input_smooth_s": 10.0,
        "input_jump_sigmas": 1e-3,
        "still_m_s": 10.0,
    }
    assert set(extreme) | set(bench.RESCORE_FIELDS) == {f.name for f in fields(Settings)}
    for name, value in extreme.items():
        assert bench.named(rows, replace(Settings(), **{name: value})) == found, name
    # And kept rows say what they were fitted with.
    case_rows = tmp_path / "rows"
    case_rows.mkdir()
    bench.one_case(2015, None, case_rows, settings=Settings(min_gain=0.2, fit_loss_power=1.0))
    kept = pickle.loads((case_rows / "2015.pkl").read_bytes())
    assert kept["settings"] == {"min_gain": 0.2, "fit_loss_power": 1.0}
    assert bench.rescore(case_rows)["rows_made_with"] == [kept["settings"]]
    # --drop-ref: the same case diagnosed from t, u and x alone (6.4 mV of noise on u,
    # read as 6.6 mV, so it is smoothed, not read through the loop law, and 3 mV are left:
    # under the warning's 5 mV); the twin test is the generator's.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dropped = bench.one_case(2015, None, drop_ref=True)
    assert kept["rows"] is not None and dropped["input_method"] == "smoothed"
    assert not [w for w in caught if "u is used" in str(w.message)]


def test_benchmark_settings_flag_changes_fields_and_refuses_what_is_not_one() -> None:
    """``hidden_effects.py --setting NAME=VALUE``: the named fields of Settings changed
    (a whole number stays one), and a clear error for an unknown name, a value that is
    not a number, a fraction for a count, or a value out of the field's range."""

    bench = _bench()
    parse = bench.parse_settings
    settings = parse(["fit_loss_power=1", "min_starts=7", " min_gain=0.1"])
    assert settings == Settings(fit_loss_power=1.0, min_starts=7, min_gain=0.1)
    assert isinstance(settings.min_starts, int)
    changed = {"fit_loss_power": 1.0, "min_starts": 7, "min_gain": 0.1}
    assert bench.changed_settings(settings) == changed
    assert parse([]) == Settings()
    # A default given explicitly is no change (the run's JSON and its rows agree).
    assert bench.changed_settings(parse([f"min_gain={Settings().min_gain}"])) == {}
    bad = {
        "bogus=1": "NAME one of .*fit_loss_power",
        "fit_loss_power": "expected NAME=VALUE",
        "min_gain=abc": r"settings.min_gain must be a number in \[0, 1\), got 'abc'",
        "min_gain=1_5": r"settings.min_gain must be a number in \[0, 1\), got '1_5'",
        "nested_fraction=abc": r"settings.nested_fraction must be a number in \[0, 1\)",
        "min_starts=2.5": r"'min_starts=2.5': settings.min_starts must be an integer >= 0, got 2.5",
        "n_bootstrap=1e9": r"settings.n_bootstrap must be an integer in \[1, 100000\]",
        "min_level_v=inf": r"settings.min_level_v must be a number >= 0 and finite, got inf",
        "fit_loss_power=3": r"'fit_loss_power=3': settings.fit_loss_power must be a number in "
        r"\[1, 2\], got 3.0",
    }
    for item, message in bad.items():
        with pytest.raises(ValueError, match=message):
            parse([item])
    with pytest.raises(ValueError, match="fit_loss_power is given twice"):
        parse(["fit_loss_power=1", "fit_loss_power=2"])


def test_benchmark_command_line_stops_before_it_runs_or_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The benchmark's flags that cannot go together, or that point where nothing can
    be written, are one-line errors before any case runs and before any folder or file
    is made."""
    import sys

    bench = _bench()
    rows, out = tmp_path / "rows", tmp_path / "out.json"
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "1.pkl").write_bytes(b"")
    bad = {
        ("--timing", "1", "--rows", str(rows)): "--rows: only the benchmark keeps rows",
        ("--rescore", str(tmp_path / "kept"), "--setting", "min_starts=3"): (
            "min_starts acts in the fit"
        ),
        ("--out", str(tmp_path)): "is a folder",
        ("--cases", "0", "--no-effect-cases", "0", "--rows", str(rows)): "no case to run",
        ("--cases", "-1", "--rows", str(rows)): "--cases must be >= 0, got -1",
        ("--markdown", str(out), "--setting", "min_gain=0.1"): "--setting and --out do not",
        ("--timing", "1", "--paper-encoder-stribeck", "1"): "give one of them",
        ("--timing", "1", "--drop-ref", "--rows", str(rows)): "--drop-ref applies to the",
        ("--markdown", str(tmp_path / "missing.json")): "--markdown: ",
    }
    for argv, message in bad.items():
        monkeypatch.setattr(sys, "argv", ["hidden_effects.py", *argv])
        with pytest.raises(SystemExit):
            bench.main()
        err = capsys.readouterr().err
        assert message in err, (argv, err)
        assert not rows.exists() and not out.exists()


@pytest.mark.parametrize(
    ("row", "said"),
    [
        ({"heldout_gain": 0.015, "gain_ci": (0.01, 0.02)}, "under the 2 % of the nominal's"),
        ({"heldout_gain": 0.4, "gain_ci": (0.2, 0.6), "valid": False}, "not physical"),
        (
            {"heldout_gain": 0.986, "gain_ci": (0.9, 1.0), "at_edge": ["limit_a"]},
            "limit_a at the end of its search range",
        ),
        (
            {"heldout_gain": 0.3, "gain_ci": (0.1, 0.5), "at_edge": ["level"]},
            "a friction level under 0.1 V",
        ),
        ({"heldout_gain": 0.3, "gain_ci": (-0.07, 0.62)}, "its interval reaches zero"),
        ({"heldout_gain": math.nan, "gain_ci": (math.nan, math.nan)}, "under the 2 %"),
        ({"heldout_gain": 0.3, "gain_ci": (0.1, 0.5)}, ""),
    ],
)
def test_a_row_s_rejection_is_the_significance_rule_in_words(row: dict, said: str) -> None:
    """:func:`verdict.rejection` is the one statement of the significance rule:
    ``choose`` sets ``significant`` from it, and the report quotes it."""
    from telesurg_ident.models import ModelSpec
    from telesurg_ident.verdict import Judged, rejection

    r = Judged(
        spec=ModelSpec("paper", ("coulomb_friction",)), fit=None, loss_heldout=np.zeros(1), bic=0.0
    )
    for k, v in row.items():
        setattr(r, k, v)
    why = rejection(r, Settings().min_gain, Settings())
    assert (said in why) if said else why == ""


def test_no_effect_says_which_candidate_came_closest_and_why_it_failed() -> None:
    """A new user's record whose nominal missed by 1044 % was told "the nominal
    structure fits once its parameters are re-fitted", beside a candidate that gained
    98.6 % with its current limit at the end of its range. The line now names the best
    candidate, its gain and interval, and the rule it failed, in the verdict's words."""
    from telesurg_ident.report import _no_effect_line

    def row(structure: str, gain: float, rejected: str) -> dict:
        ci = [gain - 0.1, gain + 0.1]
        return {
            "structure": structure,
            "heldout_gain": gain,
            "heldout_gain_ci95": ci,
            "rejected": rejected,
        }

    ranking = [
        row("nominal", 0.0, ""),
        row("transport_delay", 0.2, "its interval reaches zero"),
        row("current_limit+transport_delay", 0.986, "limit_a at the end of its search range"),
    ]
    assert _no_effect_line({"ranking": ranking}) == (
        "no effect found: the candidate with the largest held-out gain (the JSON's ranking "
        "is by BIC), current_limit+transport_delay, explains 98.6 % "
        "of the nominal's held-out error (95 % interval 88.6 to 108.6 %); not reported: "
        "limit_a at the end of its search range"
    )
    # Significant, but the pair or nested rule kept a smaller one out: it is said so.
    ranking[2]["rejected"] = ""
    assert _no_effect_line({"ranking": ranking}).endswith("too little over a simpler candidate")
    assert _no_effect_line({"ranking": ranking[:1]}) == (
        "no effect found: no candidate could be judged"
    )


@pytest.mark.parametrize(("tau_s", "warns"), [(0.00999, True), (0.00101, True), (0.0039, False)])
def test_a_lag_at_the_end_of_its_range_is_warned_of(tau_s: float, warns: bool) -> None:
    """A new user's 50 ms plant came out at a lag of 9.99 ms, the end of the 1-10 ms
    search, with a dead time and the encoder's error reported that its record did not
    have, and nothing said of the lag."""
    from types import SimpleNamespace

    d = Diagnoser()
    d.warnings_ = []
    rec = SimpleNamespace(name="rec.csv")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        d._check_lag(rec, SimpleNamespace(theta={"tau_s": tau_s}))
    assert bool(caught) == warns == bool(d.warnings_)
    if warns:
        assert "at the end of its 1-10 ms search range" in d.warnings_[0]
        assert f"{1e3 * tau_s:.3g} ms" in d.warnings_[0]


def test_the_lag_is_searched_around_the_given_axis_s_own() -> None:
    """A user's slow axis (a screw 14 times as heavy: a lag of 46 ms), recorded by the
    independent plant under a PI. With the paper's x axis as ``base_params`` the lag
    ended at the 10 ms bound, and a 33 ms dead time was reported that the record does
    not have (ad hoc, 2026-12-18); given the axis's own constants, the lag is searched
    around its own and fitted to within 5 %, and nothing is reported. The paper's axes
    keep the 1-10 ms range and grid (the benchmark's answers are theirs)."""
    from telesurg_env.params import paper_axis
    from telesurg_ident.estimate import axis_constants
    from telesurg_ident.independent import closed_loop_independent
    from telesurg_ident.models import LAG_GRID_S, LAG_RANGE_S, lag_grid, lag_range

    for name in "xyz":
        base = axis_constants(paper_axis(name))
        assert lag_range(base) == LAG_RANGE_S and lag_grid(base) == list(LAG_GRID_S)
    x_axis = paper_axis("x")
    slow = x_axis.with_(steel_density_kg_m3=14.0 * x_axis.steel_density_kg_m3)
    assert slow.time_constant_s == pytest.approx(0.0464, rel=0.01)
    dt = 2e-3
    t = np.arange(int(30 / dt)) * dt
    ref = 0.05 * np.sin(2 * np.pi * 0.3 * t) + 0.02 * np.sin(2 * np.pi * 1.1 * t + 1.0)
    u, x = closed_loop_independent(
        slow, [], ref, dt, kp_v_m=120.0, ki_v_m_s=100.0, resolution_m=slow.encoder_resolution_m
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no lag warning, nor any other
        d = Diagnoser(base_params=slow).fit(Recording(t, u, x, ref, name="slow"))
    assert d.nominal_.fit.theta["tau_s"] == pytest.approx(slow.time_constant_s, rel=0.05)
    assert d.effects_ == []


def test_the_json_has_no_nan(tmp_path: Path) -> None:
    """JSON has no NaN: a held-out error that could not be computed was written as a
    bare ``NaN``, which strict parsers refuse; it is null."""
    from telesurg_ident.report import write_json

    out = tmp_path / "r.json"
    write_json(out, {"gain": {"heldout_pct": math.nan, "ratio": np.float64(np.inf)}, "n": [1.5]})

    def refuse(name: str) -> None:
        raise ValueError(name)

    back = json.loads(out.read_text(), parse_constant=refuse)
    assert back == {"gain": {"heldout_pct": None, "ratio": None}, "n": [1.5]}
