"""Lockstep experiment speed: robot seconds per wall second and CPU ms per robot second.

Runs experiment 2 on the embedded lockstep emulator (the whole pipeline: emulator -> URBI
socket -> driver -> perception -> brain) for a few robot minutes, several times, and prints
medians. CPU is the process's (every thread) plus that of any child process it reaped (the
child-process modes' emulator), and each of the two on its own: "this process" (with
``process``/``pipeline``: the driver and brain without the emulator) and "emulator child". Each
run's events log is hashed too, all but its header line (which names the robot URL): with one
seed every repetition of a mode must print the same digest.

``--mode`` picks the lockstep emulator: ``base`` (in this process, unpipelined), ``process`` (a
child process, unpipelined), ``pipeline`` (a child process one cycle ahead of the brain) or
``fetch`` (``pipeline`` with ``frames=fetch``: the default robot of brain/aibo/experiments.py);
several modes alternate run by run, so that a busy machine weighs on each alike (default: base
and pipeline).

    python bench/bench_experiment.py [--repeats 3] [--minutes 2] [--seed 1]
        [--mode base,pipeline | --robot URL] [--json] [--profile]

``--json`` prints one JSON line per run instead of the text. ``--profile`` runs once under
cProfile, in each thread's CPU time (every thread of this process: the driver and brain, and the
emulator too in the ``base`` mode; waits cost nothing), and prints the top functions by
cumulative and by own time; the emulator child's side is profiled by
``bench/bench_emulator.py --record/--replay --profile``.

Side by side with another revision (default seed 0; each side on its experiments' own robot:
this tree in mode ``fetch``, REV in ``--base-mode``, default ``pipeline``, which a revision from
before ``frames=fetch`` can run; both give the same events):

    python bench/bench_experiment.py --base REV [--repeats 3] [--minutes 2] [--seed 0]
        [--mode fetch] [--base-mode pipeline] [--sweep MINUTES]

checks REV out in a temporary git worktree (removed afterwards) and runs the same experiment on
the current tree and on REV, alternating side by side run by run (ABBA, so that a drifting load
weighs on both alike), each run in its own subprocess with PYTHONPATH at that tree. Every run is
measured by this file's ``--json`` mode, not by the tree's own bench: the measurement is the same
on both sides, and a revision from before the refactor of issue 13 (``brain.experiments``, no
``--json``) is measured too. Both trees are byte-compiled first (``compileall``), so that
neither pays for compiling its sources in each run. It prints each side's CPU ms per robot
second, split into the emulator child's and the driver and brain's (the run's own process),
robot seconds per wall second, the events digests (equal digests: the same run) and the ratios
base/new (with ``--mode base`` the emulator runs in the run's process: driver+brain includes
it).
``--sweep MINUTES`` then also times the shell command a researcher runs, ``aibo experiment 1
--seeds 4 --jobs 2 --minutes MINUTES``, once on each side (new, then base): wall and CPU seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import hashlib
import importlib
import json
import os
import pstats
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

MODES = {
    "base": "emulator://?lockstep=1&seed={seed}&light=bright",
    "process": "emulator://?lockstep=1&process=1&seed={seed}&light=bright",
    "pipeline": "emulator://?lockstep=1&pipeline=1&seed={seed}&light=bright",
    "fetch": "emulator://?lockstep=1&pipeline=1&frames=fetch&seed={seed}&light=bright",
}
ROOT = Path(__file__).resolve().parent.parent
# The module that holds run_experiment, newest layout first (brain.experiments before issue 13).
EXPERIMENT_MODULES = ("brain.aibo.experiments", "brain.experiments")
RUN_TIMEOUT = 3600.0  # s, one subprocess run


def experiments(tree: str | None = None) -> ModuleType:
    """The experiment module of the code on sys.path; with ``tree``, it must come from there
    (an editable install elsewhere must not stand in for a module the tree lacks)."""
    if tree is not None:  # drop an editable install's finder: only PYTHONPATH's tree counts
        sys.meta_path[:] = [f for f in sys.meta_path
                            if not getattr(f, "__module__", "").startswith("__editable__")]
    for name in EXPERIMENT_MODULES:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        if not hasattr(module, "run_experiment"):
            continue
        origin = Path(module.__file__ or "").resolve()
        if tree is not None and not origin.is_relative_to(Path(tree).resolve()):
            raise SystemExit(f"{name} came from {origin}, not from {tree}: check PYTHONPATH")
        return module
    raise SystemExit(f"none of {', '.join(EXPERIMENT_MODULES)} has run_experiment")


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its reaped children (the emulator
    child of the process modes, once the run has stopped it)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def run_once(
    minutes: float, seed: int, robot: str | None, module: ModuleType
) -> tuple[float, float, float, float, str]:
    """One run: (robot s, wall s, CPU s, of which children's, sha256 of the events after the
    header)."""
    with tempfile.TemporaryDirectory(prefix="bench-exp-") as out:
        (own0, kids0), wall0 = _cpu(), time.perf_counter()
        result = module.run_experiment("2", out, seed=seed, minutes=minutes, robot=robot)
        wall, (own1, kids1) = time.perf_counter() - wall0, _cpu()
        events = Path(out, module.EVENT_LOG).read_bytes()
        digest = hashlib.sha256(events.partition(b"\n")[2]).hexdigest()[:16]
    kids = kids1 - kids0
    return result["robot_seconds"], wall, own1 - own0 + kids, kids, digest


@contextlib.contextmanager
def _thread_profiles(profiles: list[cProfile.Profile]) -> Iterator[None]:
    """Profile every thread started inside (cProfile sees only the thread that enables it), in
    the thread's CPU time: waiting on a lock or a socket costs nothing, as in the CPU budget."""
    run = threading.Thread.run

    def profiled_run(self: threading.Thread) -> None:
        prof = cProfile.Profile(time.thread_time)
        try:
            prof.runcall(run, self)
        finally:
            profiles.append(prof)

    threading.Thread.run = profiled_run  # type: ignore[method-assign]
    try:
        yield
    finally:
        threading.Thread.run = run  # type: ignore[method-assign]


def print_profile(stats: pstats.Stats, top: int = 20) -> None:
    """The ``top`` functions by cumulative time, then by own time."""
    for key, title in (("cumulative", "cumulative"), ("tottime", "own")):
        print(f"--- top {top} by {title} time")
        stats.sort_stats(key).print_stats(top)


def profile_once(minutes: float, seed: int, robot: str, top: int = 20) -> None:
    """One run under cProfile, every thread of this process, in CPU time."""
    main_prof = cProfile.Profile(time.thread_time)
    profiles: list[cProfile.Profile] = []
    with _thread_profiles(profiles):
        robot_s, wall, cpu, kids, _ = main_prof.runcall(
            run_once, minutes, seed, robot, experiments()
        )
    print(f"profiled {robot}: {robot_s:.1f} robot s in {wall:.1f} wall s "
          f"under cProfile (CPU time), "
          f"this process {1000 * (cpu - kids) / robot_s:.1f} ms CPU per robot s "
          f"(emulator child {1000 * kids / robot_s:.1f}); main thread and "
          f"{len(profiles)} finished threads merged")
    print_profile(pstats.Stats(main_prof, *profiles), top)


def local_main(args: argparse.Namespace, robots: dict[str, str]) -> None:
    """Runs in this process (today's mode), as text or as JSON lines."""
    module = experiments(args.tree)
    speeds: dict[str, list[float]] = {m: [] for m in robots}
    cpus: dict[str, list[float]] = {m: [] for m in robots}
    child_cpus: dict[str, list[float]] = {m: [] for m in robots}
    digests: dict[str, set[str]] = {m: set() for m in robots}
    for i in range(args.repeats):
        for mode, url in robots.items():
            robot_s, wall, cpu, child, digest = run_once(args.minutes, args.seed, url, module)
            if args.json:
                print(json.dumps({"mode": mode, "robot": url, "robot_s": robot_s, "wall_s": wall,
                                  "cpu_s": cpu, "emulator_cpu_s": child,
                                  "driver_cpu_s": cpu - child, "digest": digest,
                                  "module": module.__file__}), flush=True)
                continue
            speeds[mode].append(robot_s / wall)
            cpus[mode].append(1000.0 * cpu / robot_s)
            child_cpus[mode].append(1000.0 * child / robot_s)
            digests[mode].add(digest)
            print(f"  {mode} run {i + 1}: {robot_s:.1f} robot s in {wall:.2f} wall s "
                  f"({robot_s / wall:.1f}x), CPU {cpus[mode][-1]:.1f} ms per robot s "
                  f"(this process {cpus[mode][-1] - child_cpus[mode][-1]:.1f}, emulator child "
                  f"{child_cpus[mode][-1]:.1f}), events {digest}", flush=True)
    if args.json:
        return
    for mode in robots:
        speed = statistics.median(speeds[mode])
        own = statistics.median(a - b for a, b in zip(cpus[mode], child_cpus[mode], strict=True))
        print(f"{mode}: experiment 2, seed {args.seed}, {args.minutes:g} robot min x "
              f"{args.repeats}: robot/wall median {speed:.1f}x "
              f"(min {min(speeds[mode]):.1f}, max {max(speeds[mode]):.1f}); "
              f"CPU median {statistics.median(cpus[mode]):.1f} ms per robot s "
              f"(this process {own:.1f}, "
              f"emulator child {statistics.median(child_cpus[mode]):.1f}); "
              f"30 robot min ~ {1800 / speed:.0f} wall s, a robot hour ~ "
              f"{60 / speed:.1f} wall min; events "
              f"{'identical' if len(digests[mode]) == 1 else 'DIFFER: ' + ', '.join(digests[mode])}"
              f" ({', '.join(sorted(digests[mode]))})")


def _git(*argv: str) -> str:
    done = subprocess.run(["git", "-C", str(ROOT), *argv], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"git {' '.join(argv)} failed: {done.stderr.strip()}")
    return done.stdout.strip()


@contextlib.contextmanager
def worktree(rev: str) -> Iterator[Path]:
    """REV checked out (detached) in a temporary git worktree, removed on the way out, also on
    an error, Ctrl-C or SIGTERM."""
    commit = _git("rev-parse", "--verify", f"{rev}^{{commit}}")
    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, on_term)
    with tempfile.TemporaryDirectory(prefix="bench-base-") as tmp:
        path = Path(tmp, "tree")
        try:
            _git("worktree", "add", "--detach", "--quiet", str(path), commit)
            yield path
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)],
                           capture_output=True)
            subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], capture_output=True)
            signal.signal(signal.SIGTERM, previous)


def compile_tree(tree: Path) -> None:
    """Byte-compile ``tree``'s modules, so that neither side of a comparison pays for compiling
    its sources in every run: with PYTHONDONTWRITEBYTECODE set (as on some machines) a fresh
    worktree would otherwise be compiled anew by each process (~0.1 s CPU each), and only the
    tree that has a ``__pycache__`` would be spared."""
    done = subprocess.run([sys.executable, "-m", "compileall", "-q", "-j", "0", "-x",
                           r"[\\/]\.(venv|git)[\\/]", str(tree)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"compileall {tree} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")


def run_tree(tree: Path, minutes: float, seed: int, robot: str) -> dict[str, Any]:
    """One run in a subprocess whose code is ``tree``'s: the JSON line of ``--json``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--json", "--repeats", "1",
           "--minutes", repr(minutes), "--seed", str(seed), "--robot", robot, "--tree", str(tree)]
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT)
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    if done.returncode != 0 or len(lines) != 1:
        raise SystemExit(f"the run on {tree} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(lines[0])


SWEEP = ("experiment", "1", "--seeds", "4", "--jobs", "2")


def time_sweep(tree: Path, minutes: float) -> tuple[float, float]:
    """``aibo experiment 1 --seeds 4 --jobs 2`` with ``tree``'s code (its own ``aibo`` entry
    point, called as a module): (wall s, CPU s of the command and all its processes)."""
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as out:
        env = dict(os.environ, PYTHONPATH=str(tree))
        code = ("import sys, aibo_cli; from pathlib import Path; "
                f"assert Path(aibo_cli.__file__).resolve().is_relative_to({str(tree)!r}), "
                "aibo_cli.__file__; sys.exit(aibo_cli.main())")
        cmd = [sys.executable, "-c", code, *SWEEP, "--minutes", repr(minutes), "--out", out]
        kids0, wall0 = _cpu()[1], time.perf_counter()
        done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                              timeout=RUN_TIMEOUT)
        wall, kids1 = time.perf_counter() - wall0, _cpu()[1]
    if done.returncode != 0:
        raise SystemExit(f"the sweep on {tree} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return wall, kids1 - kids0


def _ratio(a: float, b: float) -> str:
    """a/b to two places; "-" without a b (no emulator child in the ``base`` mode)."""
    return f"{a / b:.2f}" if b else "-"


def side_by_side(args: argparse.Namespace, robot: str, base_robot: str) -> None:
    sides: dict[str, list[dict[str, Any]]] = {"new": [], "base": []}
    with worktree(args.base) as base_tree:
        trees = {"new": ROOT, "base": base_tree}
        for tree in trees.values():
            compile_tree(tree)
        head = _git("rev-parse", "--short", "HEAD")
        dirty = " + uncommitted changes" if _git("status", "--porcelain") else ""
        print(f"experiment 2, seed {args.seed}, {args.minutes:g} robot min x {args.repeats}: "
              f"new = this tree ({head}{dirty}) on {robot}, base = {args.base} "
              f"({_git('rev-parse', '--short', args.base)}) on {base_robot}", flush=True)
        for i in range(args.repeats):
            order = ("new", "base") if i % 2 == 0 else ("base", "new")
            for side in order:
                url = robot if side == "new" else base_robot
                run = run_tree(trees[side], args.minutes, args.seed, url)
                sides[side].append(run)
                r = run["robot_s"]
                print(f"  {side:4} run {i + 1}: {r:.1f} robot s in {run['wall_s']:.2f} wall s "
                      f"({r / run['wall_s']:.1f}x), CPU {1000 * run['cpu_s'] / r:.1f} ms per "
                      f"robot s (emulator {1000 * run['emulator_cpu_s'] / r:.1f}, driver+brain "
                      f"{1000 * run['driver_cpu_s'] / r:.1f}), events {run['digest']}",
                      flush=True)
    medians: dict[str, dict[str, float]] = {}
    for side, runs in sides.items():
        m = {key: statistics.median(1000 * run[key] / run["robot_s"] for run in runs)
             for key in ("cpu_s", "emulator_cpu_s", "driver_cpu_s")}
        m["speed"] = statistics.median(run["robot_s"] / run["wall_s"] for run in runs)
        medians[side] = m
        digests = sorted({run["digest"] for run in runs})
        print(f"{side:4}: CPU median {m['cpu_s']:.1f} ms per robot s (emulator "
              f"{m['emulator_cpu_s']:.1f}, driver+brain {m['driver_cpu_s']:.1f}); robot/wall "
              f"median {m['speed']:.1f}x; events {', '.join(digests)}")
    b, n = medians["base"], medians["new"]
    print(f"base/new: CPU {_ratio(b['cpu_s'], n['cpu_s'])} (emulator "
          f"{_ratio(b['emulator_cpu_s'], n['emulator_cpu_s'])}, driver+brain "
          f"{_ratio(b['driver_cpu_s'], n['driver_cpu_s'])}); robot/wall new/base "
          f"{_ratio(n['speed'], b['speed'])} (> 1: new is faster)")
    pairs = {key: statistics.median(
        (rb[key] / rb["robot_s"]) / (rn[key] / rn["robot_s"]) if rn[key] else float("nan")
        for rb, rn in zip(sides["base"], sides["new"], strict=True))
        for key in ("cpu_s", "emulator_cpu_s", "driver_cpu_s")}
    print(f"base/new, median of the runs paired by repeat (steadier under a drifting load): CPU "
          f"{pairs['cpu_s']:.2f} (emulator {pairs['emulator_cpu_s']:.2f}, driver+brain "
          f"{pairs['driver_cpu_s']:.2f})")
    every = {run["digest"] for runs in sides.values() for run in runs}
    print("events: the same run on both sides" if len(every) == 1 else
          f"events DIFFER: {', '.join(sorted(every))}")
    if args.sweep is not None:
        with worktree(args.base) as base_tree:
            compile_tree(base_tree)
            timed = {side: time_sweep(tree, args.sweep)
                     for side, tree in (("new", ROOT), ("base", base_tree))}
        for side, (wall, cpu) in timed.items():
            print(f"{side:4}: aibo {' '.join(SWEEP)} --minutes {args.sweep:g}: {wall:.1f} wall s, "
                  f"{cpu:.1f} CPU s")
        (bw, bc), (nw, nc) = timed["base"], timed["new"]
        print(f"sweep base/new: wall {_ratio(bw, nw)}, CPU {_ratio(bc, nc)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=2.0, help="robot minutes per run")
    parser.add_argument("--seed", type=int, default=None, help="(default 1; 0 with --base)")
    parser.add_argument("--mode", default=None,
                        help=f"comma-separated lockstep modes, alternated: {', '.join(MODES)} "
                        "(default base,pipeline; fetch with --base; pipeline with --profile)")
    parser.add_argument("--robot", default=None, help="robot URL (instead of --mode)")
    parser.add_argument("--base-mode", default="pipeline", choices=tuple(MODES),
                        help="with --base: the base's mode (default pipeline: a revision from "
                        "before frames=fetch cannot run fetch)")
    parser.add_argument("--json", action="store_true", help="one JSON line per run")
    parser.add_argument("--profile", action="store_true",
                        help="one run under cProfile: top functions by cumulative and own time")
    parser.add_argument("--base", metavar="REV", help="also run git revision REV, side by side")
    parser.add_argument("--sweep", type=float, metavar="MINUTES",
                        help="with --base: also time aibo experiment 1 --seeds 4 --jobs 2 "
                        "--minutes MINUTES on both sides")
    parser.add_argument("--tree", help=argparse.SUPPRESS)  # the code must come from this dir
    args = parser.parse_args()
    single = args.base is not None or args.profile
    if args.seed is None:
        args.seed = 0 if args.base is not None else 1
    if args.robot is not None:
        robots = {"robot": args.robot}
    else:
        default = "fetch" if args.base is not None else "pipeline" if single else "base,pipeline"
        names = [m.strip() for m in (args.mode or default)
                 .split(",") if m.strip()]
        unknown = [m for m in names if m not in MODES]
        if unknown or not names:
            parser.error(f"unknown mode(s) {unknown}; use {', '.join(MODES)}")
        robots = {m: MODES[m].format(seed=args.seed) for m in names}
    if single and len(robots) != 1:
        parser.error("--base and --profile take one mode")
    if args.sweep is not None and args.base is None:
        parser.error("--sweep compares two trees: give --base REV")
    if args.profile and args.base is not None:
        parser.error("--profile runs this tree only: leave out --base")
    if args.profile:
        profile_once(args.minutes, args.seed, next(iter(robots.values())))
    elif args.base is not None:
        try:
            base_robot = args.robot or MODES[args.base_mode].format(seed=args.seed)
            side_by_side(args, next(iter(robots.values())), base_robot)
        except KeyboardInterrupt:
            raise SystemExit("interrupted; the temporary worktree is removed") from None
    else:
        local_main(args, robots)


if __name__ == "__main__":
    main()
