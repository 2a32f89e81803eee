"""The paper's figures from experiment results (matplotlib, Agg backend, PNG files).

- Fig. 5 (``fig5_successes.png``): the robot times of the external successes, one panel per
  experiment, one row per seed; with many seeds also ``fig5_cumulative.png``: the pats so far
  against robot time, the mean over seeds with its 95% bootstrap band, one line per experiment.
- Fig. 6 (``fig6_intrinsic.png``): experiment 2's intrinsic reward at each salient event, one
  panel per event (a vertical line per occurrence, its height the reward).
- Fig. 7 (``fig7_events.png``): experiment 3's salient-event times, one panel per event.
- Fig. 8 (``fig8_threshold.png``): the hill-climbed Approach Ball threshold against the number of
  captures, bright (solid) and dim (dashed) light, in the paper's unit (pink pixels / 16); with
  many seeds, the median over the seeds with its quartile band (each seed's trace faint behind).

:func:`make_plots` finds what a directory holds: one run (``results.json``), many seeds
(``seed_<S>/results.json``), a lighting study (``bright/``, ``dim/``), or the layout
``aibo experiment all`` writes (``exp1/``, ``exp2/``, ``exp3/``, ``lighting/``).

The module needs the ``[plots]`` extra: importing it without matplotlib raises
:class:`~protocols.extras.MissingExtra`, which names it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from brain.aibo.findings import mean_band
from brain.aibo.state import ACQUIRE_BALL, ARRIVE_AT_SOUND, ARRIVE_WITH_BALL, EVENTS
from protocols.errors import BadArgument
from protocols.extras import MissingExtra

try:
    import matplotlib
except ModuleNotFoundError as err:  # the [plots] extra
    raise MissingExtra("plots", "matplotlib", "brain.aibo.plots (the figures)") from err
matplotlib.use("Agg")  # files only; never a window
import matplotlib.pyplot as plt  # after use(): the backend must be chosen first

__all__ = [
    "PlotError",
    "load_runs",
    "make_plots",
    "plot_cumulative_successes",
    "plot_event_times",
    "plot_intrinsic_rewards",
    "plot_success_times",
    "plot_threshold",
]

log = logging.getLogger(__name__)

TITLES = {
    ACQUIRE_BALL: "Acquire Ball",
    ARRIVE_AT_SOUND: "Approach Sound",
    ARRIVE_WITH_BALL: "Approach Sound With Ball",
}
EXPERIMENT_TITLES = {
    "1": "(a) External reward only",
    "2": "(b) External and internal rewards",
    "3": "(c) External reward, learned options available at start time",
}


class PlotError(BadArgument):
    """The directory holds nothing this module can plot (a
    :class:`~protocols.errors.BadArgument`, so also a ``ValueError``)."""


def _read(path: Path) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, json.JSONDecodeError) as err:
        raise PlotError(f"cannot read {path}: {err}") from err


def load_runs(directory: str | Path) -> list[dict[str, Any]]:
    """The run results under ``directory``: its own ``results.json`` or its seeds', in seed
    order. A lighting study's top-level results hold no run and are not returned. Raises
    :class:`PlotError` if a results file cannot be read or is not JSON."""
    root = Path(directory)
    own = root / "results.json"
    if own.is_file():
        data = _read(own)
        if "run" in data:
            return [data]
    seeds = sorted(root.glob("seed_*/results.json"), key=lambda p: int(p.parent.name[5:]))
    return [r for r in (_read(p) for p in seeds) if "run" in r]


def _lighting_runs(directory: Path) -> dict[str, list[dict[str, Any]]]:
    """{"bright": [...], "dim": [...]} for one lighting study or many seeds of it."""
    out: dict[str, list[dict[str, Any]]] = {"bright": [], "dim": []}
    studies = [directory] if (directory / "bright").is_dir() else sorted(
        (p for p in directory.glob("seed_*") if (p / "bright").is_dir()),
        key=lambda p: int(p.name[5:]))
    for study in studies:
        for light in out:
            out[light] += load_runs(study / light)
    return out


def _raster(ax: Any, rows: Sequence[Sequence[float]], end: float, marker: str = "|") -> None:
    for i, times in enumerate(rows):
        ax.plot(times, [i] * len(times), marker, color="black", markersize=10, linestyle="none")
    ax.set_xlim(0, end)
    ax.set_ylim(-0.7, max(len(rows), 1) - 0.3)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"seed {i}" for i in range(len(rows))] if len(rows) > 1 else [""])
    ax.tick_params(axis="y", labelsize=7)


def _end(runs: Sequence[dict[str, Any]]) -> float:
    return max((r.get("minutes", 0) * 60.0 for r in runs), default=0.0) or max(
        (r.get("robot_seconds", 0.0) for r in runs), default=1.0)


def _labels(runs: Sequence[dict[str, Any]]) -> list[str]:
    return [f"seed {r.get('seed')}" for r in runs]


def plot_success_times(by_experiment: dict[str, list[dict[str, Any]]], path: str | Path) -> Path:
    """Fig. 5: when each run got the experimenter's pat. Raises :class:`PlotError` if there
    are no runs."""
    items = [(k, v) for k, v in sorted(by_experiment.items()) if v]
    if not items:
        raise PlotError("no runs to plot success times for")
    fig, axes = plt.subplots(len(items), 1, figsize=(8, 1.2 + 1.3 * len(items)), squeeze=False)
    end = max(_end(v) for _, v in items)
    for ax, (exp, runs) in zip(axes[:, 0], items, strict=True):
        _raster(ax, [r["run"]["successes"] for r in runs], end)
        ax.set_yticklabels(_labels(runs) if len(runs) > 1 else [""])
        total = sum(len(r["run"]["successes"]) for r in runs)
        ax.set_title(f"{EXPERIMENT_TITLES.get(exp, 'Experiment ' + exp)}  "
                     f"({total} successes in {len(runs)} run(s))", fontsize=9)
    axes[-1, 0].set_xlabel("Time (robot seconds)")
    return _save(fig, path)


CURVE_POINTS = 181  # robot-time samples of a cumulative curve (every 10 s of a 30-minute run)
LINES = {"1": "-", "2": ":", "3": "--"}


def plot_cumulative_successes(by_experiment: dict[str, list[dict[str, Any]]],
                              path: str | Path) -> Path:
    """Fig. 5 over many seeds: pats so far against robot time, per experiment the mean over its
    seeds and the 95% bootstrap band of the mean. Raises :class:`PlotError` if there are no
    runs."""
    items = [(k, v) for k, v in sorted(by_experiment.items()) if v]
    if not items:
        raise PlotError("no runs to plot cumulative successes for")
    end = max(_end(v) for _, v in items)
    grid = np.linspace(0.0, end, CURVE_POINTS)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for exp, runs in items:
        counts = np.array([np.searchsorted(np.sort(r["run"]["successes"]), grid, side="right")
                           for r in runs], dtype=float)
        mean, low, high = mean_band(counts)
        label = f"{EXPERIMENT_TITLES.get(exp, 'Experiment ' + exp)} ({len(runs)} seeds)"
        ax.plot(grid, mean, LINES.get(exp, "-"), color="black", label=label)
        ax.fill_between(grid, low, high, color="black", alpha=0.12, linewidth=0)
    ax.set_xlim(0, end)
    ax.set_xlabel("Time (robot seconds)")
    ax.set_ylabel("External successes so far (mean, 95% CI)")
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, path)


def plot_intrinsic_rewards(runs: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Fig. 6: intrinsic reward at each salient event of experiment 2 (first run given).
    Raises :class:`PlotError` if there is no run."""
    if not runs:
        raise PlotError("no experiment-2 run to plot intrinsic rewards for")
    run = runs[0]
    fig, axes = plt.subplots(len(EVENTS), 1, figsize=(8, 6), sharex=True)
    end = _end([run])
    for ax, event in zip(axes, EVENTS, strict=True):
        occurrences = run["run"]["events"].get(event, [])
        times = [t for t, _ in occurrences]
        rewards = [r for _, r in occurrences]
        ax.vlines(times, 0, rewards, color="black", linewidth=1)
        ax.set_ylim(0, 1.05 * max([1.0, *rewards]))
        ax.set_xlim(0, end)
        ax.set_title(f"{TITLES[event]} ({len(times)} occurrences)", fontsize=9)
    axes[1].set_ylabel("Intrinsic reward")
    axes[-1].set_xlabel(f"Time (robot seconds), seed {run.get('seed')}")
    return _save(fig, path)


def plot_event_times(runs: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Fig. 7: when each salient event happened (experiment 3), one row per seed. Raises
    :class:`PlotError` if there is no run."""
    if not runs:
        raise PlotError("no run to plot event times for")
    fig, axes = plt.subplots(len(EVENTS), 1, figsize=(8, 1.5 + 1.1 * len(EVENTS) * max(
        1, min(len(runs), 10) ** 0.5)), squeeze=False)
    end = _end(runs)
    for ax, event in zip(axes[:, 0], EVENTS, strict=True):
        _raster(ax, [[t for t, _ in r["run"]["events"].get(event, [])] for r in runs], end, "x")
        ax.set_yticklabels(_labels(runs) if len(runs) > 1 else [""])
        ax.set_title(TITLES[event], fontsize=9)
    axes[-1, 0].set_xlabel("Time (robot seconds)")
    return _save(fig, path)


def plot_threshold(lighting: dict[str, list[dict[str, Any]]], path: str | Path) -> Path:
    """Fig. 8: Approach Ball's nearness threshold against captures, bright vs dim light.
    Raises :class:`PlotError` if there are no lighting runs."""
    if not any(lighting.values()):
        raise PlotError("no lighting runs to plot the threshold for")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    styles = {"bright": ("-", "Bright light"), "dim": ("--", "Dim light")}
    for light, runs in lighting.items():
        style, label = styles[light]
        many = len(runs) > 1
        for i, r in enumerate(runs):
            trace = r["run"]["ball_threshold"]
            ax.step([c for c, _ in trace], [v / 16.0 for _, v in trace], style, where="post",
                    color="black", linewidth=0.6 if many else 1.5, alpha=0.25 if many else 1.0,
                    label=None if many or i else label)
        if many:
            captures, values = _threshold_grid(runs)
            q1, med, q3 = np.percentile(values / 16.0, [25, 50, 75], axis=0)
            ax.step(captures, med, style, where="post", color="black", linewidth=2.0,
                    label=f"{label}: median of {len(runs)} seeds, quartile band")
            ax.fill_between(captures, q1, q3, step="post", color="black", alpha=0.12,
                            linewidth=0)
    ax.set_xlabel("Number of times ball captured")
    ax.set_ylabel("Nearness threshold (pink pixels / 16)")
    ax.legend()
    return _save(fig, path)


def _threshold_grid(runs: Sequence[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """Each run's threshold after 0, 1, ... captures (seeds x captures), up to the most any run
    made; a run holds its last value after its own last capture."""
    traces = [r["run"]["ball_threshold"] for r in runs if r["run"]["ball_threshold"]]
    top = int(max(c for trace in traces for c, _ in trace))
    captures = np.arange(top + 1)
    rows = []
    for trace in traces:
        at = np.array([c for c, _ in trace], dtype=float)
        value = np.array([v for _, v in trace], dtype=float)
        rows.append(value[np.clip(np.searchsorted(at, captures, side="right") - 1, 0, None)])
    return captures, np.array(rows)


def _save(fig: Any, path: str | Path) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    log.info("wrote %s", out)
    return out


def make_plots(directory: str | Path, out: str | Path | None = None) -> list[Path]:
    """Every figure the results under ``directory`` support, written to ``out`` (default: the
    directory itself). Returns the files written. Raises :class:`PlotError` if ``directory`` is
    not one, holds no experiment results, or a results file cannot be read."""
    root = Path(directory)
    if not root.is_dir():
        raise PlotError(f"{root} is not a directory")
    dest = Path(out) if out is not None else root
    by_exp: dict[str, list[dict[str, Any]]] = {}
    lighting: dict[str, list[dict[str, Any]]] = {"bright": [], "dim": []}
    layout = {"1": root / "exp1", "2": root / "exp2", "3": root / "exp3"}
    if any(p.is_dir() for p in layout.values()) or (root / "lighting").is_dir():
        for exp, sub in layout.items():
            if sub.is_dir():
                by_exp[exp] = load_runs(sub)
        if (root / "lighting").is_dir():
            lighting = _lighting_runs(root / "lighting")
    else:
        light = _lighting_runs(root)
        if any(light.values()):
            lighting = light
        else:
            for r in load_runs(root):
                by_exp.setdefault(str(r.get("experiment")), []).append(r)
    written = []
    if any(by_exp.values()):
        written.append(plot_success_times(by_exp, dest / "fig5_successes.png"))
        if any(len(v) > 1 for v in by_exp.values()):
            written.append(plot_cumulative_successes(by_exp, dest / "fig5_cumulative.png"))
    if by_exp.get("2"):
        written.append(plot_intrinsic_rewards(by_exp["2"], dest / "fig6_intrinsic.png"))
    if by_exp.get("3"):
        written.append(plot_event_times(by_exp["3"], dest / "fig7_events.png"))
    if any(lighting.values()):
        written.append(plot_threshold(lighting, dest / "fig8_threshold.png"))
    elif by_exp.get("2"):  # a lone experiment 2 still shows its own threshold trace
        light = str(by_exp["2"][0].get("light", "bright"))
        written.append(plot_threshold({light: by_exp["2"][:1]}, dest / "fig8_threshold.png"))
    if not written:
        raise PlotError(f"no experiment results under {root}")
    return written

