"""The command line's one error path: bad input ends in one line ``telesurg CMD: error:
...`` and exit status 2, before any work or any file written; ``--debug`` shows the
traceback; warnings are one line; ``--version``."""

from __future__ import annotations

import shutil
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

from telesurg.cli import main
from telesurg.leaderboard import AGENT_DIR

ROOT = Path(__file__).resolve().parents[2]


def one_error_line(capsys: pytest.CaptureFixture[str], command: str) -> str:
    """The single stderr line of a failed ``command`` (and nothing else on stderr)."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"telesurg {command}: error: "), err
    return lines[0]


def test_version_is_the_distribution_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip().startswith(f"telesurg {version}")


def test_python_dash_m_telesurg_is_the_command() -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "telesurg", "--version"], capture_output=True, text=True
    )
    assert done.returncode == 0 and "telesurg" in done.stdout + done.stderr


@pytest.mark.parametrize("command", ["demo", "reproduce"])
def test_a_negative_seed_is_one_line_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    out = tmp_path / "out"
    assert main([command, "--seed", "-1", "--out", str(out)]) == 2
    line = one_error_line(capsys, command)
    assert "--seed" in line and ">= 0" in line and "-1" in line
    assert not out.exists()


def test_the_library_rejects_a_negative_seed_too(tmp_path: Path) -> None:
    from telesurg.demo import run_demo
    from telesurg.reproduce import reproduce

    with pytest.raises(ValueError, match=r"seed must be an integer >= 0"):
        run_demo(tmp_path / "d", seed=-1)
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0"):
        reproduce(tmp_path / "r", seed=-1)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("flag", ["--amplitude-mm", "--duration-s"])
def test_a_demo_number_that_is_not_finite_names_its_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str
) -> None:
    out = tmp_path / "d"
    assert main(["demo", flag, "nan", "--out", str(out)]) == 2
    line = one_error_line(capsys, "demo")
    assert flag in line and "finite" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [
        ("--duration-s", "1e7", r"--duration-s must be in [0.02, 3600] s"),
        ("--duration-s", "1e-6", r"--duration-s must be in [0.02, 3600] s"),
        ("--duration-s", "0", r"--duration-s must be in"),
        ("--amplitude-mm", "1e300", r"--amplitude-mm must be within +-1000 mm"),
        ("--amplitude-mm", "-1001", r"got -1001"),
    ],
)
def test_a_demo_number_out_of_range_names_its_flag_and_unit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str, says: str
) -> None:
    """Before any step: an hour-long demo at most (1e7 s ran out of memory writing
    nothing), at least two control periods (1e-6 s was gymnasium's "Expect the
    max_episode_steps to be positive"), and a step within the reference's +-1 m, said
    in the flag's own mm (it was "Step.amplitude_m must be in [-1.0, 1.0] m")."""
    out = tmp_path / "d"
    assert main(["demo", flag, value, "--out", str(out)]) == 2
    assert says in one_error_line(capsys, "demo")
    assert not out.exists()


@pytest.mark.parametrize(
    "argv",
    [
        ["diagnose", "{data}", "--json", ""],
        ["diagnose", "{data}", "--report", " "],
        ["train", "--algo", "ppo", "--out", "{tmp}/run", "--export", ""],
    ],
)
def test_an_empty_output_path_is_refused_not_skipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    """An empty ``--json``, ``--report`` or ``--export`` was taken as "not given": the
    command ran and wrote nothing there. Now it is refused before any work."""
    data = tmp_path / "rec.csv"
    data.write_text("t,u,x\n0,0,0\n0.001,0,0\n")
    argv = [a.format(data=data, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    line = one_error_line(capsys, argv[0])
    assert "must not be empty" in line and argv[-2] in line
    assert not (tmp_path / "run").exists()


def test_validating_on_the_fitted_file_itself_is_warned_about(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import telesurg_ident.diagnose

    def stop(self: object, *args: object, **kwargs: object) -> None:
        raise ValueError("stopped before the fit")

    monkeypatch.setattr(telesurg_ident.diagnose.Diagnoser, "fit", stop)
    t = np.arange(3000) * 1e-3
    rows = [f"{a},{6.0 * np.sign(np.cos(4 * np.pi * a))},{0.01 * np.sin(4 * np.pi * a)}" for a in t]
    data = tmp_path / "rec.csv"
    data.write_text("t,u,x\n" + "\n".join(rows) + "\n")
    assert main(["diagnose", str(data), "--validate", str(data)]) == 2
    err = capsys.readouterr().err
    assert "is DATA itself" in err and "stopped before the fit" in err


def test_a_bad_validation_file_names_the_flag(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t = np.arange(3000) * 1e-3
    rows = [f"{a},{6.0 * np.sign(np.cos(4 * np.pi * a))},{0.01 * np.sin(4 * np.pi * a)}" for a in t]
    data = tmp_path / "rec.csv"
    data.write_text("t,u,x\n" + "\n".join(rows) + "\n")
    notes = tmp_path / "notes.txt"
    notes.write_text("hello\n")
    assert main(["diagnose", str(data), "--validate", str(notes)]) == 2
    line = one_error_line(capsys, "diagnose")
    assert line.count("--validate") == 1 and "notes.txt" in line and "missing column" in line


def test_usage_errors_are_one_line_too(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reproduce", "--step-cm", "5"]) == 2
    line = one_error_line(capsys, "reproduce")
    assert "--step-cm" in line and "--help" in line
    assert main(["demo", "--seed", "zero"]) == 2
    assert "'zero'" in one_error_line(capsys, "demo")
    assert main(["leaderboard", "--workers", "0"]) == 2
    assert ">= 1" in one_error_line(capsys, "leaderboard")


def test_debug_shows_the_traceback_before_or_after_the_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = ["--duration-s", "-1", "--out", str(tmp_path / "d")]
    for argv in (["--debug", "demo", *bad], ["demo", *bad, "--debug"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback (most recent call last)" in err and "--duration-s must be in" in err
    assert main(["demo", *bad]) == 2
    assert "Traceback" not in one_error_line(capsys, "demo")


def test_a_bug_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Only bad input is reduced to one line: an unexpected error is not hidden."""
    import telesurg.demo

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("a bug")

    monkeypatch.setattr(telesurg.demo, "run_demo", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["demo", "--out", str(tmp_path / "d")])


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--out", "{file}"],
        ["reproduce", "--out", "/proc/x"],
        ["train", "--algo", "ppo", "--out", "{file}"],
        ["train", "--algo", "ppo", "--out", "{tmp}/run", "--export", "/proc/x"],
        ["leaderboard", "--out", "{file}"],
    ],
)
def test_output_paths_are_checked_before_any_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    argv: list[str],
) -> None:
    import agents.train
    import telesurg.demo
    import telesurg.leaderboard
    import telesurg.reproduce

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the work started before the output path was checked")

    for module, name in (
        (telesurg.demo, "run_demo"),
        (telesurg.reproduce, "reproduce"),
        (agents.train, "train"),
        (telesurg.leaderboard, "run_leaderboard"),
    ):
        monkeypatch.setattr(module, name, no_work)
    existing = tmp_path / "a_file"
    existing.write_text("keep me")
    argv = [a.format(file=existing, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    line = one_error_line(capsys, argv[0])
    assert "--out" in line or "--export" in line
    assert existing.read_text() == "keep me"
    assert not (tmp_path / "run").exists()


def test_a_ray_address_is_checked_before_the_leaderboard_makes_anything(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ray address nothing answers at, a malformed one, or any address without Ray
    installed: one line before ``--out`` is made or a cell runs (Ray itself retried a
    dead address for minutes, after the 145 cells were set up)."""
    import importlib.util
    import socket

    import telesurg.leaderboard

    def no_work(*args: object, **kwargs: object) -> None:
        raise AssertionError("the leaderboard started before the Ray address was checked")

    monkeypatch.setattr(telesurg.leaderboard, "run_leaderboard", no_work)
    with socket.socket() as s:  # a port that was free a moment ago: nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "board"
    found = importlib.util.find_spec
    have_ray = found("ray") is not None
    cases = [("bogus:port", "expected local, auto, HOST:PORT")]
    if have_ray:
        cases.append((f"127.0.0.1:{port}", f"no Ray head answers at 127.0.0.1:{port}"))
    for address, says in cases:
        assert main(["leaderboard", "--out", str(out), "--ray-address", address]) == 2
        assert says in one_error_line(capsys, "leaderboard")
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else found(name, *a)
    )
    assert main(["leaderboard", "--out", str(out), "--ray-address", "local"]) == 2
    assert "needs Ray, which is not installed" in one_error_line(capsys, "leaderboard")
    assert not out.exists()


def test_diagnose_outputs_and_binary_files_fail_before_the_fit(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from telesurg_ident.diagnose import Diagnoser
    from telesurg_ident.generator import make_case

    def no_fit(*args: object, **kwargs: object) -> None:
        raise AssertionError("the fit started")

    monkeypatch.setattr(Diagnoser, "fit", no_fit)
    rec = make_case(12, effect=None, encoder="paper", duration_s=3.0).recording
    csv_path = rec.to_csv(tmp_path / "r.csv")
    report_onto = tmp_path / "existing.md"
    report_onto.write_text("keep me")
    data = csv_path.read_text()
    for flags, named in (
        (["--json", "/proc/x.json"], "--json /proc/x.json"),
        (["--json", str(tmp_path)], "is a folder"),
        (["--report", str(report_onto)], "--report"),
        # The recording itself is not an output.
        (["--json", str(csv_path)], "is the DATA file: it would overwrite it"),
        (["--validate", str(csv_path), "--json", str(csv_path)], "is the DATA file"),
        # Gains that no loop has: a unit slip or a typo, said before the fit.
        (["--kp", "inf", "--ki", "150"], "--kp must be a gain in [0, 100000]"),
        (["--kp", "55", "--ki", "1e300"], "--ki must be a gain in [0, 1000000]"),
        # A negative number is the option's value, whatever its notation (argparse
        # alone reads "-inf" and "-1e3" as unknown options: "expected one argument").
        (["--kp", "-inf", "--ki", "150"], "--kp must be a gain in [0, 100000], got -inf"),
        (["--kp", "55", "--ki", "-1e3"], "--ki must be a gain in [0, 1000000], got -1000"),
        (["--kp", "-5", "--ki", "150"], "--kp must be a gain in [0, 100000], got -5"),
    ):
        assert main(["diagnose", str(csv_path), *flags]) == 2
        assert named in one_error_line(capsys, "diagnose")
    assert report_onto.read_text() == "keep me"
    assert csv_path.read_text() == data
    assert main(["diagnose", str(tmp_path)]) == 2
    assert "is a folder, not a recording" in one_error_line(capsys, "diagnose")
    binary = tmp_path / "b.csv"
    binary.write_bytes(bytes(range(256)) * 8)
    assert main(["diagnose", str(binary)]) == 2
    assert "b.csv: not a text CSV file" in one_error_line(capsys, "diagnose")
    mat = tmp_path / "b.mat"
    mat.write_bytes(bytes(range(256)) * 8)
    assert main(["diagnose", str(mat)]) == 2
    assert "b.mat: not a readable MATLAB file" in one_error_line(capsys, "diagnose")


def garbage_policy_agent(root: Path) -> Path:
    """A copy of a committed agent whose ``policy.pth`` inside ``model.zip`` is garbage."""
    src = AGENT_DIR / "ppo_L250"
    dest = root / "bad"
    dest.mkdir(parents=True)
    shutil.copy2(src / "agent.json", dest / "agent.json")
    with zipfile.ZipFile(src / "model.zip") as zin, zipfile.ZipFile(dest / "model.zip", "w") as z:
        for item in zin.infolist():
            data = b"garbage " * 64 if item.filename == "policy.pth" else zin.read(item)
            z.writestr(item, data)
    return dest


def test_a_garbage_policy_in_an_agent_zip_is_one_line_naming_the_zip(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = garbage_policy_agent(tmp_path / "agents")
    out = tmp_path / "board"
    argv = ["leaderboard", "--agent-dir", str(bad.parent), "--controller", "agent:bad"]
    assert main([*argv, "--out", str(out)]) == 2
    line = one_error_line(capsys, "leaderboard")
    assert f"{bad / 'model.zip'}: cannot be loaded" in line and "policy.pth" in line
    assert not out.exists()


def test_leaderboard_lists_the_agents_of_agent_dir(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbage_policy_agent(tmp_path / "agents")
    assert main(["leaderboard", "--list", "--agent-dir", str(tmp_path / "agents")]) == 0
    listed = capsys.readouterr().out.split()
    assert "agent:bad" in listed and "paper_pi" in listed
    assert not any(n.startswith("agent:ppo") for n in listed)
    assert main(["leaderboard", "--list", "--agent-dir", str(tmp_path / "none")]) == 2
    assert "no such folder" in one_error_line(capsys, "leaderboard")
    (tmp_path / "a_file").write_text("")
    assert main(["leaderboard", "--list", "--agent-dir", str(tmp_path / "a_file")]) == 2
    assert "a file, not a folder" in one_error_line(capsys, "leaderboard")


def test_a_step_outside_the_travel_warns_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from telesurg_env.params import paper_axis

    z = paper_axis("z")
    out = tmp_path / "d"
    argv = ["demo", "--duration-s", "0.3", "--out", str(out)]
    assert main([*argv, "--amplitude-mm", "500"]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warned) == 1 and warned[0].startswith("telesurg demo: warning: a 500 mm step")
    assert f"({z.travel_min_m * 1e3:g} to {z.travel_max_m * 1e3:g} mm" in warned[0]
    assert (out / "demo_step_response.csv").is_file()  # a warning, not an error
    assert main([*argv, "--amplitude-mm", "50"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_the_travel_limit_comes_from_the_axis_params(tmp_path: Path) -> None:
    """Not a literal 200 mm: an axis with a shorter travel warns sooner."""
    from dataclasses import replace

    from telesurg.demo import run_demo
    from telesurg_env.params import paper_axis

    short = replace(paper_axis("z"), travel_min_m=-0.04, travel_max_m=0.04, home_switch_m=-0.03)
    with pytest.warns(UserWarning, match=r"outside the z axis's travel \(-40 to 40 mm"):
        run_demo(tmp_path, amplitude_m=0.05, duration_s=0.1, params=short)


def test_a_garbage_policy_is_one_line_from_the_library_too(tmp_path: Path) -> None:
    import gymnasium as gym

    from agents.policy import AgentLoadError, load_agent
    from telesurg.leaderboard import Scenario

    bad = garbage_policy_agent(tmp_path)
    env = gym.make("TeleSurg/LeadScrew-v0", **Scenario(0, True, "surgeon").env_kwargs())
    with pytest.raises(AgentLoadError) as err:
        load_agent(bad, env)
    message = str(err.value)
    assert "\n" not in message and "weights_only" not in message  # not torch's advice
    assert message.startswith(f"{bad / 'model.zip'}: cannot be loaded: its policy.pth")


def test_a_binary_config_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    binary = tmp_path / "ppo.yml"
    binary.write_bytes(bytes(range(256)) * 4)
    argv = ["train", "--algo", "ppo", "--config", str(binary), "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    assert f"{binary}: not a text (UTF-8) YAML file" in one_error_line(capsys, "train")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("flags", "names"),
    [
        (["--step-mm", "-5"], "--step-mm"),
        (["--variants", ""], "--variants"),
        (["--variants", ","], "--variants"),
    ],
)
def test_reproduce_flags_are_checked_by_their_own_names(
    flags: list[str], names: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An empty variant list is an error, not "all" (a new user started the full run by
    it), and the step amplitude is checked as the flag a user typed, in mm."""
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and names in err[0]
    assert not out.exists()


def test_a_missing_agent_is_an_error_before_any_cell(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "board"
    argv = ["leaderboard", "--agent", str(tmp_path / "none.zip"), "--out", str(out)]
    assert main(argv) == 2
    line = one_error_line(capsys, "leaderboard")
    assert "--agent" in line and "none.zip" in line
    assert not out.exists()


def test_an_agent_that_does_not_load_is_an_error_before_any_cell(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An agent asked for by name that exists but is not a model (a new user's text
    file) stops the board before any cell, naming the flag and the file."""
    text = tmp_path / "notes.txt"
    text.write_text("not a model")
    out = tmp_path / "board"
    assert main(["leaderboard", "--agent", str(text), "--out", str(out)]) == 2
    line = one_error_line(capsys, "leaderboard")
    assert "--agent" in line and "notes.txt" in line
    assert not out.exists()


@pytest.mark.parametrize("value", ["axis=[1", "dt=: :", "dt=!!python/object:os.system"])
@pytest.mark.parametrize("command", ["train", "tune"])
def test_an_env_kwarg_that_is_not_yaml_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str, value: str
) -> None:
    if command == "train":
        argv = ["train", "--algo", "ppo", "--out", str(tmp_path / "out")]
    else:
        storage = f"sqlite:///{tmp_path / 'study.db'}"
        argv = ["tune", "--algo", "ppo", "--trials", "1", "--study-name", "s"]
        argv += ["--storage", storage]
    assert main([*argv, "--env-kwarg", value]) == 2
    line = one_error_line(capsys, command)
    assert "--env-kwarg" in line and "YAML" in line and value in line
    assert not any(tmp_path.iterdir())


def test_leaderboard_latencies_flag(capsys: pytest.CaptureFixture[str]) -> None:
    """--latencies picks the grid's latencies among those the predictors were fitted for
    (argparse's own one-line usage error otherwise)."""
    assert main(["leaderboard", "--latencies", "300"]) == 2
    err = capsys.readouterr().err
    assert "--latencies" in err and "300" in err
    assert main(["leaderboard", "--help"]) == 0
    assert "--latencies" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("flag", "value"),
    [
        ("--seeds", "0"),
        ("--seeds", "1001"),
        ("--duration-s", "-1"),
        # inf overflowed in every cell and wrote an empty board with status 0; 1e300
        # ran for minutes.
        ("--duration-s", "inf"),
        ("--duration-s", "1e300"),
        ("--duration-s", "nan"),
        ("--duration-s", "3601"),
    ],
)
def test_leaderboard_numbers_are_checked_under_their_flags(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str
) -> None:
    out = tmp_path / "board"
    assert main(["leaderboard", flag, value, "--out", str(out)]) == 2
    assert flag in one_error_line(capsys, "leaderboard")
    assert not out.exists()


@pytest.mark.parametrize(
    ("value", "parsed"),
    [("1e-1", 0.1), ("3e5", 300000.0), ("-2.5E+3", -2500.0), ("[1e-1, 2]", [0.1, 2])],
)
def test_an_env_kwarg_in_plain_scientific_notation_is_a_number(value: str, parsed: object) -> None:
    """PyYAML reads YAML 1.1, whose floats need a dot: ``1e-1`` was the string '1e-1',
    and ``--env-kwarg command_latency_s=1e-1`` was refused as not a number."""
    from telesurg.cli import _parse_env_kwargs

    assert _parse_env_kwargs([f"k={value}"]) == {"k": parsed}
    # A quoted value stays a string.
    assert _parse_env_kwargs(['k="1e-1"']) == {"k": "1e-1"}


def test_train_takes_a_latency_in_scientific_notation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Past the env kwargs' check (which refused '1e-1' as not a number of seconds): the
    next error is the one planted after it, an --out that is a file."""
    out = tmp_path / "a_file"
    out.write_text("keep")
    argv = ["train", "--algo", "ppo", "--out", str(out), "--env-kwarg", "command_latency_s=1e-1"]
    assert main(argv) == 2
    line = one_error_line(capsys, "train")
    assert "command_latency_s" not in line and "--out" in line
    assert out.read_text() == "keep"


def test_diagnose_help_states_the_thresholds_the_verdict_uses(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``diagnose --help`` quotes the held-out gain and the interval an effect needs; the
    parser is built without importing the identification (its help must stay fast), so
    the numbers are written out there and held here to the settings."""
    from telesurg_ident.select import Settings

    assert main(["diagnose", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    s = Settings()
    assert f"error by {100 * s.min_gain:g} % with a {100 * s.confidence:g} %" in text
