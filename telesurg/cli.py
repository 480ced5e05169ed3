"""The ``telesurg`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["main"]


def _demo(args: argparse.Namespace) -> int:
    from telesurg.demo import run_demo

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

    res = reproduce(Path(args.out), step_m=args.step_mm * 1e-3, seed=args.seed)
    print(res.markdown_path.read_text())
    print(f"wrote {res.csv_path}, {res.markdown_path} and {len(res.figures)} figures")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also documents every option in ``--help``)."""
    p = argparse.ArgumentParser(
        prog="telesurg",
        description="TeleSurg: a Gymnasium testbed of the low-cost telesurgery arm of "
        "Dinger et al. (2012).",
    )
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
        help="step amplitude in mm; the paper does not state its own (default: 50)",
    )
    d.add_argument("--duration-s", type=float, default=5.0, help="simulated time (default: 5 s)")
    d.add_argument("--seed", type=int, default=0, help="seed of the IR camera noise (default: 0)")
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
        description="Run the paper's PI (published gains, and a calibrated variant) through "
        "the paper's step, sine and drift protocols on each simulated axis; write "
        "DIR/reproduction.csv and .md (figure, axis, paper, simulation, difference_pct, ...) "
        "and the z-axis step, ramp and sine figures as PNG.",
    )
    r.add_argument(
        "--out", default="results/reproduce", help="output folder (default: %(default)s)"
    )
    r.add_argument(
        "--step-mm",
        type=float,
        default=50.0,
        help="step amplitude in mm; the paper does not state its own (default: 50)",
    )
    r.add_argument("--seed", type=int, default=0, help="env seed (default: 0)")
    r.set_defaults(func=_reproduce)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``telesurg`` console command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError) as err:
        print(f"telesurg {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
