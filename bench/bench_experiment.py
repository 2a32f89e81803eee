"""Lockstep experiment speed: robot seconds per wall second and CPU ms per robot second.

Runs experiment 2 on the embedded lockstep emulator (the whole pipeline: emulator -> URBI
socket -> driver -> perception -> brain) for a few robot minutes, several times, and prints
medians. CPU is the process's (every thread) plus that of any child process it reaped. Each
run's events log is hashed too: with one seed every repetition must print the same digest.

    python bench/bench_experiment.py [--repeats 3] [--minutes 2] [--seed 1] [--robot URL]
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import statistics
import tempfile
import time
from pathlib import Path

from brain.experiments import EVENT_LOG, run_experiment


def _cpu() -> float:
    """CPU seconds of this process and of its reaped children (user + system)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_once(minutes: float, seed: int, robot: str | None) -> tuple[float, float, float, str]:
    """One run: (robot s, wall s, CPU s, sha256 of the events log)."""
    with tempfile.TemporaryDirectory(prefix="bench-exp-") as out:
        cpu0, wall0 = _cpu(), time.perf_counter()
        result = run_experiment("2", out, seed=seed, minutes=minutes, robot=robot)
        wall, cpu = time.perf_counter() - wall0, _cpu() - cpu0
        digest = hashlib.sha256(Path(out, EVENT_LOG).read_bytes()).hexdigest()[:16]
    return result["robot_seconds"], wall, cpu, digest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=2.0, help="robot minutes per run")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--robot", default=None, help="robot URL (default: embedded lockstep)")
    args = parser.parse_args()
    speeds, cpus, digests = [], [], set()
    for i in range(args.repeats):
        robot_s, wall, cpu, digest = run_once(args.minutes, args.seed, args.robot)
        speeds.append(robot_s / wall)
        cpus.append(1000.0 * cpu / robot_s)
        digests.add(digest)
        print(f"  run {i + 1}: {robot_s:.1f} robot s in {wall:.2f} wall s "
              f"({robot_s / wall:.1f}x), CPU {cpus[-1]:.1f} ms per robot s, events {digest}")
    print(f"experiment 2, seed {args.seed}, {args.minutes:g} robot min x {args.repeats}: "
          f"robot/wall median {statistics.median(speeds):.1f}x "
          f"(min {min(speeds):.1f}, max {max(speeds):.1f}); "
          f"CPU median {statistics.median(cpus):.1f} ms per robot s; "
          f"30 robot min ~ {1800 / statistics.median(speeds):.0f} wall s; "
          f"events {'identical' if len(digests) == 1 else 'DIFFER: ' + ', '.join(digests)}")


if __name__ == "__main__":
    main()
