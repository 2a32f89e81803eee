"""``aibo experiment``: the paper's experiments from the shell, on any robot URL.

    aibo experiment {1,2,3,lighting,all} [--robot URL] [--seed S] [--seeds N] [--minutes M]
                    [--light bright|dim] [--out DIR] [--options-from DIR] [--jobs J]

``--seeds N`` runs seeds S..S+N-1 into ``DIR/seed_<S>/`` and prints a summary table (median
[quartiles]). ``all`` runs experiments 1, 2, 3 (with 2's options) and the lighting study into
``DIR/exp1``... and prints the issue's acceptance findings. Progress goes to stderr.

    aibo plot DIR [--out DIR]

draws Figs. 5-8 from any of those directories. In ``aibo_cli``'s registry:
``"experiment": ("brain.aibo.cli", ...)`` and ``"plot": ("brain.aibo.cli:plot", ...)``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocols.extras import MissingExtra

# The experiments (numpy, OpenCV, the driver) and the plots (matplotlib, the [plots] extra) are
# imported by the commands that run them, so parsing arguments and --help stay instant.
if TYPE_CHECKING:
    from brain.aibo.agent import RunRecord

__all__ = [
    "ProgressBar",
    "add_parser",
    "add_plot_parser",
    "build_parser",
    "main",
    "print_summary",
    "run",
    "run_plot",
    "write_plots",
]

def _experiment_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("which", choices=("1", "2", "3", "lighting", "all"),
                        help="experiment 1 (external reward only), 2 (plus intrinsic reward and "
                        "options), 3 (options from experiment 2), the lighting study, or all")
    parser.add_argument("--robot", metavar="URL", default=None,
                        help="robot URL, e.g. urbi://aibo.local (default: the embedded lockstep "
                        "emulator emulator://?lockstep=1&pipeline=1&seed=S&light=L)")
    parser.add_argument("--seed", type=int, default=0, help="seed (first seed with --seeds)")
    parser.add_argument("--seeds", type=int, default=1, metavar="N", help="number of seeds")
    parser.add_argument("--minutes", type=float, default=30.0,
                        help="robot minutes per run (default 30)")
    parser.add_argument("--light", choices=("bright", "dim"), default="bright",
                        help="room light of the emulator (experiments 1-3)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output directory (default results/exp<which>)")
    parser.add_argument("--options-from", type=Path, default=None, metavar="DIR",
                        help="experiment 3: the experiment-2 output directory to load options from")
    parser.add_argument("--jobs", type=int, default=1,
                        help="seeds run in parallel processes (default 1)")


def add_parser(subparsers: Any) -> None:
    """Add ``aibo experiment`` to the ``aibo`` command's subparsers."""
    parser = subparsers.add_parser("experiment", help="run the paper's experiments",
                                   description=__doc__.splitlines()[0])
    _experiment_parser(parser)


def add_plot_parser(subparsers: Any) -> None:
    """Add ``aibo plot DIR [--out DIR]``."""
    parser = subparsers.add_parser("plot", help="draw Figs. 5-8 from experiment results",
                                   description="Draw Figs. 5-8 from experiment results.")
    parser.add_argument("dir", type=Path, help="an `aibo experiment` output directory")
    parser.add_argument("--out", type=Path, default=None, help="where to write (default: DIR)")


def _draw_plots(directory: Path, out: Path | None = None) -> tuple[list[Path], str | None]:
    """The figures of ``directory`` written (to ``out``, default ``directory``), or why there are
    none: matplotlib (the ``[plots]`` extra) missing, or nothing in the directory to draw."""
    try:
        from brain.aibo.plots import PlotError, make_plots
    except MissingExtra as err:
        return [], str(err)
    try:
        return make_plots(directory, out), None
    except PlotError as err:
        return [], str(err)


def run_plot(args: argparse.Namespace) -> int:
    """``aibo plot``: write every figure the directory supports; 2 if there is none or
    matplotlib (the ``[plots]`` extra) is not installed."""
    written, why = _draw_plots(args.dir, args.out)
    if why is not None:
        print(f"aibo plot: {why}", file=sys.stderr)
        return 2
    for path in written:
        print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """``python -m brain.aibo.cli ...``: the same arguments without the ``aibo`` entry point."""
    parser = argparse.ArgumentParser(prog="aibo experiment", description=__doc__.splitlines()[0])
    _experiment_parser(parser)
    return parser


class ProgressBar:
    """``[#####.....] 50% exp 2 seed 0  15.0/30.0 robot min  2 successes  12x`` on stderr."""

    def __init__(self, label: str, minutes: float, width: int = 30) -> None:
        self.label = label
        self.minutes = minutes
        self.width = width
        self.wall0 = time.monotonic()
        self._last = -1.0

    def __call__(self, fraction: float, record: RunRecord) -> None:
        now = time.monotonic()
        if now - self._last < 0.2 and fraction < 1.0:
            return
        self._last = now
        filled = round(fraction * self.width)
        elapsed = fraction * self.minutes
        speed = elapsed * 60.0 / max(now - self.wall0, 1e-9)
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (self.width - filled)}] {fraction * 100:3.0f}% {self.label}"
            f"  {elapsed:5.1f}/{self.minutes:g} robot min  {len(record.successes)} successes"
            f"  {speed:4.1f}x real time ")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _format_stats(stats: dict[str, Any]) -> str:
    if not stats["n"]:
        return "-"
    return f"{stats['median']:.1f} [{stats['q1']:.1f}, {stats['q3']:.1f}] (n={stats['n']})"


def print_summary(summary: dict[str, Any]) -> None:
    """The summary table: one metric a line, median [quartiles] over seeds."""
    print(f"experiment {summary['experiment']}: {summary['runs']} run(s); "
          "median [25%, 75%] over seeds")
    for name, stats in summary["metrics"].items():
        print(f"  {name:42s} {_format_stats(stats)}")


def _run_one(which: str, args: argparse.Namespace, out: Path,
             options_from: Path | None, bright_from: Path | None = None) -> dict[str, Any]:
    from brain.aibo.experiments import run_experiment, run_lighting, run_seeds

    seeds = list(range(args.seed, args.seed + args.seeds))
    if args.seeds > 1:
        def done(seed: int, result: dict[str, Any]) -> None:
            m = result["metrics"]
            print(f"  seed {seed}: " + ", ".join(f"{k}={v}" for k, v in m.items()
                                                  if not isinstance(v, (dict, list))),
                  file=sys.stderr)

        summary = run_seeds(which, out, seeds, minutes=args.minutes, light=args.light,
                            robot=args.robot, options_from=options_from, jobs=args.jobs,
                            done=done, bright_from=bright_from)
        print_summary(summary)
        return summary
    if which == "lighting":
        result = run_lighting(out, seed=args.seed, minutes=args.minutes, robot=args.robot,
                              bright_from=bright_from, progress=lambda light: ProgressBar(
                                  f"lighting ({light}) seed {args.seed}", args.minutes))
    else:
        result = run_experiment(which, out, seed=args.seed, minutes=args.minutes,
                                light=args.light, robot=args.robot, options_from=options_from,
                                progress=ProgressBar(f"exp {which} seed {args.seed}",
                                                     args.minutes))
    for key, value in result["metrics"].items():
        print(f"  {key:32s} {value}")
    print(f"results in {out}")
    return result


def _single(result: dict[str, Any], which: str) -> dict[str, Any]:
    """A one-seed result as a summary, so acceptance() can read it."""
    from brain.aibo.experiments import summarise

    return summarise(which, [result]) if "per_seed" not in result else result


def _run_all(args: argparse.Namespace, out: Path) -> int:
    from brain.aibo.experiments import acceptance

    results = {}
    for which in ("1", "2", "3", "lighting"):
        sub = out / ("lighting" if which == "lighting" else f"exp{which}")
        print(f"== experiment {which} -> {sub}", file=sys.stderr)
        # Experiment 3 loads experiment 2's options; the lighting study reuses its bright runs
        # (the same seeds and duration in the same light give the same runs).
        results[which] = _single(
            _run_one(which, args, sub, out / "exp2" if which == "3" else None,
                     out / "exp2" if which == "lighting" and args.light == "bright" else None),
            which)
    print("\nacceptance (medians over seeds):")
    for claim, held, figures in acceptance(results["1"], results["2"], results["3"],
                                           results["lighting"], args.minutes):
        print(f"  [{'PASS' if held else 'FAIL'}] {claim}\n         {figures}")
    write_plots(out)
    return 0


def write_plots(directory: Path, indent: str = "") -> list[Path]:
    """Draw the figures of ``directory`` and print their paths (each line after ``indent``);
    when there are none, or matplotlib (the ``[plots]`` extra) is missing, say why on stderr and
    carry on: the results are written already."""
    written, why = _draw_plots(directory)
    if why is not None:
        print(f"{indent}no plots: {why}", file=sys.stderr)
        return []
    for path in written:
        print(f"{indent}wrote {path}")
    return written


def run(args: argparse.Namespace) -> int:
    """Run what ``aibo experiment ...`` asked for; 2 on a usage error."""
    which = args.which
    if args.seeds < 1 or args.jobs < 1:
        print("aibo experiment: --seeds and --jobs must be >= 1", file=sys.stderr)
        return 2
    out = args.out or Path("results") / (which if which in ("lighting", "all") else f"exp{which}")
    from brain.aibo.experiments import ExperimentError

    try:
        if which == "all":
            return _run_all(args, out)
        _run_one(which, args, out, args.options_from)
    except ExperimentError as err:
        print(f"aibo experiment: {err}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
