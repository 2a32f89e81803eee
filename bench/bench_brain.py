"""Brain update rate: IMRLAgent.step calls per second (medians over seeded repeats).

Two domains: the 2004 playroom (six learned options after warm-up) and a random 30-state,
5-action domain with three salient states (three learned options). Only the time spent inside
agent.step is counted; the environment's own step is excluded.

    python bench/bench_brain.py [--repeats 5] [--steps 30000] [--warmup 20000]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from brain.core.imrl import IMRLAgent, IMRLParams
from brain.playroom2004.env import ACTIONS, PLAYROOM_PARAMS, PlayroomEnv


def bench_playroom(seed: int, warmup: int, steps: int) -> tuple[float, int]:
    env = PlayroomEnv(layout=seed)
    s, _ = env.reset(seed=seed)
    agent = IMRLAgent(range(len(ACTIONS)), np.random.default_rng(seed), PLAYROOM_PARAMS)
    a = agent.start(s)
    spent = 0.0
    clock = time.perf_counter
    for t in range(warmup + steps):
        s, _, _, _, info = env.step(a)
        t0 = clock()
        a = agent.step(0.0, s, info["events"])
        if t >= warmup:
            spent += clock() - t0
    return steps / spent, len(agent.options)


def bench_random_domain(seed: int, warmup: int, steps: int) -> tuple[float, int]:
    n_states, n_actions = 30, 5
    rng = np.random.default_rng(seed)
    table = rng.integers(0, n_states, size=(n_states, n_actions)).tolist()
    salient = {int(x): f"e{int(x)}" for x in rng.choice(n_states, size=3, replace=False)}
    agent = IMRLAgent(range(n_actions), np.random.default_rng(seed), IMRLParams())
    # Environment randomness is drawn up front so that only agent.step is timed.
    slips = (rng.random(warmup + steps) < 0.1).tolist()
    jumps = rng.integers(0, n_states, size=warmup + steps).tolist()
    none: frozenset[str] = frozenset()
    events = {x: frozenset({e}) for x, e in salient.items()}
    s = 0
    a = agent.start(s)
    spent = 0.0
    clock = time.perf_counter
    for t in range(warmup + steps):
        s = jumps[t] if slips[t] else table[s][a]
        t0 = clock()
        a = agent.step(0.0, s, events.get(s, none))
        if t >= warmup:
            spent += clock() - t0
    return steps / spent, len(agent.options)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30_000, help="timed steps per repeat")
    parser.add_argument("--warmup", type=int, default=20_000, help="untimed steps first")
    args = parser.parse_args()
    for name, bench in (("playroom", bench_playroom), ("random-30x5", bench_random_domain)):
        rates, options = [], []
        for seed in range(args.repeats):
            rate, n_options = bench(seed, args.warmup, args.steps)
            rates.append(rate)
            options.append(n_options)
        print(f"{name:12s} agent.step calls/s: median {statistics.median(rates):9.0f}  "
              f"(min {min(rates):.0f}, max {max(rates):.0f}; learned options "
              f"{statistics.median(options):.0f}; {args.repeats} x {args.steps} steps)")


if __name__ == "__main__":
    main()
