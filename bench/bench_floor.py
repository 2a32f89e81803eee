"""The floor of a lockstep experiment's cost: its data path with no brain.

Connects to the experiments' own robot (``brain.aibo.experiments.robot_url``: the emulator child,
pipelined, ``frames=fetch``) and runs the loop every skill runs, the brain's :class:`Ticker`
(advance one 32 ms cycle, empty the audio queue, observe) for as much robot time as experiment 2
gets, but decides nothing: the robot stands where it started, and no frame is looked at but the
one perception resolves after 32 unread ones. What that costs is what the URBI round trip, the
sensor, microphone and camera streams, the world's step and the observations cost, whatever the
brain does. It alternates with experiment 2 itself (``bench_experiment.run_once``, the same
seed and robot time), run by run, and prints the medians of both, CPU ms per robot second,
split into the driver (this process) and the emulator child, and the floor's share.

    python bench/bench_floor.py [--repeats 3] [--minutes 2] [--seed 0]

A speed-up that leaves the floor where it is cannot take the experiment below it.
"""

from __future__ import annotations

import argparse
import statistics
import time

from bench_experiment import _cpu, experiments, run_once

import aibo_driver
from brain.aibo.experiments import robot_url
from brain.aibo.skills.common import CONTROL_PERIOD, Ticker


def floor_once(minutes: float, seed: int) -> tuple[float, float, float, float]:
    """One brain-less run: (robot s, wall s, CPU s of this process and its reaped emulator
    child together, of which the child's)."""
    (own0, kids0), wall0 = _cpu(), time.perf_counter()
    with aibo_driver.connect(robot_url(None, seed, "bright")) as robot:
        ticker = Ticker(robot)
        start = ticker.now
        for _ in range(round(minutes * 60.0 / CONTROL_PERIOD)):
            ticker.step()
        robot_s = ticker.now - start
    wall, (own1, kids1) = time.perf_counter() - wall0, _cpu()
    kids = kids1 - kids0
    return robot_s, wall, own1 - own0 + kids, kids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=2.0, help="robot minutes per run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.repeats < 1 or not args.minutes > 0:
        parser.error("--repeats must be >= 1 and --minutes > 0")
    module = experiments()
    url = robot_url(None, args.seed, "bright")
    runs: dict[str, list[tuple[float, float]]] = {"experiment": [], "floor": []}
    for i in range(args.repeats):
        for name in runs:
            if name == "floor":
                robot_s, wall, cpu, kids = floor_once(args.minutes, args.seed)
            else:
                robot_s, wall, cpu, kids, _ = run_once(args.minutes, args.seed, url, module)
            total, child = 1000.0 * cpu / robot_s, 1000.0 * kids / robot_s
            runs[name].append((total, child))
            print(f"  {name} run {i + 1}: {robot_s:.1f} robot s in {wall:.2f} wall s, CPU "
                  f"{total:.1f} ms per robot s (driver {total - child:.1f}, emulator child "
                  f"{child:.1f})", flush=True)
    medians = {}
    for name, values in runs.items():
        total = statistics.median(t for t, _ in values)
        child = statistics.median(c for _, c in values)
        driver = statistics.median(t - c for t, c in values)
        medians[name] = total
        print(f"{name}: {url}, {args.minutes:g} robot min x {args.repeats}: CPU median "
              f"{total:.1f} ms per robot s (driver {driver:.1f}, emulator child {child:.1f})")
    print(f"floor / experiment: {medians['floor'] / medians['experiment']:.2f}")


if __name__ == "__main__":
    main()
