"""``aibo demo``: a short experiment 2 on the embedded emulator, end to end, with its figures.

The whole stack runs: the emulator serves URBI on a loopback socket (in a child process, one
cycle ahead: ``emulator://?lockstep=1&pipeline=1``), the driver connects to it, perception
turns its camera, microphone and sensor streams into observations, and the IMRL brain learns
from them in robot time. Well under a minute of wall time for the default 8 robot minutes; the
results and Figs. 5, 6 and 8 land in ``results/demo/``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from brain.aibo.cli import run_progress, write_plots

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="a short IMRL run on the embedded emulator",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument(
        "--minutes", type=float, default=8.0, help="robot minutes of experiment 2 (default 8)"
    )
    parser.add_argument("--seed", type=int, default=0, help="emulator and learner seed")
    parser.add_argument("--light", choices=("bright", "dim"), default="bright")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/demo"),
        help="output directory (default results/demo)",
    )


def run(args: argparse.Namespace) -> int:
    # Imported here, not at the top: `aibo demo --help` must not wait for numpy and OpenCV.
    from brain.aibo.experiments import DEFAULT_ROBOT, ExperimentError, run_experiment

    url = DEFAULT_ROBOT.format(seed=args.seed, light=args.light)
    print(
        f"aibo demo: experiment 2 (intrinsic + extrinsic reward) for {args.minutes:g} robot "
        f"minutes on {url}"
    )
    print("  emulator (URBI on 127.0.0.1) -> socket -> aibo_driver -> perception -> brain")
    wall0 = time.monotonic()
    bar, progress = run_progress("exp 2", args.minutes)
    try:
        result = run_experiment(
            "2",
            args.out,
            seed=args.seed,
            minutes=args.minutes,
            light=args.light,
            progress=progress,
        )
    except ExperimentError as err:
        print(f"aibo demo: {err}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    wall = time.monotonic() - wall0
    m = result["metrics"]
    print(
        f"{result['robot_seconds']:.0f} robot s in {wall:.0f} wall s "
        f"({result['robot_per_wall']:.1f}x real time), {m['decisions']} decisions"
    )
    print(f"  external successes (experimenter's pat): {m['successes']}")
    for event, first in m["first_event"].items():
        count = len(result["run"]["events"].get(event, []))
        when = f"first at {first:.0f} s" if first is not None else "not yet"
        print(f"  salient event {event}: {count} times, {when}")
    print(f"  options created: {', '.join(m['options_created']) or 'none'}")
    print(
        f"  Approach Ball threshold: {m['final_ball_threshold']:.0f} pink pixels "
        f"after {m['captures']} captures"
    )
    write_plots(args.out, indent="  ")
    print(f"results, event log and learned options in {args.out}/")
    return 0
