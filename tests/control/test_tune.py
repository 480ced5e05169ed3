"""``telesurg tune``: an Optuna study in SQLite, resumed to more trials; the sampler's
spaces; the pruner's callback; the storage's and the Ray address's error paths."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")

from telesurg.cli import main  # noqa: E402
from telesurg.tune import TuneSettings, sample_hyperparams  # noqa: E402

BASE = ["tune", "--algo", "ppo", "--trials", "1", "--study-name", "s"]
TINY = [
    "--steps",
    "64",
    "--n-envs",
    "1",
    "--n-evaluations",
    "1",
    "--n-eval-episodes",
    "1",
    "--n-startup-trials",
    "1",
    "--env-kwarg",
    "episode_s=0.3",
    "--env-kwarg",
    "ref_history=2",
    "--no-progress",
]


def test_a_study_is_stored_and_resumed(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "tune.db"
    args = ["tune", "--algo", "ppo", "--study-name", "s", "--storage", f"sqlite:///{db}", *TINY]
    assert main([*args, "--trials", "2"]) == 0
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{db}")
    assert len(study.trials) == 2
    first = [t.params for t in study.trials]
    assert all(t.state.name in ("COMPLETE", "PRUNED") for t in study.trials)
    assert all(t.user_attrs["n_timesteps"] == 64 for t in study.trials)
    assert all(t.user_attrs["hyperparams"]["n_steps"] == 64 for t in study.trials)
    assert "best: trial" in capsys.readouterr().out
    # Re-running continues the study: the same two trials, plus one.
    assert main([*args, "--trials", "3"]) == 0
    study = optuna.load_study(study_name="s", storage=f"sqlite:///{db}")
    assert len(study.trials) == 3 and [t.params for t in study.trials[:2]] == first
    # A study that holds its trials already runs none.
    assert main([*args, "--trials", "3"]) == 0
    assert len(optuna.load_study(study_name="s", storage=f"sqlite:///{db}").trials) == 3


def test_the_help_names_the_flags(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", "--help"]) == 0
    out = capsys.readouterr().out
    for flag in ("--algo", "--trials", "--study-name", "--storage", "--ray-address"):
        assert flag in out


def test_ray_address_without_ray_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    db = tmp_path / "t.db"
    code = main([*BASE, "--storage", f"sqlite:///{db}", "--ray-address", "local", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "--ray-address local needs Ray" in err[0] and not db.exists()


def test_bad_storage_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main([*BASE, "--storage", f"sqlite:///{tmp_path}/no/such/dir/t.db", *TINY])
    assert code == 2 and "does not exist" in capsys.readouterr().err


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux's /proc")
def test_a_storage_where_no_file_can_be_made_is_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """/proc passes a folder's permission bits for root, but no file can be made in it
    (sqlalchemy's traceback, 128 lines, before this was checked)."""
    code = main([*BASE, "--storage", "sqlite:////proc/telesurg-tune.db", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "cannot create /proc/telesurg-tune.db" in err[0]


def test_a_storage_that_is_not_a_database_is_one_line_and_left_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    notes = tmp_path / "notes.db"
    notes.write_text("not a database\n" * 100)
    code = main([*BASE, "--storage", f"sqlite:///{notes}", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "is not an SQLite database" in err[0]
    assert notes.read_text() == "not a database\n" * 100


def test_a_server_database_without_its_driver_names_the_driver(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A PostgreSQL or MySQL URL whose driver module does not import: one line naming
    the module and the pip package that provides it, before any trial (Optuna's own
    message was "Failed to import DB access module ... Please install appropriate
    one")."""
    for url, module, package in (
        ("postgresql+psycopg2://u@localhost/db", "psycopg2", "psycopg2-binary"),
        ("mysql+pymysql://u@localhost/db", "pymysql", "PyMySQL"),
    ):
        monkeypatch.setitem(sys.modules, module, None)  # `import module` fails
        code = main([*BASE, "--storage", url, *TINY])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert f"its database driver '{module}'" in err[0] and f"pip install {package}" in err[0]
    code = main([*BASE, "--storage", "nosuchdialect://u@h/db", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "not a database URL SQLAlchemy can open" in err[0]


def test_without_optuna_the_storage_check_names_optuna(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where Optuna is not installed (a wheel without the 'tune' extra), SQLAlchemy is
    missing too; the check named SQLAlchemy, not the cause."""
    import importlib.util

    from telesurg.preflight import check_storage

    real = importlib.util.find_spec
    for name in ("sqlalchemy", "sqlalchemy.engine", "sqlalchemy.exc"):
        monkeypatch.setitem(sys.modules, name, None)  # `import sqlalchemy...` fails
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a)
    )
    with pytest.raises(ValueError, match=r"^Optuna is not installed: pip install optuna"):
        check_storage("postgresql://u@localhost/db")
    monkeypatch.setattr(importlib.util, "find_spec", real)  # Optuna there, SQLAlchemy not
    with pytest.raises(ValueError, match="needs SQLAlchemy: pip install sqlalchemy"):
        check_storage("postgresql://u@localhost/db")


def test_a_ray_address_nothing_answers_at_is_one_line_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A HOST:PORT where nothing listens is refused with one line in well under Ray's
    own minutes of retrying, and no study is made; a malformed address says what
    would do."""
    import socket
    import time

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    db = tmp_path / "t.db"
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        start = time.perf_counter()
        code = main([*BASE, "--storage", f"sqlite:///{db}", "--ray-address", address, *TINY])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert f"no Ray head answers at 127.0.0.1:{port}" in err[0]
        assert time.perf_counter() - start < 10.0 and not db.exists()
    for address in ("head", "head:port", "head:0", ":6379"):
        code = main([*BASE, "--storage", f"sqlite:///{db}", "--ray-address", address, *TINY])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "expected local, auto, HOST:PORT" in err[0]


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "recurrentppo"])
def test_the_sampler_draws_valid_configs(algo: str) -> None:
    from agents.config import _ALGO_KEYS, _COMMON

    study = optuna.create_study()
    trial = study.ask()
    hp = sample_hyperparams(trial, algo, budget_per_env=100)
    pk = hp.pop("policy_kwargs")
    hp.pop("action_noise_sigma", None)
    assert set(hp) <= {**_COMMON, **_ALGO_KEYS[algo]}.keys()
    assert pk.net_arch in ((64, 64), (256, 256))
    if algo in ("ppo", "recurrentppo"):
        assert hp["n_steps"] <= 64 and hp["batch_size"] <= hp["n_steps"]
    else:
        assert hp["learning_starts"] <= 50
    assert (pk.lstm_hidden_size is not None) == (algo == "recurrentppo")
    with pytest.raises(ValueError, match="algo must be one of"):
        TuneSettings(algo="dqn")


@pytest.mark.slow
def test_trials_run_as_ray_tasks(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    import ray

    db = tmp_path / "r.db"
    args = ["tune", "--algo", "ppo", "--trials", "2", "--study-name", "r"]
    try:
        code = main(
            [
                *args,
                "--storage",
                f"sqlite:///{db}",
                "--ray-address",
                "local",
                "--workers",
                "2",
                *TINY,
            ]
        )
    finally:
        ray.shutdown()
    assert code == 0
    study = optuna.load_study(study_name="r", storage=f"sqlite:///{db}")
    assert len(study.trials) == 2


@pytest.mark.parametrize(
    ("storage", "says"),
    [
        ("sqlite:///:memory:", "an in-memory database keeps nothing"),
        ("sqlite://", "an in-memory database keeps nothing"),
    ],
)
def test_a_storage_that_keeps_nothing_is_refused(
    storage: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main([*BASE, "--storage", storage, *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and says in err[0]


def test_a_storage_that_is_a_folder_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main([*BASE, "--storage", f"sqlite:///{tmp_path}", *TINY])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "is a folder, not a database file" in err[0]


def test_tune_takes_debug_and_refuses_unknown_options_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Like every subcommand: an unknown option is a usage error naming tune (it was an
    AttributeError traceback), and --debug shows the traceback of a bad input."""
    db = f"sqlite:///{tmp_path}/t.db"
    code = main([*BASE, "--storage", db, "--bogus", *TINY])
    err = capsys.readouterr().err
    assert code == 2 and "telesurg tune: error: unrecognized arguments: --bogus" in err
    assert "Traceback" not in err
    code = main([*BASE, "--storage", "notaurl", "--debug", *TINY])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" in err and "--storage must be a database URL" in err


def test_a_study_continues_only_with_the_settings_it_was_made_with(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Another algorithm's hyperparameters fail in every trial of a stored study (it
    exited 0 with a traceback per trial), and another env's scores are not comparable:
    the first run stores its settings, a run with others is refused in one line before
    any trial, and the same settings continue it."""
    from telesurg.tune import TuneSettings, _study

    db = f"sqlite:///{tmp_path}/t.db"
    made = _study(db, "s", TuneSettings(algo="ppo", steps=100), create=True)
    assert made.user_attrs["settings"]["algo"] == "ppo"
    _study(db, "s", TuneSettings(algo="ppo", steps=100), create=True)  # the same: continues
    with pytest.raises(ValueError, match=r"was made with algo='ppo'; this run asks for algo='sac'"):
        _study(db, "s", TuneSettings(algo="sac", steps=100), create=True)
    code = main([*BASE[:2], "sac", *BASE[3:], "--storage", db, "--steps", "100"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "give another --study-name" in err[0]
    assert len(made.trials) == 0


def test_workers_without_a_local_ray_are_said_to_be_ignored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # (An env kwarg the env refuses stops the run after the warning, before any trial.)
    db = f"sqlite:///{tmp_path}/t.db"
    code = main([*BASE, "--storage", db, "--workers", "2", "--env-kwarg", "nosuchkey=1"])
    err = capsys.readouterr().err
    assert code == 2
    assert "warning: --workers 2 applies with --ray-address local only: ignored" in err
