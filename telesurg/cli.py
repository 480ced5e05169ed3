"""The ``telesurg`` command line.

Every subcommand has one error path: bad input (a value out of range, an unreadable or
unwritable file, a corrupt agent) ends in one line ``telesurg CMD: error: ...`` on stderr
and exit status 2, before any work is done or any file written; ``telesurg --debug CMD``
shows the traceback instead. Warnings (a request outside the arm's travel, say) are one
line ``telesurg CMD: warning: ...`` each. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import traceback
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn, TextIO

from telesurg_env.io import check_writable

__all__ = ["build_parser", "main"]


#: A value that reads as a negative number, so that ``--kp -inf`` or ``--kp -1e3`` is the
#: option's value (then refused by its range check, naming the range) and not taken
#: for an unknown option. Python 3.11's argparse knows only ``-5`` and ``-.5``, and
#: said "--kp: expected one argument" for those.
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.I)


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors on one line, like every other error of the CLI, and
    every negative number (``-1e3``, ``-inf``) read as a value."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # (argparse's own matcher, a private attribute: it decides whether "-x" is an
        # option or a value; no option of the CLI looks like a number.)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    """An argparse ``type``: an integer >= ``low``, the message saying what it is for."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low} ({what}), got {value}")
        return value

    return parse


_SEED = _int_at_least(0, "Gymnasium seeds are non-negative")


def _version() -> str:
    """The installed distribution's version (the source's when it is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("telesurg")
    except PackageNotFoundError:
        from telesurg_env import __version__

        return f"{__version__} (not installed)"


def _user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input, not a bug: ValueError (ConfigError,
    AgentLoadError, DataError derive from it), TypeError (an unknown env keyword),
    OSError (a file), and Gymnasium's own errors when Gymnasium is loaded."""
    errors: list[type[BaseException]] = [ValueError, TypeError, OSError]
    gym_error = sys.modules.get("gymnasium.error")
    if gym_error is not None:
        errors.append(gym_error.Error)
    return tuple(errors)


#: ``demo --duration-s``'s range (s): two 10 ms control periods, an hour (360 000 steps,
#: about a minute; 1e7 s ran out of memory before writing anything).
DEMO_DURATION_S = (0.02, 3600.0)
#: ``leaderboard --duration-s``'s range (s): over a second, an hour at most (``inf``
#: overflowed in every cell and wrote an empty board; 1e300 ran for minutes).
LEADERBOARD_DURATION_S = (1.0, 3600.0)
#: ``demo --amplitude-mm``'s bound: the step reference's own (+-1 m).
DEMO_AMPLITUDE_MM = 1000.0


def _demo(args: argparse.Namespace) -> int:
    from telesurg.demo import run_demo

    for flag, value in (("--amplitude-mm", args.amplitude_mm), ("--duration-s", args.duration_s)):
        if not math.isfinite(value):
            raise ValueError(f"{flag} must be a finite number, got {value!r}")
    if not DEMO_DURATION_S[0] <= args.duration_s <= DEMO_DURATION_S[1]:
        raise ValueError(
            f"--duration-s must be in [{DEMO_DURATION_S[0]:g}, {DEMO_DURATION_S[1]:g}] s "
            f"(at least two 10 ms control periods, an hour at most), got {args.duration_s:g}"
        )
    if not abs(args.amplitude_mm) <= DEMO_AMPLITUDE_MM:
        raise ValueError(
            f"--amplitude-mm must be within +-{DEMO_AMPLITUDE_MM:g} mm (the step reference's "
            f"range; a step beyond the axis's travel only warns), got {args.amplitude_mm:g}"
        )
    check_writable(args.out, "--out", directory=True)
    res = run_demo(
        Path(args.out),
        axis=args.axis,
        amplitude_m=args.amplitude_mm * 1e-3,
        duration_s=args.duration_s,
        seed=args.seed,
        encoder=args.encoder,
    )
    print(f"wrote {res.csv_path} and {res.png_path}")
    print(
        f"paper PI, {args.amplitude_mm:g} mm step on {args.axis}: final error "
        f"{res.final_error_m * 1e3:.2f} mm, peak electrical power {res.peak_power_w:.0f} W"
    )
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from telesurg.reproduce import reproduce

    if not 0 < args.step_mm <= 150:
        raise ValueError(
            f"--step-mm must be in (0, 150] mm (inside the travel), got {args.step_mm}"
        )
    if args.variants is not None and not args.variants.strip(" ,"):
        raise ValueError("--variants is empty; give comma-separated names, or leave it out for all")
    check_writable(args.out, "--out", directory=True)
    variants = args.variants.split(",") if args.variants else None
    res = reproduce(
        Path(args.out),
        step_m=args.step_mm * 1e-3,
        seed=args.seed,
        quick=args.quick,
        variants=variants,
    )
    print(res.markdown_path.read_text())
    print(
        f"wrote {res.csv_path}, {res.scores_path}, {res.markdown_path} and "
        f"{len(res.figures)} figures"
    )
    return 0


def _parse_env_kwargs(items: list[str]) -> dict:
    import yaml

    from agents.config import yaml_load

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--env-kwarg must be KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        if not key.strip():
            raise ValueError(f"--env-kwarg must be KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = yaml_load(value)
        except yaml.YAMLError as exc:
            # One line, the flag and the value named (the parser's own message spans
            # several lines with a caret).
            from agents.config import yaml_problem

            reason = yaml_problem(exc)
            raise ValueError(
                f"--env-kwarg {item!r}: the value is not valid YAML ({reason}); quote "
                "strings, e.g. axis=z, dt=0.01, effects=[coulomb_friction]"
            ) from None
    return out


def _train(args: argparse.Namespace) -> int:
    import json
    import shutil

    import yaml

    from agents.config import load_config
    from agents.train import train

    env_kwargs = _parse_env_kwargs(args.env_kwarg)
    cfg = load_config(
        args.algo,
        args.env,
        path=Path(args.config) if args.config else None,
        env_kwargs=env_kwargs,
        n_timesteps=args.steps,
    )
    # Validate the env kwargs before any training output is written.
    import gymnasium as gym

    gym.make(cfg.env_id, **cfg.env_kwargs).close()
    if args.batched:
        from agents.train import check_batched

        check_batched(cfg)
    check_writable(args.out, "--out", directory=True)
    if args.export is not None:
        check_writable(args.export, "--export", directory=True)
    model = train(
        cfg,
        seed=args.seed,
        out_dir=Path(args.out),
        eval_freq=args.eval_freq,
        checkpoint_freq=args.checkpoint_freq,
        progress_bar=not args.no_progress,
        batched=args.batched,
    )
    print(f"trained {cfg.algo} on {cfg.env_id}: {model}")
    if args.export is not None:
        dest = Path(args.export)
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy2(model, dest / "model.zip")
        shutil.copy2(model.parent / "agent.json", dest / "agent.json")
        (dest / "config.yml").write_text(
            yaml.safe_dump(json.loads(json.dumps(cfg.as_dict(), default=list)), sort_keys=True)
        )
        print(f"exported the agent, its config and command to {dest}")
    return 0


def _tune(args: argparse.Namespace) -> int:
    # The storage and the Ray address first: a wrong one fails in well under a second,
    # before SB3 and torch are imported.
    from telesurg.preflight import check_ray, check_storage

    check_storage(args.storage)
    check_ray(args.ray_address)
    from telesurg.tune import TuneSettings, run_tune, summary

    env_kwargs = _parse_env_kwargs(args.env_kwarg)
    settings = TuneSettings(
        algo=args.algo,
        env_id=args.env,
        steps=args.steps,
        n_evaluations=args.n_evaluations,
        n_eval_episodes=args.n_eval_episodes,
        n_envs=args.n_envs,
        seed=args.seed,
        n_startup_trials=args.n_startup_trials,
        env_kwargs=tuple(sorted(env_kwargs.items())),
    )
    if args.workers is not None and args.ray_address != "local":
        import warnings

        warnings.warn(
            f"--workers {args.workers} applies with --ray-address local only: ignored",
            UserWarning,
            stacklevel=1,
        )
    if env_kwargs:
        import gymnasium as gym

        from agents.config import load_config

        cfg = load_config(args.algo, args.env, env_kwargs=env_kwargs)
        gym.make(cfg.env_id, **cfg.env_kwargs).close()
    study = run_tune(
        settings,
        n_trials=args.trials,
        study_name=args.study_name,
        storage=args.storage,
        ray_address=args.ray_address,
        workers=args.workers,
        progress=not args.no_progress,
    )
    print(summary(study))
    return 0


def _leaderboard(args: argparse.Namespace) -> int:
    from telesurg.leaderboard import AGENT_DIR, available_controllers, run_leaderboard

    agent_dir = Path(args.agent_dir) if args.agent_dir else AGENT_DIR
    if not agent_dir.is_dir():
        what = "a file, not a folder" if agent_dir.exists() else "no such folder"
        raise ValueError(f"--agent-dir {agent_dir}: {what} (of agents, one folder each)")
    if args.list:
        print("\n".join(available_controllers(agent_dir)))
        return 0
    # The library's own checks, named by their flags here.
    if not 2 <= args.seeds <= 1000:
        raise ValueError(
            f"--seeds must be in [2, 1000] (a 95 % interval needs two), got {args.seeds}"
        )
    if not LEADERBOARD_DURATION_S[0] < args.duration_s <= LEADERBOARD_DURATION_S[1]:
        raise ValueError(
            f"--duration-s must be in ({LEADERBOARD_DURATION_S[0]:g}, "
            f"{LEADERBOARD_DURATION_S[1]:g}] s (an hour at most: every cell runs "
            f"--seeds episodes of it), got {args.duration_s:g}"
        )
    for a in args.agent:
        # An agent asked for by name is checked before any cell runs: missing, or not
        # loadable, is an error (a committed one that fails to load is skipped with a
        # warning, the board runs on).
        if not Path(a).exists():
            raise ValueError(
                f"--agent {a}: no such file or folder (a .zip, or a folder with model.zip)"
            )
    if args.agent:
        from telesurg.leaderboard import check_controllers

        _, skipped = check_controllers([], [Path(a) for a in args.agent], agent_dir=agent_dir)
        if skipped:
            reason = skipped[0].removeprefix("skipping agent ")
            raise ValueError(f"--agent {reason} (a .zip saved by stable-baselines3)")
    from telesurg.preflight import check_ray

    check_ray(args.ray_address)  # before --out is made: Ray retries a dead address for minutes
    check_writable(args.out, "--out", directory=True)
    path = run_leaderboard(
        Path(args.out),
        agent_dir=agent_dir,
        controllers=args.controller or None,
        agents=[Path(a) for a in args.agent],
        full=args.full,
        n_seeds=args.seeds,
        duration_s=args.duration_s,
        workers=args.workers,
        ray_address=args.ray_address,
        progress=not args.no_progress,
        floors=not args.no_floors,
        tracks=args.tracks or ("command",),
        references=args.references or None,
        latencies_ms=args.latencies or None,
    )
    print((path.parent / "leaderboard.md").read_text())
    print(f"wrote {path}, {path.parent / 'leaderboard.md'} and {path.parent / 'leaderboard.png'}")
    return 0


#: The largest PI gains ``--kp`` / ``--ki`` take: 1e5 V/m puts the 13.8 V supply on
#: 0.14 mm of error, stiffer than any loop on a 0.3125 mm encoder; 1e6 V/(m.s) winds it
#: up over 1 um in 10 ms. Beyond them a gain is a unit slip (um, mm) or a typo.
MAX_KP_V_M = 1e5
MAX_KI_V_M_S = 1e6


def _diagnose(args: argparse.Namespace) -> int:
    from telesurg_env.params import paper_axis
    from telesurg_ident.data import check_plausible, load_recording
    from telesurg_ident.diagnose import Diagnoser
    from telesurg_ident.report import summary, write_json, write_report

    # Every output is checked before any work: a fit of a minute must not end on an
    # unwritable path.
    if args.json is not None:
        check_writable(args.json, "--json", directory=False)
        for name, given in (("DATA", args.data), ("--validate", args.validate)):
            if (
                given
                and Path(given).exists()
                and Path(args.json).resolve() == Path(given).resolve()
            ):
                raise ValueError(f"--json {args.json} is the {name} file: it would overwrite it")
    if args.report is not None:
        check_writable(args.report, "--report", directory=True)
    axis = paper_axis(args.axis)
    rec = load_recording(args.data)
    val = None
    if args.validate is not None:
        from telesurg_ident.data import DataError

        if Path(args.validate).resolve() == Path(args.data).resolve():
            warnings.warn(
                f"--validate {args.validate} is DATA itself: the fit is judged on the "
                "data it was fitted to, so every held-out gain is optimistic",
                UserWarning,
                stacklevel=1,
            )

        try:
            val = load_recording(args.validate)
        except DataError as err:
            raise DataError(f"--validate: {err}") from None
    if not rec.meta.get("emps"):
        for r in (rec, val):
            if r is None:
                continue
            travel = (axis.travel_min_m, axis.travel_max_m)
            for w in check_plausible(r, supply_v=axis.supply_v, travel_m=travel):
                print(f"telesurg diagnose: warning: {r.name}: {w}", file=sys.stderr)
                # Said here, before any fitting: not again when the fit repeats the check.
                warnings.filterwarnings("ignore", message=re.escape(f"{r.name}: {w}"))
    if (args.kp is None) != (args.ki is None):
        raise ValueError("--kp and --ki go together (the recorded loop's PI gains)")
    if args.kp is not None:
        for name, gain, top in (("--kp", args.kp, MAX_KP_V_M), ("--ki", args.ki, MAX_KI_V_M_S)):
            if not 0 <= gain <= top:
                raise ValueError(f"{name} must be a gain in [0, {top:.0f}], got {gain!r}")
        if rec.ref is None:
            # The gains serve the loop law and the closed-loop re-simulation, both of which
            # need the reference the loop tracked.
            print(
                f"telesurg diagnose: warning: {rec.name}: --kp/--ki are not used: the record "
                "has no 'ref' column (the loop law needs the reference it tracked)",
                file=sys.stderr,
            )
        ctrl = {"kind": "pi", "kp_v_m": args.kp, "ki_v_m_s": args.ki}
        rec = replace(rec, controller=ctrl)
        val = None if val is None else replace(val, controller=ctrl)
    nominal = args.nominal or ("linear" if rec.meta.get("emps") else "paper")
    d = Diagnoser(nominal, base_params=axis, input_model=args.input_model).fit(rec, validation=val)
    report = d.report()
    print(summary(d, report))
    if args.json is not None:
        write_json(Path(args.json), report)
        print(f"wrote {args.json}")
    if args.report is not None:
        paths = write_report(d, report, Path(args.report))
        print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also documents every option in ``--help``)."""
    from agents.config import ALGOS
    from telesurg.scenarios import LATENCIES_MS, REFERENCES, TRACKS

    p = _Parser(
        prog="telesurg",
        description="TeleSurg: a Gymnasium testbed of the low-cost telesurgery arm of "
        "Dinger et al. (2012). Bad input ends in one line 'error: ...' and exit status 2.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    debug_help = "show the traceback of an error, not only its one-line message"
    p.add_argument("--debug", action="store_true", help=debug_help)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser(
        "demo",
        help="simulate the paper's PI step response; write a CSV and a PNG plot",
        description="Simulate the paper's PI controller (Kp=55 V/m, Ki=150 V/(m.s)) "
        "tracking a step of the surgeon's hand on one axis of the simulated arm, through "
        "the IR camera, and write DIR/demo_step_response.csv and .png.",
    )
    d.add_argument("--out", default="results/demo", help="output folder (default: %(default)s)")
    d.add_argument("--axis", choices=("x", "y", "z"), default="z", help="axis (default: z)")
    d.add_argument(
        "--amplitude-mm",
        type=float,
        default=50.0,
        help="step amplitude in mm, within +-1000 (beyond the axis's travel it warns); the "
        "paper does not state its own (default: 50)",
    )
    d.add_argument(
        "--duration-s",
        type=float,
        default=5.0,
        help="simulated time, 0.02-3600 s (default: 5 s)",
    )
    d.add_argument(
        "--seed", type=_SEED, default=0, help="seed of the IR camera noise, >= 0 (default: 0)"
    )
    d.add_argument(
        "--encoder",
        choices=("single_channel", "quadrature"),
        default="single_channel",
        help="the paper's single-channel encoder (default) or a quadrature one",
    )
    d.set_defaults(func=_demo)
    r = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Tables 1 and 2 with its PI on the simulated arm",
        description="Treat the paper's Tables 1 and 2 as data: run the paper's PI under "
        "model variants (nominal, calibrated gain, coasting driver, fast-decay bridge, "
        "Coulomb friction, encoder chatter, current limit, combinations) through the "
        "paper's step, sine and drift protocols "
        "on each simulated axis; fit each variant on one table and score it on the other. "
        "Writes DIR/reproduction.csv (figure, axis, paper, simulation, difference_pct, "
        "hit_end_stop, one column per variant), DIR/scores.csv, DIR/reproduction.md and "
        "the plots (docs/reproduction.md explains them).",
    )
    r.add_argument(
        "--out", default="results/reproduce", help="output folder (default: %(default)s)"
    )
    r.add_argument(
        "--step-mm",
        type=float,
        default=50.0,
        help="step amplitude in mm of the uncalibrated rows, in (0, 150] (inside the travel); "
        "the paper does not state its own, the calibrations fit it (default: 50)",
    )
    r.add_argument("--seed", type=_SEED, default=0, help="first env seed, >= 0 (default: 0)")
    r.add_argument(
        "--quick",
        action="store_true",
        help="fewer seeds and a coarser calibration (a smoke test, not the results)",
    )
    r.add_argument(
        "--variants",
        default=None,
        metavar="NAMES",
        help="comma-separated model variants (default: all; nominal is always run)",
    )
    r.set_defaults(func=_reproduce)
    t = sub.add_parser(
        "train",
        help="train a stable-baselines3 agent (PPO, SAC, TD3, RecurrentPPO; residual on a "
        "classic controller)",
        description="Train an agent with the hyperparameters of configs/<algo>.yml (RL Zoo "
        "layout) on a TeleSurg env. Writes checkpoints, CSV and TensorBoard logs and held-out "
        "evaluations to --out; started again with the same --out it resumes from the last "
        "checkpoint. --export copies the final model, its agent.json (with this command) and "
        "its config to a folder (e.g. agents/trained/NAME) for the leaderboard.",
    )
    t.add_argument(
        "--algo",
        required=True,
        choices=ALGOS,
        help="algorithm (recurrentppo: sb3-contrib's RecurrentPPO, an LSTM policy)",
    )
    t.add_argument("--env", default="TeleSurg/LeadScrew-v0", help="env id (default: %(default)s)")
    t.add_argument(
        "--env-kwarg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env keyword argument, VALUE parsed as YAML (repeatable), e.g. command_latency_s=0.25",
    )
    t.add_argument("--seed", type=_SEED, default=0, help="training seed, >= 0 (default: 0)")
    t.add_argument(
        "--steps",
        type=_int_at_least(1, "env steps"),
        default=None,
        help="total env steps (default: the config's n_timesteps), rounded up to whole "
        "rollouts with a warning; agent.json records the steps really trained",
    )
    t.add_argument("--config", default=None, help="YAML file instead of configs/<algo>.yml")
    t.add_argument("--out", required=True, help="run folder (checkpoints, logs, evaluations)")
    t.add_argument("--export", default=None, help="folder to copy the trained agent to")
    t.add_argument(
        "--eval-freq",
        type=_int_at_least(1, "steps between evaluations"),
        default=5000,
        help="steps between held-out evaluations, rounded up to whole rollouts (PPO: "
        "n_steps x n_envs) so each one follows an update; every evaluation uses the same "
        "held-out seeds, and the final policy is always evaluated (default: 5000)",
    )
    t.add_argument(
        "--checkpoint-freq",
        type=_int_at_least(1, "steps between checkpoints"),
        default=10000,
        help="steps between checkpoints, rounded up to whole rollouts (default: 10000)",
    )
    t.add_argument(
        "--batched",
        action="store_true",
        help="train on the batched env (agents.vec_env.TeleSurgVecEnv: the config's n_envs "
        "copies stepped in one compiled call) instead of n_envs single envs; the same "
        "episodes, copy i seeded seed + i. TeleSurg/LeadScrew-v0 only, no residual agent",
    )
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=_train)
    tu = sub.add_parser(
        "tune",
        help="tune an algorithm's hyperparameters with Optuna (resumable study in a database)",
        description="Hyperparameter search the RL Zoo way: each trial draws the usual "
        "hyperparameters of --algo, trains --steps env steps of configs/<algo>.yml and is "
        "scored by its best evaluation on the fixed held-out seeds (10000 + --seed); a "
        "median pruner stops trials below the median. The study is stored in --storage: "
        "re-running the same command continues it until it holds --trials finished "
        "trials. --ray-address runs the trials as Ray tasks. See docs/training.md.",
    )
    tu.add_argument("--algo", required=True, choices=ALGOS, help="algorithm")
    tu.add_argument(
        "--trials",
        type=_int_at_least(1, "finished trials the study should hold"),
        required=True,
        help="finished (complete or pruned) trials the study should hold",
    )
    tu.add_argument("--study-name", required=True, help="the study's name in --storage")
    tu.add_argument(
        "--storage",
        required=True,
        help="Optuna storage URL, e.g. sqlite:///runs/tune.db (created if missing)",
    )
    tu.add_argument("--env", default="TeleSurg/LeadScrew-v0", help="env id (default: %(default)s)")
    tu.add_argument(
        "--steps",
        type=_int_at_least(1, "env steps per trial"),
        default=20_000,
        help="env steps per trial, rounded up to whole rollouts (default: %(default)s)",
    )
    tu.add_argument(
        "--n-evaluations",
        type=_int_at_least(1, "evaluations per trial"),
        default=4,
        help="evaluations per trial, the pruner's steps (default: %(default)s)",
    )
    tu.add_argument(
        "--n-eval-episodes",
        type=_int_at_least(1, "episodes per evaluation"),
        default=3,
        help="episodes per evaluation (default: %(default)s)",
    )
    tu.add_argument(
        "--n-envs",
        type=_int_at_least(1, "parallel training envs"),
        default=None,
        help="parallel training envs per trial (default: the config's)",
    )
    tu.add_argument(
        "--seed", type=_SEED, default=0, help="training seed of every trial, >= 0 (default: 0)"
    )
    tu.add_argument(
        "--n-startup-trials",
        type=_int_at_least(0, "random trials before TPE and pruning"),
        default=5,
        help="trials drawn at random and never pruned before TPE and the pruner start "
        "(default: %(default)s)",
    )
    tu.add_argument(
        "--env-kwarg",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env keyword argument of every trial, VALUE parsed as YAML (repeatable), e.g. "
        "command_latency_s=0.25",
    )
    tu.add_argument(
        "--ray-address",
        default=None,
        help="run the trials as Ray tasks on this cluster: HOST:PORT or ray://HOST:PORT "
        "(tried first: nothing answering is an error), 'auto' (Ray finds it) or 'local' "
        "(starts one here); needs the 'ray' extra, and a storage every worker reaches",
    )
    tu.add_argument(
        "--workers",
        type=_int_at_least(1, "CPUs of a local Ray instance"),
        default=None,
        help="with --ray-address local: CPUs of the local instance (default: all)",
    )
    tu.add_argument("--no-progress", action="store_true", help="no progress bar")
    tu.set_defaults(func=_tune)
    lb = sub.add_parser(
        "leaderboard",
        help="score every controller and trained agent over the scenario grid",
        description="Run every controller (classic and trained agents in agents/trained) over "
        "command latency 0/100/250/500 ms x IR noise x reference, on held-out evaluation "
        "seeds, in parallel. Writes DIR/leaderboard.csv atomically after each cell (a rerun "
        "skips finished cells), DIR/leaderboard.md and DIR/leaderboard.png. The quick default "
        "grid uses IR noise on and the step and surgeon references; --full adds IR noise off "
        "and the sine and triangle references. Add your own with --controller "
        "MODULE:FACTORY or --agent PATH; one that fails to load is skipped with a warning.",
    )
    lb.add_argument(
        "--out", default="results/leaderboard", help="output folder (default: %(default)s)"
    )
    lb.add_argument(
        "--full", action="store_true", help="the full grid (4 latencies x 2 noise x 5 references)"
    )
    lb.add_argument(
        "--controller",
        action="append",
        default=[],
        metavar="NAME|MODULE:FACTORY",
        help="only these controllers (repeatable; see --list), or your own: MODULE:FACTORY, "
        "where FACTORY(env) returns an object with SB3's predict(obs, state, episode_start, "
        "deterministic) and MODULE is importable from the current folder or PYTHONPATH; "
        "default: all classic controllers and committed agents",
    )
    lb.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="PATH",
        help="an agent to add (repeatable): a stable-baselines3 .zip, or a folder with "
        "model.zip, with an optional agent.json beside it (see docs/leaderboard.md); it runs "
        "beside the --controller ones (default: all). One that is missing or does not load "
        "is an error before any cell runs",
    )
    lb.add_argument("--list", action="store_true", help="list the available controllers and exit")
    lb.add_argument(
        "--agent-dir",
        default=None,
        help="folder of trained agents, one sub-folder each (agent.json, model.zip); default: "
        "the committed agents installed with the package",
    )
    lb.add_argument(
        "--seeds", type=int, default=5, help="evaluation seeds per cell, 2-1000 (default: 5)"
    )
    lb.add_argument(
        "--duration-s",
        type=float,
        default=10.0,
        help="episode length, over 1 s and at most 3600 s (default: 10 s)",
    )
    lb.add_argument(
        "--workers",
        type=_int_at_least(1, "parallel processes"),
        default=None,
        help="parallel processes (default: all cores)",
    )
    lb.add_argument(
        "--ray-address",
        default=None,
        help="run the cells on a Ray cluster: HOST:PORT or ray://HOST:PORT (tried first: "
        "nothing answering is an error), 'auto' (Ray finds it) or 'local' (starts one "
        "here); needs the 'ray' extra",
    )
    lb.add_argument(
        "--tracks",
        nargs="+",
        choices=tuple(TRACKS),
        default=None,
        metavar="TRACK",
        help="tracks to run: command (default: latency on the command channel only), "
        "loop_latency (30 ms actuation + 20 ms sensor latency inside the loop), "
        "random_plant (a plant drawn per episode: D/mass/deadzone mismatch and a library "
        "effect), ir_outliers (2 %% of IR frames on a stray source)",
    )
    lb.add_argument(
        "--references",
        nargs="+",
        choices=REFERENCES,
        default=None,
        metavar="REF",
        help=f"references of the grid, among {', '.join(REFERENCES)} (default: step and "
        "surgeon; --full: all)",
    )
    lb.add_argument(
        "--latencies",
        nargs="+",
        type=int,
        choices=LATENCIES_MS,
        default=None,
        metavar="MS",
        help=f"command latencies of the grid in ms, among {', '.join(map(str, LATENCIES_MS))} "
        "(the ones the predictors were fitted for; default: all)",
    )
    lb.add_argument(
        "--no-floors",
        action="store_true",
        help="leave out the floor rows (floor:oracle, floor:prediction, floor:hold) of the "
        "surgeon-type scenarios",
    )
    lb.add_argument("--no-progress", action="store_true", help="no progress bar")
    lb.set_defaults(func=_leaderboard)
    dg = sub.add_parser(
        "diagnose",
        help="what the simulation gets wrong about a recording, why, and the gain of fixing it",
        description="Fit the nominal model to a recording of one axis (CSV with t in s, u in "
        "V, x in m and optional ref in m; or an EMPS .mat file), fit every candidate physical "
        "effect the data can decide, judge each by the simulator's own motion against held-out "
        "data (the last 30 % of each of 10 cycles of the record, or --validate), and report "
        "the best one only if it lowers that held-out (absolute) error by 2 % with a 95 % "
        "block-bootstrap interval over held-out segments "
        "above zero and no parameter at the edge of its search range. Effects the data cannot "
        "decide are listed with the reason. The input u[k] is taken as held over [t_k, t_k+1). "
        "Unit errors (t in ms, u in mV, x in mm, absurd cells) stop before any fitting.",
    )
    dg.add_argument("data", help="the recording (.csv or EMPS .mat)")
    dg.add_argument(
        "--axis",
        choices=("x", "y", "z"),
        default="z",
        help="axis whose motor constants, supply and travel to assume (default: z)",
    )
    dg.add_argument(
        "--validate",
        default=None,
        help="a second recording held out whole for judging (default: the last 30 %% of "
        "each of 10 cycles of the record, interleaved with the fitted data)",
    )
    dg.add_argument(
        "--nominal",
        choices=("paper", "linear"),
        default=None,
        help="nominal structure: the paper's model (default) or linear inertia + viscous + offset "
        "(default for EMPS files)",
    )
    dg.add_argument(
        "--kp",
        type=float,
        default=None,
        help="proportional gain (V/m, 0-1e5) of the PI that recorded the data, with --ki; "
        "used only with a 'ref' column: --input-model's loop law then takes these gains "
        "instead of fitting them, and the held-out data are also re-simulated in closed loop",
    )
    dg.add_argument(
        "--ki",
        type=float,
        default=None,
        help="integral gain (V/(m.s), 0-1e6) of that PI (with --kp)",
    )
    dg.add_argument(
        "--input-model",
        choices=("auto", "recorded", "loop_law"),
        default="auto",
        help="how the recorded input u is treated: 'auto' (default) replaces it by the output "
        "of the PI law u = Kp (ref - x) + Ki int(ref - x) fitted to it, when the recording has "
        "a 'ref' column and the law explains u down to white noise (noise on u misplaces "
        "samples across the deadzone threshold), and without a 'ref' column averages u over "
        "20 ms between its jumps; 'recorded' uses u as it is; 'loop_law' requires the law",
    )
    dg.add_argument(
        "--json",
        default=None,
        help=(
            "write the result as JSON here (missing folders on its path are created; "
            "checked for writability before the fit)"
        ),
    )
    dg.add_argument(
        "--report",
        default=None,
        help="write diagnosis.md and PNG plots to this folder (created if missing)",
    )
    dg.set_defaults(func=_diagnose)
    for sp in (d, r, t, tu, lb, dg):
        sp.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=debug_help)
        sp.set_defaults(command_parser=sp)  # its usage errors name the subcommand
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``telesurg`` console command.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 on success, 2 for bad input (one line on stderr), 130 when
        interrupted.
    """
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:
            args.command_parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except SystemExit as done:  # --help, --version, or a usage error already printed
        return done.code if isinstance(done.code, int) else 2
    where = f"telesurg {args.command}"

    def one_line(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        text = " ".join(str(message).split())
        print(f"{where}: warning: {text}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = one_line
        try:
            return int(args.func(args))
        except KeyboardInterrupt:
            print(f"{where}: interrupted", file=sys.stderr)
            return 130
        except _user_errors() as err:
            if args.debug:
                traceback.print_exc()
            else:
                text = " ".join(str(err).split()) or type(err).__name__
                # gymnasium.make appends where the error came from and every kwarg; the
                # message already names the argument and its range.
                text = re.sub(r" was raised from the environment creator for .*$", "", text)
                print(f"{where}: error: {text}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    raise SystemExit(main())
