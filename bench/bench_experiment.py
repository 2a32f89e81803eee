"""Lockstep experiment speed: robot seconds per wall second and CPU ms per robot second.

Runs experiment 2 on the embedded lockstep emulator (the whole pipeline: emulator -> URBI
socket -> driver -> perception -> brain) for a few robot minutes, several times, and prints
medians. CPU is the process's (every thread) plus that of any child process it reaped (the
child-process modes' emulator), and each of the two on its own: "this process" (with
``process``/``pipeline``: the driver and brain without the emulator) and "emulator child". Each
run's events log is hashed too, all but its header line (which names the robot URL): with one
seed every repetition of a mode must print the same digest.

``--mode`` picks the lockstep emulator: ``base`` (in this process, unpipelined), ``process`` (a
child process, unpipelined) or ``pipeline`` (a child process one cycle ahead of the brain: the
default robot of brain/aibo/experiments.py); several modes alternate run by run, so that a busy
machine weighs on each alike (default: base and pipeline).

    python bench/bench_experiment.py [--repeats 3] [--minutes 2] [--seed 1]
        [--mode base,pipeline | --robot URL]
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import statistics
import tempfile
import time
from pathlib import Path

from brain.aibo.experiments import EVENT_LOG, run_experiment

MODES = {
    "base": "emulator://?lockstep=1&seed={seed}&light=bright",
    "process": "emulator://?lockstep=1&process=1&seed={seed}&light=bright",
    "pipeline": "emulator://?lockstep=1&pipeline=1&seed={seed}&light=bright",
}


def _cpu() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its reaped children (the emulator
    child of the process modes, once the run has stopped it)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, kids.ru_utime + kids.ru_stime


def run_once(
    minutes: float, seed: int, robot: str | None
) -> tuple[float, float, float, float, str]:
    """One run: (robot s, wall s, CPU s, of which children's, sha256 of the events after the
    header)."""
    with tempfile.TemporaryDirectory(prefix="bench-exp-") as out:
        (own0, kids0), wall0 = _cpu(), time.perf_counter()
        result = run_experiment("2", out, seed=seed, minutes=minutes, robot=robot)
        wall, (own1, kids1) = time.perf_counter() - wall0, _cpu()
        events = Path(out, EVENT_LOG).read_bytes()
        digest = hashlib.sha256(events.partition(b"\n")[2]).hexdigest()[:16]
    kids = kids1 - kids0
    return result["robot_seconds"], wall, own1 - own0 + kids, kids, digest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=2.0, help="robot minutes per run")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--mode", default="base,pipeline",
                        help=f"comma-separated lockstep modes, alternated: {', '.join(MODES)}")
    parser.add_argument("--robot", default=None, help="robot URL (instead of --mode)")
    args = parser.parse_args()
    if args.robot is not None:
        robots = {"robot": args.robot}
    else:
        names = [m.strip() for m in args.mode.split(",") if m.strip()]
        unknown = [m for m in names if m not in MODES]
        if unknown or not names:
            parser.error(f"unknown mode(s) {unknown}; use {', '.join(MODES)}")
        robots = {m: MODES[m].format(seed=args.seed) for m in names}
    speeds: dict[str, list[float]] = {m: [] for m in robots}
    cpus: dict[str, list[float]] = {m: [] for m in robots}
    child_cpus: dict[str, list[float]] = {m: [] for m in robots}
    digests: dict[str, set[str]] = {m: set() for m in robots}
    for i in range(args.repeats):
        for mode, url in robots.items():
            robot_s, wall, cpu, child, digest = run_once(args.minutes, args.seed, url)
            speeds[mode].append(robot_s / wall)
            cpus[mode].append(1000.0 * cpu / robot_s)
            child_cpus[mode].append(1000.0 * child / robot_s)
            digests[mode].add(digest)
            print(f"  {mode} run {i + 1}: {robot_s:.1f} robot s in {wall:.2f} wall s "
                  f"({robot_s / wall:.1f}x), CPU {cpus[mode][-1]:.1f} ms per robot s "
                  f"(this process {cpus[mode][-1] - child_cpus[mode][-1]:.1f}, emulator child "
                  f"{child_cpus[mode][-1]:.1f}), events {digest}", flush=True)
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


if __name__ == "__main__":
    main()
