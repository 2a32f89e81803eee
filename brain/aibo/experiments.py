"""The paper's experiments on any robot URL, for a robot-time duration, with a seed.

- Experiment 1: external reward only; no intrinsic reward, no options (Q-learning of the
  primitive options).
- Experiment 2: external reward plus intrinsic reward for the three salient events; an option is
  created for each on its first occurrence and learned intra-option.
- Experiment 3: as experiment 1, but the options learned in an experiment-2 run are available
  from the start.
- Lighting study: experiment 2 in bright and in dim light; the hill-climbed Approach Ball
  threshold is compared (Fig. 8).

Each run writes into its output directory ``results.json`` (summary, see EXPERIMENTS.md),
``events.jsonl`` (one record per decision, salient event, option creation, pat and
hill-climbing trial) and ``options.json`` (the learned options, :mod:`brain.core.options` format).
:mod:`brain.aibo.sweep` runs many of them (seeds, parameter settings, on a process pool or a
Ray cluster) into ``seed_<S>/`` subdirectories and writes ``summary.json`` with medians and
spreads (:func:`summarise`). Default robot: the embedded lockstep emulator in a
child process, pipelined (one cycle ahead of the brain, so commands act 32 ms later, as over a
real link; faster than in-process lockstep, see ``bench/bench_experiment.py``, and as
reproducible) and fetching only the camera frames the brain looks at (``frames=fetch``: those
frames byte for byte as a stream sends them, so the same runs),
``emulator://?lockstep=1&pipeline=1&frames=fetch&seed=S&light=L``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from contextlib import AbstractContextManager
from dataclasses import replace
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import numpy as np

import aibo_driver
from brain.aibo.agent import ACTIONS, AiboAgent, AiboConfig, PlayroomSkills, RunRecord
from brain.aibo.state import ARRIVE_AT_SOUND, ARRIVE_WITH_BALL, BALL_TO_SOUND, EVENTS
from brain.core.imrl import STOP_REASONS
from protocols.errors import BadArgument, WrongType

__all__ = [
    "DEFAULT_ROBOT",
    "EXPERIMENTS",
    "ExperimentError",
    "acceptance",
    "check_run",
    "config_for",
    "falloff_time",
    "lighting_result",
    "lighting_start",
    "options_path",
    "robot_url",
    "run_experiment",
    "run_lighting",
    "summarise",
    "write_json",
]

log = logging.getLogger(__name__)

DEFAULT_ROBOT = "emulator://?lockstep=1&pipeline=1&frames=fetch&seed={seed}&light={light}"
EXPERIMENTS = ("1", "2", "3", "lighting")
RESULTS, EVENT_LOG, OPTIONS = "results.json", "events.jsonl", "options.json"
FORMAT, VERSION = "aibo-imrl-results", 1
#: An event's intrinsic reward has "fallen off" once it is below this fraction of tau.
FALLOFF = 0.5

Progress = Callable[[float, RunRecord], None]
#: run_experiment's ``attach`` hook: robot -> a context manager yielding a record observer.
Attach = Callable[[Any], AbstractContextManager[Callable[[dict[str, Any]], None] | None]]


class ExperimentError(BadArgument):
    """A run cannot start as asked (bad experiment name, minutes or seed, missing experiment-2
    options...). A :class:`~protocols.errors.BadArgument`, so also a ``ValueError``."""


def robot_url(robot: str | None, seed: int, light: str) -> str:
    """The URL to connect to: the default emulator with this seed and light, or ``robot``; an
    ``emulator://`` URL that names no ``seed`` or ``light`` gets this run's (each seed of a
    sweep its own room, as with the default), one that names them keeps its own.

    Raises :class:`ExperimentError` if ``light`` is not "bright" or "dim".
    """
    if light not in ("bright", "dim"):
        raise ExperimentError(f"light must be 'bright' or 'dim', got {light!r}")
    if robot is None:
        return DEFAULT_ROBOT.format(seed=seed, light=light)
    parts = urlsplit(robot)
    if parts.scheme.lower() != "emulator":
        return robot
    named = {key for key, _ in parse_qsl(parts.query, keep_blank_values=True)}
    extra = [f"{key}={value}" for key, value in (("seed", seed), ("light", light))
             if key not in named]
    if not extra:
        return robot
    return robot + ("&" if parts.query else "" if robot.endswith("?") else "?") + "&".join(extra)


def config_for(experiment: str, base: AiboConfig | None = None) -> AiboConfig:
    """The agent configuration of experiment 1, 2 or 3 (the lighting study runs 2).

    Raises :class:`ExperimentError` if ``experiment`` is not one of EXPERIMENTS.
    """
    base = base or AiboConfig()
    if experiment in ("2", "lighting"):
        return replace(base, imrl=replace(base.imrl, intrinsic=True,
                                          salient_events=frozenset(EVENTS)))
    if experiment in ("1", "3"):
        # No salient events: no intrinsic reward and no new options (events are still logged).
        return replace(base, imrl=replace(base.imrl, intrinsic=False))
    raise ExperimentError(f"unknown experiment {experiment!r}; use one of {EXPERIMENTS}")


def options_path(options_from: str | os.PathLike[str], seed: int | None = None) -> Path:
    """The experiment-2 options to preload: ``DIR/options.json``, or in a multi-seed directory
    ``DIR/seed_<seed>/options.json`` (falling back to the first seed found).

    Raises :class:`ExperimentError` if there is none."""
    root = Path(options_from)
    if root.is_file():
        return root
    direct = root / OPTIONS
    if direct.is_file():
        return direct
    if seed is not None and (root / f"seed_{seed}" / OPTIONS).is_file():
        return root / f"seed_{seed}" / OPTIONS
    found = sorted(root.glob(f"seed_*/{OPTIONS}"))
    if found:
        return found[0]
    raise ExperimentError(f"no {OPTIONS} in {root} (run experiment 2 with --out {root} first)")


def write_json(path: Path, data: Any) -> None:
    """Atomically (a crash mid-write leaves the old file)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1, allow_nan=False, default=_jsonable)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (set, frozenset, tuple)):
        return sorted(value) if isinstance(value, (set, frozenset)) else list(value)
    raise WrongType(f"{type(value).__name__} is not JSON serialisable")  # json.dump's contract


def check_run(minutes: object, seeds: Iterable[object]) -> None:
    """Raises :class:`ExperimentError` unless ``minutes`` is a number > 0 and every seed an
    int >= 0 (what numpy and the emulator take as a seed)."""
    if isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or not minutes > 0:
        raise ExperimentError(f"minutes must be a number > 0, got {minutes!r}")
    for seed in seeds:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ExperimentError(f"seed must be an int >= 0, got {seed!r}")


def _finite(x: float) -> float | None:
    return x if isinstance(x, (int, float)) and math.isfinite(x) else None


def falloff_time(rewards: Sequence[Sequence[float]], tau: float) -> float | None:
    """Robot time of the first occurrence whose intrinsic reward is below FALLOFF * tau."""
    for t, r in rewards:
        if r < FALLOFF * tau:
            return float(t)
    return None


def run_experiment(
    experiment: str,
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    minutes: float = 30.0,
    light: str = "bright",
    robot: str | None = None,
    options_from: str | os.PathLike[str] | None = None,
    config: AiboConfig | None = None,
    progress: Progress | None = None,
    options_label: str | None = None,
    attach: Attach | None = None,
) -> dict[str, Any]:
    """Run experiment 1, 2 or 3 for ``minutes`` of robot time; returns the results written.

    ``attach``: called with the connected robot, a context manager around the run whose value
    is called with every record of the event log as it is written (the live view and the
    run's recording, :func:`brain.aibo.view.watcher`); it must not drive the robot.
    ``options_from`` (experiment 3 only, required there): an experiment-2 output directory.
    ``options_label``: what the results and the event log name as the options' source (default:
    the file's path; a sweep names the run that learned them, not a scratch copy).
    Raises :class:`ExperimentError` if ``experiment`` is not "1", "2" or "3", ``minutes`` is not
    a positive number, ``seed`` is not a non-negative int, ``light`` is not "bright" or "dim",
    ``options_from`` is missing for experiment 3 (or given for another) or cannot be loaded.
    """
    if experiment not in ("1", "2", "3"):
        raise ExperimentError(f"run_experiment runs '1', '2' or '3', not {experiment!r}")
    check_run(minutes, [seed])
    if experiment == "3" and options_from is None:
        raise ExperimentError("experiment 3 needs the options of an experiment-2 run "
                              "(--options-from DIR)")
    if experiment != "3" and options_from is not None:
        raise ExperimentError("only experiment 3 preloads options")
    cfg = config_for(experiment, config)
    url = robot_url(robot, seed, light)
    skills, loaded = None, None
    if options_from is not None:
        loaded = options_path(options_from, seed)
        try:
            skills = PlayroomSkills.load(loaded, actions=ACTIONS)
        except (OSError, ValueError) as err:
            raise ExperimentError(f"cannot load options from {loaded}: {err}") from err
        if skills.gamma != cfg.imrl.gamma:
            raise ExperimentError(f"{loaded} was learned with gamma {skills.gamma}, "
                                  f"not {cfg.imrl.gamma}")
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    header = {"kind": "header", "format": FORMAT, "version": VERSION, "experiment": experiment,
              "seed": seed, "robot": url, "light": light, "minutes": minutes,
              "options_from": options_label or (str(loaded) if loaded else None)}
    wall0 = time.monotonic()
    with open(outdir / EVENT_LOG, "w", encoding="utf-8") as log_file:
        watchers: list[Callable[[dict[str, Any]], None]] = []
        watch_errors = [0]

        def sink(record: dict[str, Any]) -> None:
            log_file.write(json.dumps(record, default=_jsonable, allow_nan=True) + "\n")
            for watch in watchers:
                # A watcher (the view, a recording) must never stop the experiment it watches.
                try:
                    watch(record)
                except Exception:
                    watch_errors[0] += 1
                    if watch_errors[0] == 1:
                        log.exception("a watcher of the run failed; the run goes on")

        sink(header)
        log.info("experiment %s, seed %d, %s, %.1f robot min -> %s", experiment, seed, url,
                 minutes, outdir)
        with aibo_driver.connect(url) as bot, (
                attach(bot) if attach is not None else contextlib.nullcontext()) as watch:
            if watch is not None:
                watchers.append(watch)
            agent = AiboAgent(bot, np.random.default_rng(seed), cfg, skills=skills, sink=sink)
            record = agent.run(minutes * 60.0, progress)
            agent.save_options(str(outdir / OPTIONS))
    if watch_errors[0]:
        log.warning("the run's watchers failed on %d records", watch_errors[0])
    os.chmod(outdir / OPTIONS, 0o644)
    wall = time.monotonic() - wall0
    results = _results(header, cfg, record, wall, agent)
    write_json(outdir / RESULTS, results)
    return results


#: An option's execution counts as one (issue 15, "options that work") from this many skills on;
#: shorter ones are one-step uses, reported apart.
LONG_EXECUTION = 2


def _results(header: dict[str, Any], cfg: AiboConfig, rec: RunRecord, wall: float,
             agent: AiboAgent) -> dict[str, Any]:
    tau = cfg.imrl.tau
    limit = header["minutes"] * 60.0
    successes = [t for t in rec.successes if t <= limit]
    first = {e: (rec.events[e][0][0] if rec.events.get(e) else None) for e in EVENTS}
    return {
        **{k: v for k, v in header.items() if k != "kind"},
        "robot_seconds": rec.duration,
        "wall_seconds": wall,
        "robot_per_wall": rec.duration / wall if wall > 0 else None,
        "config": {
            "imrl": {k: v for k, v in vars(cfg.imrl).items()},
            "thresholds": vars(cfg.thresholds),
            "check_timeout": cfg.check_timeout,
            "tune_ball": cfg.tune_ball,
            "tune_sound": cfg.tune_sound,
        },
        "metrics": {
            "successes": len(successes),
            "first_success": successes[0] if successes else None,
            "decisions": rec.decisions,
            "first_event": first,
            # Only an agent with intrinsic reward has one to fall off.
            "falloff": {e: (falloff_time(rec.events.get(e, []), tau) if cfg.imrl.intrinsic
                            else None) for e in EVENTS},
            "options_created": sorted(rec.options_created),
            # Used: chosen by the behaviour, or called by another option's policy (E5).
            "options_chosen": sorted(k for k, v in rec.option_starts.items() if v > 0),
            "options_used": sorted(k for k, v in (rec.option_starts + rec.option_calls).items()
                                   if v > 0),
            # Executions of at least two skills apart from one-step uses (issue 15: options
            # that work reach their own event).
            "options_executed": sorted({x.option for x in rec.executions
                                        if x.skills >= LONG_EXECUTION}),
            "option_executions": _executions(rec),
            "final_ball_threshold": rec.final_thresholds.get("ball_pixels"),
            "final_sound_threshold": rec.final_thresholds.get("sound_db"),
            "captures": agent.ball_tuner.captures if agent.ball_tuner else None,
            # The task's last leg: sound legs done (trips) and the robot time after them.
            "trips": len(rec.events.get(ARRIVE_WITH_BALL, [])),
            "last_leg_seconds": rec.destination_time.get(BALL_TO_SOUND, 0.0),
        },
        "run": rec.to_json(),
    }


def _executions(rec: RunRecord) -> dict[str, dict[str, Any]]:
    """Per learned option: its executions of at least two skills, how many reached the option's
    event and the median robot s from the start to it, why they ended, and its one-step uses
    apart."""
    out: dict[str, dict[str, Any]] = {}
    for name in sorted({x.option for x in rec.executions}):
        mine = [x for x in rec.executions if x.option == name]
        long = [x for x in mine if x.skills >= LONG_EXECUTION]
        times = [x.reached - x.start for x in long if x.reached is not None]
        ended = Counter(x.ended for x in long if x.ended is not None)
        out[name] = {"executions": len(long), "reached": len(times),
                     "median_seconds_to_event": float(np.median(times)) if times else None,
                     "ended": {why: ended[why] for why in STOP_REASONS if ended[why]},
                     "one_step": len(mine) - len(long),
                     "one_step_reached": sum(x.reached is not None for x in mine
                                             if x.skills < LONG_EXECUTION)}
    return out


def lighting_start(config: AiboConfig | None = None) -> float:
    """E6: where the lighting study's runs start Approach Ball's threshold, the middle of its
    climber's range (``config.ball_bounds``), the same for both lights."""
    lower, upper = (config or AiboConfig()).ball_bounds
    return (lower + upper) / 2.0


def run_lighting(
    out: str | os.PathLike[str],
    *,
    seed: int = 0,
    minutes: float = 30.0,
    robot: str | None = None,
    config: AiboConfig | None = None,
    start: float | None = None,
    progress: Callable[[str], Progress] | None = None,
) -> dict[str, Any]:
    """Experiment 2 in bright and in dim light (``out/bright``, ``out/dim``); Fig. 8 data.

    Both runs start the Approach Ball threshold at ``start`` (default :func:`lighting_start`,
    E6). On a real robot (``robot`` given) the experimenter must change the room's lighting
    between the two runs; the URL is the same for both. Raises what :func:`run_experiment`
    raises.
    """
    cfg = config or AiboConfig()
    start = lighting_start(cfg) if start is None else start
    cfg = replace(cfg, thresholds=replace(cfg.thresholds, ball_pixels=start))
    outdir = Path(out)
    runs = {light: run_experiment("2", outdir / light, seed=seed, minutes=minutes, light=light,
                                  robot=robot, config=cfg,
                                  progress=progress(light) if progress else None)
            for light in ("bright", "dim")}
    result = lighting_result(seed, minutes, runs)
    write_json(outdir / RESULTS, result)
    return result


def lighting_result(seed: int, minutes: float, runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A lighting study's results from its two experiment-2 runs' (``{"bright": ..., "dim":
    ...}``): both final thresholds, their traces and their difference."""
    return {
        "format": FORMAT, "version": VERSION, "experiment": "lighting", "seed": seed,
        "minutes": minutes,
        "final_ball_threshold": {k: r["metrics"]["final_ball_threshold"] for k, r in runs.items()},
        "ball_threshold": {k: r["run"]["ball_threshold"] for k, r in runs.items()},
        "captures": {k: r["metrics"]["captures"] for k, r in runs.items()},
        "metrics": {
            "final_ball_threshold_bright": runs["bright"]["metrics"]["final_ball_threshold"],
            "final_ball_threshold_dim": runs["dim"]["metrics"]["final_ball_threshold"],
            "dim_minus_bright": (runs["dim"]["metrics"]["final_ball_threshold"]
                                 - runs["bright"]["metrics"]["final_ball_threshold"]),
        },
    }


# ---------------------------------------------------------------------------- summaries


def _stats(values: Sequence[float | None]) -> dict[str, float | int | None]:
    """Median and spread (quartiles, min, max) of the finite values; n counts them."""
    xs = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if xs.size == 0:
        return {"n": 0, "median": None, "q1": None, "q3": None, "min": None, "max": None}
    q1, med, q3 = np.percentile(xs, [25, 50, 75])
    return {"n": int(xs.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "min": float(xs.min()), "max": float(xs.max())}


def summarise(experiment: str, runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Per-metric medians and spreads over the seeds' results."""
    rows: dict[str, list[float | None]] = {}

    def put(name: str, value: Any) -> None:
        rows.setdefault(name, []).append(value if isinstance(value, (int, float)) else None)

    for r in runs:
        m = r["metrics"]
        if experiment == "lighting":
            put("final_ball_threshold_bright", m["final_ball_threshold_bright"])
            put("final_ball_threshold_dim", m["final_ball_threshold_dim"])
            put("dim_minus_bright", m["dim_minus_bright"])
            continue
        put("successes", m["successes"])
        put("first_success", m["first_success"])
        put("decisions", m["decisions"])
        put("robot_per_wall", r.get("robot_per_wall"))
        for e in EVENTS:
            put(f"first_event.{e}", m["first_event"][e])
            put(f"falloff.{e}", m["falloff"][e])
        put("options_created", len(m["options_created"]))
        put("options_used", len(m["options_used"]))
        put("options_chosen", len(m.get("options_chosen", m["options_used"])))
        put("options_executed", len(m["options_executed"]) if "options_executed" in m else None)
        put("final_ball_threshold", m["final_ball_threshold"])
        put("final_sound_threshold", m["final_sound_threshold"])
        put("trips", m.get("trips"))  # results files before session 5 have neither
        put("last_leg_seconds", m.get("last_leg_seconds"))
    return {"format": FORMAT, "version": VERSION, "experiment": experiment, "runs": len(runs),
            "metrics": {k: _stats(v) for k, v in rows.items()}, "per_seed": rows}


#: "Early" for experiment 3's salient events: within this fraction of the run (E4).
EARLY = 0.1


def acceptance(
    exp1: dict[str, Any], exp2: dict[str, Any], exp3: dict[str, Any], lighting: dict[str, Any],
    minutes: float,
) -> list[tuple[str, bool, str]]:
    """The issue's five findings from four summaries (medians over seeds): (claim, held, figures).

    Runs that never reach an event count it at the end of the run (``minutes``) for medians of
    times, so a seed that never succeeds cannot make a median look early.
    """
    end = minutes * 60.0

    def med(summary: dict[str, Any], name: str, missing: float | None = None) -> float:
        values = [end if v is None and missing is not None else v
                  for v in summary["per_seed"].get(name, [])]
        xs = [v for v in values if v is not None]
        return float(np.median(xs)) if xs else math.nan

    f_sound = med(exp2, f"falloff.{ARRIVE_AT_SOUND}", missing=end)
    f_ball = med(exp2, f"falloff.{ARRIVE_WITH_BALL}", missing=end)
    created, used = med(exp2, "options_created"), med(exp2, "options_used")
    n_seeds = len(exp2["per_seed"]["options_used"])
    all_used = sum(n == len(EVENTS) for n in exp2["per_seed"]["options_used"])
    all_chosen = sum(n == len(EVENTS) for n in exp2["per_seed"]["options_chosen"])
    s1, s2 = med(exp1, "successes"), med(exp2, "successes")
    first1, first3 = med(exp1, "first_success", end), med(exp3, "first_success", end)
    ev3 = {e: med(exp3, f"first_event.{e}", end) for e in EVENTS}
    ev1 = {e: med(exp1, f"first_event.{e}", end) for e in EVENTS}
    bright = med(lighting, "final_ball_threshold_bright")
    dim = med(lighting, "final_ball_threshold_dim")
    return [
        ("exp 2: intrinsic reward for arriving at sound falls off before the one for arriving "
         "at sound with the ball", f_sound < f_ball,
         f"median fall-off {f_sound:.0f} s vs {f_ball:.0f} s"),
        ("exp 2: all three salient-event options are created and used (median over seeds; E5: "
         "chosen by the behaviour or called by another option)",
         created == len(EVENTS) and used == len(EVENTS),
         f"median created {created:.0f}, used {used:.0f} of {len(EVENTS)}; all three used in "
         f"{all_used} of {n_seeds} seeds, chosen by the behaviour itself in {all_chosen}"),
        ("exp 2 reaches >= 70% of exp 1's external successes", s2 >= 0.7 * s1,
         f"median successes {s2:.1f} vs {s1:.1f} ({(s2 / s1 * 100) if s1 else math.inf:.0f}%)"),
        ("exp 3 gets its first external reward earlier than exp 1, and the three salient "
         "events early (E4: each within the run's first tenth)",
         first3 < first1 and all(ev3[e] <= EARLY * end for e in EVENTS),
         f"median first reward {first3:.0f} s vs {first1:.0f} s; first events (exp 3 vs exp 1) "
         + ", ".join(f"{e} {ev3[e]:.0f} vs {ev1[e]:.0f} s" for e in EVENTS)),
        ("lighting: the hill-climbed Approach Ball threshold ends lower in dim light than in "
         "bright", dim < bright, f"median final threshold dim {dim:.0f} vs bright {bright:.0f} px"),
    ]

