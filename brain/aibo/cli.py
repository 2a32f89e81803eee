"""``aibo experiment``: the paper's experiments from the shell, on any robot URL.

    aibo experiment {1,2,3,lighting,all} [--robot URL] [--seed S] [--seeds N] [--minutes M]
                    [--light bright|dim] [--out DIR] [--options-from DIR] [--jobs J]
                    [--cluster auto|ray://HOST:PORT] [--set NAME=V1,V2 ...]

One sweep (:mod:`brain.aibo.sweep`): seeds S..S+N-1 into ``DIR/seed_<S>/``, for every setting
of the ``--set`` parameters (their product, one directory per setting), on J local processes or
a Ray cluster; a re-run of the same command makes only the runs that are not there. Prints a
summary table per experiment and setting (median [quartiles]); ``all`` runs experiments 1, 2,
3 (each seed's after its experiment-2 run, with its options) and the lighting study into
``DIR/exp1``... and prints the issue's acceptance findings. Progress goes to stderr.

    aibo plot DIR [--out DIR]

draws Figs. 5-8 from any of those directories. In ``aibo_cli``'s registry:
``"experiment": ("brain.aibo.cli", ...)`` and ``"plot": ("brain.aibo.cli:plot", ...)``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from protocols.errors import BadArgument
from protocols.extras import MissingExtra

# The experiments (numpy, OpenCV, the driver) and the plots (matplotlib, the [plots] extra) are
# imported by the commands that run them, so parsing arguments and --help stay instant.
if TYPE_CHECKING:
    from brain.aibo.agent import RunRecord

__all__ = [
    "SweepProgress",
    "add_ablation_parser",
    "add_compare_parser",
    "add_parser",
    "add_plot_parser",
    "add_report_parser",
    "build_parser",
    "main",
    "print_summary",
    "report",
    "run",
    "run_ablation",
    "run_compare",
    "run_plot",
    "run_progress",
    "run_report",
    "write_plots",
]

def _experiment_parser(parser: argparse.ArgumentParser) -> None:
    from aibo_driver.view.server import DEFAULT_PORT  # (no SDK loaded: it starts in ViewServer)

    parser.add_argument("which", choices=("1", "2", "3", "lighting", "all"),
                        help="experiment 1 (external reward only), 2 (plus intrinsic reward and "
                        "options), 3 (options from experiment 2), the lighting study, or all")
    parser.add_argument("--robot", metavar="URL", default=None,
                        help="robot URL, e.g. urbi://aibo.local (default: the embedded lockstep "
                        "emulator emulator://?lockstep=1&pipeline=1&frames=fetch&seed=S&light=L)")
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
                        help="runs in parallel local processes (default 1); with --cluster auto "
                        "and no RAY_ADDRESS, the CPUs of the local Ray started for the sweep")
    parser.add_argument("--cluster", metavar="ADDRESS", default=None,
                        help="run on Ray (the [cluster] extra): ray://HOST:PORT, or auto (the "
                        "cluster RAY_ADDRESS names, else a local Ray for this sweep)")
    parser.add_argument("--without", action="append", default=[], metavar="EXPERIMENT",
                        choices=["1", "2", "3", "lighting"],
                        help="all: leave this experiment out (e.g. 1 for a change to learned "
                        "options, which experiment 1 has none of; `aibo ablation --shared 1` "
                        "then takes the baseline's); repeatable")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=V1,V2",
                        help="sweep a parameter of the agent's configuration (e.g. imrl.alpha="
                        "0.1,0.3; learner.X is imrl.X); several --set: their product")
    parser.add_argument("--view", action="store_true",
                        help="watch the run live in Foxglove: the robot's streams and the "
                        "brain's state on a WebSocket server (one run: --jobs 1, no --cluster)")
    parser.add_argument("--view-host", default="127.0.0.1",
                        help="--view's address (default 127.0.0.1: this machine only)")
    parser.add_argument("--view-port", type=int, default=DEFAULT_PORT,
                        help=f"--view's port (default {DEFAULT_PORT}; 0: any free port)")
    parser.add_argument("--record", action="store_true",
                        help="also record the run's streams and the brain's channels to "
                        "recording.mcap in each run's directory (--jobs 1, no --cluster)")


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


def add_report_parser(subparsers: Any) -> None:
    """Add ``aibo report DIR [--no-plots]``."""
    parser = subparsers.add_parser(
        "report", help="the findings (effects, 95%% CIs) and figures of experiment results",
        description="Write DIR/findings.md (each finding as an effect over the seeds with its "
        "95% bootstrap interval and the seeds in which it holds) and draw the figures.")
    parser.add_argument("dir", type=Path, help="an `aibo experiment all` output directory")
    parser.add_argument("--no-plots", action="store_true", help="the findings only")


def report(directory: Path) -> str:
    """The findings of an ``aibo experiment all`` directory as markdown, headed by what they
    come from, then what the runs did (:mod:`brain.aibo.breakdown`); also written to
    ``directory/findings.md``.

    Raises :class:`~protocols.errors.BadArgument` if the directory holds no results, or results
    without what the findings read (a table below them that cannot be made says why instead).
    """
    from brain.aibo.breakdown import TASK, breakdown, thresholds_by_light
    from brain.aibo.findings import findings, load_runs, markdown, seeds_of

    runs = load_runs(directory)
    seeds = seeds_of(runs)
    minutes = sorted({r["minutes"] for by_seed in runs.values() for r in by_seed.values()})
    head = (f"Findings of `{directory}`: {len(seeds)} seeds ({_seed_span(seeds)}), "
            f"{', '.join(f'{m:g}' for m in minutes)} robot minutes a run; experiments "
            f"{', '.join(sorted(runs))}.\n\n")
    text = head + markdown(findings(runs))
    # Each table stands or falls alone, and the findings stand without them.
    if any(k in runs for k in TASK):
        try:
            text += "\n" + breakdown(directory, runs)
        except BadArgument as err:
            text += f"\nNo breakdown of the runs: {err}\n"
    if runs.get("lighting"):
        try:
            text += ("\nThe lighting study's Approach Ball threshold by light (Fig. 8):\n\n"
                     + thresholds_by_light(runs["lighting"]))
        except BadArgument as err:
            text += f"\nNo table of the lighting thresholds: {err}\n"
    (Path(directory) / "findings.md").write_text(text, encoding="utf-8")
    return text


def _seed_span(seeds: list[int]) -> str:
    """"0-29" for a run of seeds, else the list."""
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def run_report(args: argparse.Namespace) -> int:
    """``aibo report``: print and write the findings, draw the figures; 2 without results."""
    try:
        print(report(args.dir), end="")
    except BadArgument as err:
        print(f"aibo report: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.dir / 'findings.md'}")
    if not args.no_plots:
        write_plots(args.dir)
    return 0


def add_ablation_parser(subparsers: Any) -> None:
    """Add ``aibo ablation BASE NAME=DIR [NAME=DIR ...] [--out FILE]``."""
    parser = subparsers.add_parser(
        "ablation", help="findings of several learner settings side by side, against a baseline",
        description="Set the findings of `aibo experiment all` directories side by side: the "
        "baseline's and each variant's, what each variant changes against the baseline paired "
        "by seed, and how many learned-option executions reach their events. A variant "
        "directory without an experiment uses the baseline's runs of it.")
    parser.add_argument("base", type=Path, help="the baseline's results directory")
    parser.add_argument("variants", nargs="+", metavar="NAME=DIR",
                        help="a variant's label and results directory")
    parser.add_argument("--shared", action="append", default=[], metavar="EXPERIMENT",
                        choices=["1", "2", "3", "lighting"],
                        help="an experiment the variants take from the baseline when they lack "
                        "it (one their change cannot touch; e.g. 1 for changes to learned "
                        "options); repeatable")
    parser.add_argument("--out", type=Path, help="also write the table to this file")


def run_ablation(args: argparse.Namespace) -> int:
    """``aibo ablation``: print (and write) the table; 2 for a bad argument or no results."""
    from brain.aibo.breakdown import last_leg
    from brain.aibo.findings import ablation, load_runs, seeds_of

    try:
        named = _named_directories(args.variants)
        variants = {name: load_runs(directory) for name, directory in named.items()}
        base = load_runs(args.base)
        seeds = seeds_of(base)
        text = (f"Ablation against `{args.base}` ({len(seeds)} seeds, {_seed_span(seeds)}); "
                + "; ".join(f"{name}: `{directory}`" for name, directory in named.items())
                + ". Cells: mean [95% CI] seeds "
                "holding/seeds; bold: holds"
                + (f"; a variant without experiment {', '.join(args.shared)} uses the "
                   "baseline's runs of it" if args.shared else "")
                + ".\n\n" + ablation(base, variants, args.shared))
    except BadArgument as err:
        print(f"aibo ablation: {err}", file=sys.stderr)
        return 2
    settings = {"baseline": (args.base, base),
                **{name: (named[name], variants[name]) for name in named}}
    try:
        text += ("\nThe task's last leg (`ball_taken_to_sound`): robot s a run there (in "
                 "brackets: under a learned option), pats per sound leg:\n\n"
                 + last_leg(settings, args.shared))
    except BadArgument as err:  # the findings stand without it
        text += f"\nNo last-leg table: {err}\n"
    print(text, end="")
    return _write_table(args.out, text, "aibo ablation")


def _write_table(out: Path | None, text: str, command: str) -> int:
    """Write a printed table to ``out`` too (if given): 0, or 2 with the reason if it cannot."""
    if out is None:
        return 0
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as err:
        print(f"{command}: cannot write {out}: {err.strerror or err}", file=sys.stderr)
        return 2
    return 0


def _named_directories(specs: Sequence[str]) -> dict[str, Path]:
    """``NAME=DIR`` arguments as {name: directory}.

    Raises :class:`~protocols.errors.BadArgument` for a spec without both parts, or a name twice.
    """
    named: dict[str, Path] = {}
    for spec in specs:
        name, sep, directory = spec.partition("=")
        if not sep or not name or not directory:
            raise BadArgument(f"{spec!r}: give a setting as NAME=DIR")
        if name in named:
            raise BadArgument(f"{name!r} is named twice")
        named[name] = Path(directory)
    return named


def add_compare_parser(subparsers: Any) -> None:
    """Add ``aibo compare NAME=DIR NAME=DIR [...] [--out FILE]``."""
    parser = subparsers.add_parser(
        "compare", help="findings of result directories side by side, each on its own seeds",
        description="Set the findings of `aibo experiment all` directories side by side, each "
        "over its own seeds and unpaired: e.g. a tuning run beside its confirmation on seeds "
        "chosen in advance. A row for every finding any directory measures; \"-\" where one "
        "cannot.")
    parser.add_argument("settings", nargs="+", metavar="NAME=DIR",
                        help="a column's label and results directory")
    parser.add_argument("--out", type=Path, help="also write the table to this file")


def run_compare(args: argparse.Namespace) -> int:
    """``aibo compare``: print (and write) the table; 2 for a bad argument or no results."""
    from brain.aibo.findings import load_runs, seeds_of, side_by_side

    try:
        named = _named_directories(args.settings)
        runs = {name: load_runs(directory) for name, directory in named.items()}
        text = ("; ".join(f"{name}: `{directory}` ({_seed_span(seeds_of(runs[name]))})"
                          for name, directory in named.items())
                + ". Cells: mean [95% CI] seeds holding/seeds, each over its own seeds; bold: "
                "holds.\n\n" + side_by_side(runs))
    except BadArgument as err:
        print(f"aibo compare: {err}", file=sys.stderr)
        return 2
    print(text, end="")
    return _write_table(args.out, text, "aibo compare")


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


def run_progress(label: str, minutes: float) -> tuple[Any, Callable[[float, RunRecord], None]]:
    """A rich progress line for one run of ``minutes`` robot minutes (robot seconds, pats,
    learned options, ETA; silent off a terminal) and the run's progress callback feeding it.
    Close the first when the run ends."""
    from aibo_driver.progress import Progress

    bar = Progress(label, minutes * 60.0)

    def progress(fraction: float, record: RunRecord) -> None:
        bar.update(fraction * minutes * 60.0, f"{len(record.successes)} pats, "
                   f"{len(record.options_created)} options")
    return bar, progress


class SweepProgress:
    """The sweep's one live line on stderr, drawn by rich: runs done / running / failed of all,
    robot seconds per wall second, ETA; finished runs and failures (with their traceback)
    above it. Off a terminal only failures are written."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stderr
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self.wall0 = time.monotonic()
        self._current = 0.0  # robot s of the run in progress in this process
        self._last = (0, 0, 0, 1, 0.0, 0.0)
        self._shown = 0.0
        self._rich: Any = None
        if self.live:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            self._rich = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                                  TextColumn("{task.fields[status]}"),
                                  console=Console(file=self.stream), transient=False)
            self._task = self._rich.add_task("sweep", total=1, status="")
            self._rich.start()

    def run_progress(self, task: Any) -> Callable[[float, RunRecord], None]:
        """The progress callback of a run made in this process (finer than run by run)."""
        def progress(fraction: float, record: RunRecord) -> None:
            self._current = fraction * task.minutes * 60.0
            self._draw()
        return progress

    def update(self, done: int, running: int, failed: int, total: int, robot_seconds: float,
               remaining: float) -> None:
        self._last = (done, running, failed, total, robot_seconds, remaining)
        self._draw()

    def _status(self) -> str:
        _, running, failed, _, robot, remaining = self._last
        robot += self._current
        wall = max(time.monotonic() - self.wall0, 1e-9)
        rate = robot / wall
        eta = f"{(remaining - self._current) / rate / 60:.1f} min" if rate > 0 else "-"
        return (f"{running} running, {failed} failed  {rate:.1f} robot s/wall s  ETA {eta}")

    def _draw(self, force: bool = False) -> None:
        if not self.live:
            return
        now = time.monotonic()
        if now - self._shown < 0.2 and not force:
            return
        self._shown = now
        done, _, failed, total, _, _ = self._last
        if self._rich is not None:
            self._rich.update(self._task, completed=done + failed, total=total,
                              status=self._status())

    def _say(self, text: str) -> None:
        if self._rich is not None:
            self._rich.console.print(text, markup=False, highlight=False)
        else:  # off a terminal: the line alone
            self.stream.write(text + "\n")
            self.stream.flush()

    def finished(self, run: Any, results: dict[str, Any]) -> None:
        self._current = 0.0
        if self.live:
            m = results["metrics"]
            self._say(f"  {run.name}: " + ", ".join(
                f"{k}={v}" for k, v in m.items() if not isinstance(v, (dict, list))))

    def failed(self, run: Any, reason: str) -> None:
        self._current = 0.0
        self._say(f"aibo experiment: run {run.name} (experiment {run.experiment}, seed "
                  f"{run.seed}) failed:\n{reason.rstrip()}")

    def close(self) -> None:
        self._draw(force=True)
        if self._rich is not None:
            self._rich.stop()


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


def _print_group(group: str, summary: dict[str, Any], results: dict[str, Any],
                 out: Path) -> None:
    label = f" [{group}]" if group else ""
    if summary["runs"] == 1 and len(summary["seeds"]) == 1:
        name = "/".join(p for p in (group, f"seed_{summary['seeds'][0]}") if p)
        print(f"experiment {summary['experiment']}{label}, seed {summary['seeds'][0]}:")
        for key, value in results[name]["metrics"].items():
            print(f"  {key:32s} {value}")
    else:
        print_summary({**summary, "experiment": f"{summary['experiment']}{label}"})
    for seed, why in summary["failed"].items():
        print(f"  seed {seed} failed: {why.strip().splitlines()[-1]}")


def _print_settings(summaries: dict[str, dict[str, Any]]) -> None:
    """Median successes per setting and experiment, side by side: the sweep grouped by setting."""
    settings = sorted({tuple(sorted(s["setting"].items())) for s in summaries.values()})
    if len(settings) < 2:
        return
    print("\nby setting: median successes [25%, 75%] (n)")
    for summary_dir, summary in summaries.items():
        stats = summary["metrics"].get("successes")
        if stats:
            print(f"  {summary_dir:48s} {_format_stats(stats)}")


def _run_sweep(args: argparse.Namespace, out: Path) -> int:
    from brain.aibo.experiments import acceptance
    from brain.aibo.sweep import executor_for, parse_settings, plan, run_sweep, setting_name

    which = args.which
    seeds = list(range(args.seed, args.seed + args.seeds))
    settings = parse_settings(args.set)
    sweep = plan(which, out, seeds, minutes=args.minutes, light=args.light, robot=args.robot,
                 options_from=args.options_from, settings=settings, without=args.without)
    with contextlib.ExitStack() as stack:
        attach = _watching(args, stack)
        display = SweepProgress()
        stack.callback(display.close)
        executor = executor_for(args.cluster, args.jobs, progress=display.run_progress,
                                attach=attach)
        result = run_sweep(sweep, executor, display)
    for group, summary in result.summaries.items():
        _print_group(group, summary, result.results, out)
    _print_settings(result.summaries)
    if which == "all":
        for setting in settings:
            base = setting_name(setting)

            def at(sub: str, base: str = base) -> str:
                return "/".join(p for p in (base, sub) if p)

            s = result.summaries
            if not args.without:  # the acceptance lines need every experiment
                print(f"\nacceptance{f' [{base}]' if base else ''} (medians over seeds):")
                for claim, held, figures in acceptance(s[at("exp1")], s[at("exp2")],
                                                       s[at("exp3")], s[at("lighting")],
                                                       args.minutes):
                    print(f"  [{'PASS' if held else 'FAIL'}] {claim}\n         {figures}")
            print("\nfindings as effects over the seeds (aibo report):")
            print(report(out / base if base else out), end="")
            write_plots(out / base if base else out)
    print(f"results in {out}" + (f"; {len(result.failed)} run(s) failed" if result.failed
                                 else ""))
    return 1 if result.failed else 0


def _watching(args: argparse.Namespace, stack: contextlib.ExitStack) -> Any:
    """``--view`` / ``--record``: the sweep's per-run ``attach`` hook (None without them); the
    view server lives in ``stack``. Raises :class:`ExperimentError` if they are asked of
    several jobs or a cluster, and :class:`~protocols.errors.BadArgument` if the view cannot
    listen."""
    if not (getattr(args, "view", False) or getattr(args, "record", False)):
        return None
    from brain.aibo.experiments import ExperimentError, robot_url
    from brain.aibo.view import watcher

    if args.jobs != 1 or args.cluster is not None:
        raise ExperimentError("--view and --record watch runs made in this process: --jobs 1, "
                              "no --cluster")
    server = None
    if args.view:
        from aibo_driver.view.server import ViewServer

        server = stack.enter_context(ViewServer(args.view_host, args.view_port))
        print(f"aibo experiment: the live view is on {server.url}", file=sys.stderr)

    def attach(task: Any) -> Any:
        target = Path(task.workdir) / "recording.mcap" if args.record and task.workdir else None
        return watcher(server, target, url=robot_url(task.robot, task.seed, task.light))
    return attach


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
    """Run what ``aibo experiment ...`` asked for; 2 on a usage error or a refused sweep (another
    sweep's results in ``--out``, Ray not installed), 1 if a run failed, 130 if interrupted
    (Ctrl-C: the runs in flight are lost, the rest kept)."""
    which = args.which
    if args.seeds < 1 or args.jobs < 1:
        print("aibo experiment: --seeds and --jobs must be >= 1", file=sys.stderr)
        return 2
    out = args.out or Path("results") / (which if which in ("lighting", "all") else f"exp{which}")
    from brain.aibo.experiments import ExperimentError

    try:
        return _run_sweep(args, out)
    except (ExperimentError, MissingExtra, BadArgument) as err:
        print(f"aibo experiment: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"aibo experiment: interrupted; the finished runs are in {out}, the same command "
              "makes the rest", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING)
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
