"""What the runs did, beside the findings: where the robot's time went along the task, and where
the learned options ran and whether they reached their events.

The findings (:mod:`brain.aibo.findings`) say whether the paper's claims hold; these tables say
why one does not. The task's legs are the destinations of the abstract state (Fig. 4): finding
the ball and the sound (``near_no_destination``, ``near_sound_first_time``, ``near_sound``), then
the last leg once the ball was at the sound (``ball_taken_to_sound``, until the pat or S5's
time-out). Read from an ``aibo experiment all`` directory: each run's ``results.json`` (the
robot time per destination, the pats, the sound legs, the options' executions) and its
``events.jsonl`` (the state each skill began in, and the learned option in charge).
"""

from __future__ import annotations

import bisect
import json
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from brain.aibo.experiments import EVENT_LOG, LONG_EXECUTION
from brain.aibo.findings import (
    DIRECTORIES,
    Runs,
    malformed_as_bad_argument,
    run_end,
    sound_legs,
)
from brain.aibo.state import BALL_TO_SOUND, DESTINATIONS, EVENTS
from protocols.errors import BadArgument

__all__ = ["PERIODS", "TASK", "breakdown", "executions_by_start", "intrinsic_by_period",
           "last_leg", "load_decisions", "thresholds_by_light", "time_by_destination"]

Decision = dict[str, Any]  # one ``decision`` record of a run's event log
Decisions = Mapping[int, Sequence[Decision]]  # seed -> the run's decision records
TASK = ("1", "2", "3")  # the experiments that run the task (the lighting study is apart)
_SLACK = 0.002  # robot s: the event log rounds times to the millisecond
PERIODS = 6  # intrinsic rewards in sixths of a run (5 robot minutes of 30)


def load_decisions(
    directory: str | Path, runs: Mapping[str, Runs]
) -> dict[str, dict[int, list[Decision]]]:
    """The ``decision`` records of every run of experiments 1-3 in ``runs`` (experiment -> seed
    -> results, :func:`brain.aibo.findings.load_runs` of ``directory``), in their order.

    Raises :class:`~protocols.errors.BadArgument` if a run's event log is missing or is not
    JSON lines.
    """
    root = Path(directory)
    out: dict[str, dict[int, list[Decision]]] = {}
    for which in TASK:
        for seed in runs.get(which, {}):
            path = root / DIRECTORIES[which] / f"seed_{seed}" / EVENT_LOG
            try:
                with open(path, encoding="utf-8") as fh:
                    records = [json.loads(line) for line in fh if line.strip()]
                log = [r for r in records if isinstance(r, dict) and r.get("kind") == "decision"]
                for r in log:
                    _check_decision(r)
            except (OSError, ValueError) as err:
                raise BadArgument(f"{path}: not a readable event log ({err})") from None
            out.setdefault(which, {})[seed] = log
    return out


def _check_decision(record: Mapping[str, Any]) -> None:
    """Raises ValueError unless the decision record has what the tables read."""
    state, option = record.get("state"), record.get("option")
    if not (isinstance(record.get("t"), (int, float))
            and isinstance(record.get("duration"), (int, float))
            and isinstance(state, list) and len(state) == 2 and state[1] in DESTINATIONS
            and (option is None or isinstance(option, str))):
        raise ValueError(f"a decision without a time, duration, state or option: {record!r:.120}")


def _task_time(by_seed: Runs, decisions: Decisions) -> tuple[Counter[str], Counter[str], float,
                                                            float]:
    """Of one experiment's runs: robot s a run at each destination, the part under a learned
    option, sound legs a run and pats per sound leg (legs within the run's duration, as the
    pats are; a skill may end after it)."""
    n = len(by_seed)
    total: Counter[str] = Counter()
    under: Counter[str] = Counter()
    legs = pats = 0
    for seed, res in by_seed.items():
        total.update(res["run"]["destination_time"])
        for d in decisions.get(seed, ()):
            if d["option"] is not None:
                under[d["state"][1]] += d["duration"]
        legs += int(sound_legs(res))
        pats += int(res["metrics"]["successes"])
    for counter in (total, under):
        for key in counter:
            counter[key] /= n
    return total, under, legs / n, pats / legs if legs else math.nan


def time_by_destination(runs: Mapping[str, Runs], decisions: Mapping[str, Decisions]) -> str:
    """Markdown: per experiment, the mean robot s a run spent at each destination (skills begun
    there), in brackets (experiments 2 and 3) the part a learned option was in charge of, then
    the sound legs a run and the pats per sound leg, both within the run's duration.

    Raises KeyError or TypeError on results without what it reads (:func:`breakdown` makes
    that a BadArgument).
    """
    head = ("| experiment | " + " | ".join(f"`{d}`" for d in DESTINATIONS)
            + " | sound legs a run | pats per sound leg |")
    rows = [head, "|---|" + "---|" * (len(DESTINATIONS) + 2)]
    for which in TASK:
        by_seed = runs.get(which, {})
        if not by_seed:
            continue
        total, under, legs, per_leg = _task_time(by_seed, decisions.get(which, {}))
        cells = [f"{total[d]:.0f}" + (f" ({under[d]:.0f})" if which != "1" else "")
                 for d in DESTINATIONS]
        rows.append(f"| exp {which} ({len(by_seed)} seeds) | " + " | ".join(cells)
                    + f" | {legs:.2f} | {per_leg:.2f} |")
    return "\n".join(rows) + "\n"


def last_leg(settings: Mapping[str, tuple[str | Path, Mapping[str, Runs]]],
             shared: Sequence[str] = ()) -> str:
    """Markdown: per experiment (rows) and setting (columns: name -> its directory and runs), the
    robot s a run spent on the task's last leg (in brackets: under a learned option) and the
    pats per sound leg. A setting without one of the ``shared`` experiments shows "= baseline".

    Raises :class:`~protocols.errors.BadArgument` as :func:`breakdown` does.
    """
    names = list(settings)
    rows = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    decisions = {n: load_decisions(d, runs) for n, (d, runs) in settings.items()}
    with malformed_as_bad_argument("a results file lacks what the last-leg table reads"):
        for which in TASK:
            cells = []
            for n in names:
                by_seed = settings[n][1].get(which, {})
                if not by_seed:
                    cells.append("= baseline" if which in shared else "-")
                    continue
                total, under, _, per_leg = _task_time(by_seed, decisions[n].get(which, {}))
                leg = f"{total[BALL_TO_SOUND]:.0f} s" + (
                    f" ({under[BALL_TO_SOUND]:.0f})" if which != "1" else "")
                cells.append(f"{leg}, {per_leg:.2f} pats a leg")
            if any(c not in ("-", "= baseline") for c in cells):
                rows.append(f"| exp {which} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def executions_by_start(runs: Mapping[str, Runs], decisions: Mapping[str, Decisions]) -> str:
    """Markdown: the learned options' executions of at least two skills, over all seeds, by the
    destination they began in: how many reached the option's own event, of how many, and the
    median robot s from an execution's start to its event.

    Raises :class:`~protocols.errors.BadArgument` if an execution begins at no logged skill
    of its own option; KeyError or TypeError on results without what it reads.
    """
    counts: Counter[tuple[str, str, str]] = Counter()  # (option, destination, experiment)
    to_event: dict[tuple[str, str, str], list[float]] = {}
    for which in ("2", "3"):
        for seed, res in runs.get(which, {}).items():
            log = decisions.get(which, {}).get(seed, ())
            starts = [d["t"] - d["duration"] for d in log]
            for x in res["run"]["option_executions"]:
                if x["skills"] < LONG_EXECUTION:
                    continue
                i = bisect.bisect_left(starts, x["start"] - _SLACK)
                if (i == len(starts) or abs(starts[i] - x["start"]) > _SLACK
                        or log[i]["option"] != x["option"]):
                    raise BadArgument(f"exp {which} seed {seed}: {x['option']}'s execution at "
                                      f"{x['start']:.3f} s begins at no logged skill of it")
                key = (x["option"], log[i]["state"][1], which)
                counts[key] += 1
                if x["reached"] is not None:
                    to_event.setdefault(key, []).append(x["reached"] - x["start"])
    options = sorted({k[0] for k in counts})
    rows = ["| option | begun at | exp 2: reached / executions, median s to it | exp 3: the same |",
            "|---|---|---|---|"]
    for o in options:
        for d in DESTINATIONS:
            cells = []
            for which in ("2", "3"):
                n, times = counts[(o, d, which)], to_event.get((o, d, which), [])
                median = f", {float(np.median(times)):.0f} s" if times else ""
                cells.append(f"{len(times)}/{n} ({100 * len(times) / n:.0f}%){median}"
                             if n else "-")
            if any(c != "-" for c in cells):
                rows.append(f"| {o} | `{d}` | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def intrinsic_by_period(runs: Runs) -> str:
    """Markdown: the salient events of one experiment's runs (experiment 2's in the report) in
    each sixth of the longest run, as occurrences a run and their mean intrinsic reward (Fig. 6
    in numbers: what a mastered event still pays); occurrences after the end count in the last
    sixth.

    Raises ValueError if a run's duration is not positive; KeyError or TypeError on results
    without what it reads.
    """
    if not runs:
        return ""
    end = max(run_end(r) for r in runs.values())
    if not end > 0.0:
        raise ValueError(f"a run's duration must be positive, got {end / 60.0} minutes")
    width = end / PERIODS
    rows = ["| event | " + " | ".join(f"{i * width / 60:.0f}-{(i + 1) * width / 60:.0f} min"
                                     for i in range(PERIODS)) + " |",
            "|---|" + "---|" * PERIODS]
    for e in EVENTS:
        got: list[list[float]] = [[] for _ in range(PERIODS)]
        for res in runs.values():
            for t, reward in res["run"]["events"].get(e, []):
                got[min(max(int(t // width), 0), PERIODS - 1)].append(reward)
        cells = [f"{len(g) / len(runs):.1f} x {sum(g) / len(g):.2f}" if g else "-" for g in got]
        rows.append(f"| {e} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def thresholds_by_light(runs: Runs) -> str:
    """Markdown: the lighting study's Approach Ball threshold per light (Fig. 8 in numbers):
    where the climber started, the final threshold's median and quartiles over the seeds, and
    in how many seeds it ended below, at and above its start (whether the dim one falls). A
    light counts the seeds that ran it.

    Raises :class:`~protocols.errors.BadArgument` if a results file lacks a light's trace or
    final threshold, or holds one that is not a finite number.
    """
    with malformed_as_bad_argument("a lighting results file lacks what the thresholds read"):
        lights = list(dict.fromkeys(light for r in runs.values()
                                    for light in r["final_ball_threshold"]))
        rows = ["| light | seeds | start (px, median) | final (px): median [quartiles] | "
                "seeds ending below / at / above the start |", "|---|---|---|---|---|"]
        for light in lights:
            ran = [r for r in runs.values() if light in r["final_ball_threshold"]]
            starts = np.array([float(r["ball_threshold"][light][0][1]) for r in ran])
            finals = np.array([float(r["final_ball_threshold"][light]) for r in ran])
            if not (np.all(np.isfinite(starts)) and np.all(np.isfinite(finals))):
                raise BadArgument(f"{light}: a threshold is not a finite number")
            q1, median, q3 = np.percentile(finals, [25, 50, 75])
            below, above = int(np.sum(finals < starts)), int(np.sum(finals > starts))
            rows.append(f"| {light} | {len(ran)} | {np.median(starts):.0f} | {median:.0f} "
                        f"[{q1:.0f}, {q3:.0f}] | {below} / {len(ran) - below - above} / {above} |")
    return "\n".join(rows) + "\n" if lights else ""


def breakdown(directory: str | Path, runs: Mapping[str, Runs]) -> str:
    """The tables of ``directory`` as markdown, each under a line saying what it is.

    Raises :class:`~protocols.errors.BadArgument` as :func:`load_decisions` and
    :func:`executions_by_start` do, and if a results file lacks what the tables read.
    """
    decisions = load_decisions(directory, runs)
    with malformed_as_bad_argument(f"{directory}: a results file lacks what the breakdown reads"):
        text = ("Robot s a run by destination, mean over the seeds (in brackets: with a learned "
                "option in charge):\n\n" + time_by_destination(runs, decisions))
        if runs.get("2") or runs.get("3"):
            text += ("\nLearned options' executions of two skills or more, by the destination "
                     "they began in, that reached their own event (all seeds):\n\n"
                     + executions_by_start(runs, decisions))
        if runs.get("2"):
            text += ("\nExperiment 2's salient events by the part of the run: occurrences a run "
                     "x their mean intrinsic reward:\n\n" + intrinsic_by_period(runs["2"]))
    return text
