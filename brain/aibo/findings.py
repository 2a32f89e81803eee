"""The paper's findings as effects over seeds: an estimate, its 95% bootstrap interval, and the
number of seeds in which it holds.

Every finding compares per-seed values: two experiments paired by seed where both ran the seed
(the same room, the same reset noise; experiment 3 minus experiment 1), or two values of one run
(experiment 2's two fall-off times, the lighting study's dim and bright thresholds). The effect is
the mean of the per-seed differences; its interval is scipy's BCa bootstrap of that mean over the
seeds, with a fixed seed of its own so that a report is reproducible. A finding *holds* when its
interval excludes zero on the side the paper claims ("better"), or, for a claim that one setting
is not worse, when its interval does not lie wholly on the wrong side ("not worse"). A time that a
run never reached counts as the run's end, so a seed that never succeeds cannot look early.

Results are read from a directory laid out by ``aibo experiment all`` (``exp1/``, ``exp2/``,
``exp3/``, ``lighting/``, each with ``seed_<S>/results.json``): :func:`load_runs`, then
:func:`findings`, then :func:`markdown`. An ablation (:func:`ablation`) sets the findings of
several such directories side by side, each learner change against a baseline on the same seeds;
:func:`side_by_side` sets them side by side unpaired, each on its own seeds.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy import stats

from brain.aibo.experiments import RESULTS
from brain.aibo.state import ARRIVE_AT_SOUND, ARRIVE_WITH_BALL, EVENTS
from protocols.errors import BadArgument

__all__ = ["CONFIDENCE", "Finding", "ablation", "findings", "load_runs",
           "malformed_as_bad_argument", "markdown", "mean_band", "paired", "run_end", "seeds_of",
           "side_by_side", "sound_legs"]

CONFIDENCE = 0.95
RESAMPLES = 9999
_BOOTSTRAP_SEED = 20041213  # the interval's own random stream (fixed: reports reproduce)
DIRECTORIES = {"1": "exp1", "2": "exp2", "3": "exp3", "lighting": "lighting"}

Run = Mapping[str, Any]
Runs = Mapping[int, Run]  # seed -> results.json


@dataclass(frozen=True)
class Finding:
    """One claim, measured: the mean per-seed ``effect`` with its interval [low, high]."""

    claim: str  # what the paper says, in a line
    effect: str  # what is measured, with its unit
    kind: Literal["better", "not worse"]
    direction: int  # +1: the claim expects the effect above zero; -1: below
    estimate: float
    low: float
    high: float
    n: int  # seeds measured
    seeds_holding: int  # seeds whose own difference lies on the claimed side of zero

    @property
    def holds(self) -> bool:
        """The interval excludes zero on the claimed side ("better"), or does not lie wholly
        on the other side ("not worse"). False without an interval (fewer than two seeds)."""
        if self.n < 2 or math.isnan(self.low):
            return False
        lo, hi = sorted((self.direction * self.low, self.direction * self.high))
        return lo > 0.0 if self.kind == "better" else hi >= 0.0


def paired(differences: Sequence[float], claim: str, effect: str, *, direction: int,
           kind: Literal["better", "not worse"] = "better") -> Finding:
    """The finding for per-seed ``differences``: their mean, its BCa bootstrap interval, and the
    seeds on the claimed side of zero (a "not worse" claim counts zero as holding).

    Raises :class:`~protocols.errors.BadArgument` if ``direction`` is not +1 or -1, ``kind``
    is unknown, or a difference is not finite.
    """
    if direction not in (1, -1):
        raise BadArgument(f"direction must be +1 or -1, got {direction!r}")
    if kind not in ("better", "not worse"):
        raise BadArgument(f"kind must be 'better' or 'not worse', got {kind!r}")
    d = np.asarray(differences, dtype=float)
    if not np.all(np.isfinite(d)):
        raise BadArgument(f"{effect}: every per-seed difference must be finite, got {d.tolist()}")
    n = int(d.size)
    side = direction * d
    holding = int(np.sum(side > 0.0) if kind == "better" else np.sum(side >= 0.0))
    if n == 0:
        return Finding(claim, effect, kind, direction, math.nan, math.nan, math.nan, 0, 0)
    estimate = float(d.mean())
    if n < 2:
        low = high = math.nan
    elif np.all(d == d[0]):  # no spread: the bootstrap has nothing to resample
        low = high = estimate
    else:
        ci = stats.bootstrap((d,), np.mean, confidence_level=CONFIDENCE, n_resamples=RESAMPLES,
                             method="BCa", random_state=np.random.default_rng(_BOOTSTRAP_SEED)
                             ).confidence_interval
        low, high = float(ci.low), float(ci.high)
        if math.isnan(low) or math.isnan(high):  # BCa degenerate (e.g. one outlier): percentile
            ci = stats.bootstrap((d,), np.mean, confidence_level=CONFIDENCE,
                                 n_resamples=RESAMPLES, method="percentile",
                                 random_state=np.random.default_rng(_BOOTSTRAP_SEED)
                                 ).confidence_interval
            low, high = float(ci.low), float(ci.high)
    return Finding(claim, effect, kind, direction, estimate, low, high, n, holding)


def mean_band(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over the seeds (axis 0) of ``samples`` (seeds x points) and its 95% percentile
    bootstrap band at each point (the band is the mean itself with fewer than two seeds).

    Raises :class:`~protocols.errors.BadArgument` if ``samples`` is not two-dimensional.
    """
    x = np.asarray(samples, dtype=float)
    if x.ndim != 2:
        raise BadArgument(f"samples must be seeds x points, got shape {x.shape}")
    mean = x.mean(axis=0)
    if x.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    ci = stats.bootstrap((x,), np.mean, axis=0, confidence_level=CONFIDENCE,
                         n_resamples=RESAMPLES, method="percentile", vectorized=True,
                         random_state=np.random.default_rng(_BOOTSTRAP_SEED)).confidence_interval
    flat = np.all(x == x[:1], axis=0)  # no spread at a point: the band is its value
    return mean, np.where(flat, mean, ci.low), np.where(flat, mean, ci.high)


# ---------------------------------------------------------------------------- per-run values


def run_end(run: Run) -> float:
    return float(run["minutes"]) * 60.0


def first_success(run: Run) -> float:
    """Robot seconds to the first pat; the run's end if there was none."""
    t = run["metrics"]["first_success"]
    return run_end(run) if t is None else float(t)


def successes(run: Run) -> float:
    return float(run["metrics"]["successes"])


def late_successes(run: Run) -> float:
    """Pats in the run's second half (Fig. 5: consistent once bootstrapped)."""
    end = run_end(run)
    return float(sum(end / 2.0 < t <= end for t in run["run"]["successes"]))


def sound_legs(run: Run, until: float | None = None) -> float:
    """Sound legs (the ball brought to the sound) up to robot s ``until`` (default the run's
    end, as its pats are counted: a skill may end after it)."""
    until = run_end(run) if until is None else until
    return float(sum(t <= until for t, _ in run["run"]["events"].get(ARRIVE_WITH_BALL, [])))


def early_sound_legs(run: Run) -> float:
    """Sound legs in the run's first half."""
    return sound_legs(run, run_end(run) / 2.0)


def first_event(event: str) -> Callable[[Run], float]:
    """Robot seconds to the event's first occurrence (logged in every experiment, with no
    reward where it is not salient); the run's end if it never happened within the run."""
    def value(run: Run) -> float:
        t = run["metrics"]["first_event"][event]
        return run_end(run) if t is None else min(float(t), run_end(run))

    return value


def falloff(event: str) -> Callable[[Run], float]:
    def value(run: Run) -> float:
        t = run["metrics"]["falloff"][event]
        return run_end(run) if t is None else float(t)

    return value


def _between(a: Runs, b: Runs, value: Callable[[Run], float]) -> list[float]:
    """value(a) - value(b) for each seed both ran, in seed order."""
    return [value(a[s]) - value(b[s]) for s in sorted(set(a) & set(b))]


@contextlib.contextmanager
def malformed_as_bad_argument(what: str) -> Iterator[None]:
    """Results without what a reader reads (a missing key or entry, a wrong type) as one
    BadArgument saying ``what``; a BadArgument of the reader's own passes unchanged."""
    try:
        yield
    except BadArgument:
        raise
    except (AttributeError, IndexError, KeyError, TypeError, ValueError) as err:
        raise BadArgument(f"{what} ({type(err).__name__}: {err})") from None


def findings(runs: Mapping[str, Runs]) -> list[Finding]:
    """The issue's findings from per-seed results of experiments "1", "2", "3" and "lighting"
    (any may be missing: its findings are left out).

    Raises :class:`~protocols.errors.BadArgument` if a results file lacks what a finding reads.
    """
    with malformed_as_bad_argument("a results file lacks what the findings read"):
        return _findings(runs)


def _findings(runs: Mapping[str, Runs]) -> list[Finding]:
    out = []
    e1, e2, e3, light = (runs.get(k, {}) for k in ("1", "2", "3", "lighting"))
    if e1 and e3:
        out += [
            paired(_between(e3, e1, first_success),
                   "learned options bootstrap the task: exp 3's first pat comes earlier",
                   "exp 3 - exp 1, first pat (robot s)", direction=-1),
            paired(_between(e3, e1, successes),
                   "with the options, no fewer pats (Fig. 5c against 5a)",
                   "exp 3 - exp 1, pats in the run", direction=+1),
            paired(_between(e3, e1, late_successes),
                   "fairly consistent thereafter: more pats in the second half",
                   "exp 3 - exp 1, pats in the run's second half", direction=+1),
        ]
        # Fig. 7: with the loaded options "the Aibo achieved all three salient events quite
        # early"; measured against experiment 1, which meets the same events without options.
        out += [paired(_between(e3, e1, first_event(e)),
                       f"the loaded options reach their events early (Fig. 7): {e}",
                       f"exp 3 - exp 1, first {e} (robot s)", direction=-1) for e in EVENTS]
        # Chosen in session 9 after exploring the tuning seeds (EXPERIMENTS.md): the options
        # cover the task up to the sound, so that is where a bootstrap would show first.
        out.append(paired(_between(e3, e1, early_sound_legs),
                          "the loaded options take the ball to the sound more often early",
                          "exp 3 - exp 1, sound legs in the run's first half", direction=+1))
    if e1 and e2:
        out.append(paired(_between(e2, e1, successes),
                          "learning options while playing does not impede the task much",
                          "exp 2 - exp 1, pats in the run", direction=+1, kind="not worse"))
    if e2:
        seeds = sorted(e2)
        out.append(paired([falloff(ARRIVE_AT_SOUND)(e2[s]) - falloff(ARRIVE_WITH_BALL)(e2[s])
                           for s in seeds],
                          "the simple event bores first (Fig. 6)",
                          "exp 2, reward fall-off: sound - sound with ball (robot s)",
                          direction=-1))
    if light:
        seeds = sorted(light)
        out.append(paired([float(light[s]["metrics"]["dim_minus_bright"]) for s in seeds],
                          "dim light ends with a lower Approach Ball threshold (Fig. 8)",
                          "lighting, final threshold: dim - bright (px)", direction=-1))
    return out


# ---------------------------------------------------------------------------- files and text


def load_runs(directory: str | Path) -> dict[str, dict[int, dict[str, Any]]]:
    """Per-seed results under ``directory`` (the layout of ``aibo experiment all``): experiment
    -> seed -> results. Experiments without a sub-directory are left out.

    Raises :class:`~protocols.errors.BadArgument` if ``directory`` holds none of them, or a
    results file is not readable JSON with a seed.
    """
    root = Path(directory)
    out: dict[str, dict[int, dict[str, Any]]] = {}
    for which, sub in DIRECTORIES.items():
        for path in sorted((root / sub).glob(f"seed_*/{RESULTS}")):
            try:
                with open(path, encoding="utf-8") as fh:
                    res = json.load(fh)
                seed = int(res["seed"])
            except (OSError, ValueError, KeyError, TypeError) as err:
                raise BadArgument(f"{path}: not a results file with a seed ({err})") from None
            out.setdefault(which, {})[seed] = res
    if not out:
        raise BadArgument(f"{root} holds no results of experiments "
                          f"({', '.join(d + '/seed_*/' + RESULTS for d in DIRECTORIES.values())})")
    return out


def seeds_of(runs: Mapping[str, Runs]) -> list[int]:
    """Every seed any experiment in ``runs`` ran, in order."""
    return sorted({seed for by_seed in runs.values() for seed in by_seed})


def _number(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.3g}" if abs(x) < 10 else f"{x:.0f}"


def markdown(found: Sequence[Finding]) -> str:
    """The findings as a markdown table: effect, interval, seeds holding, verdict."""
    pct = round(100 * CONFIDENCE)
    lines = [f"| finding | effect | mean [{pct}% CI] | seeds holding | holds |",
             "|---|---|---|---|---|"]
    for f in found:
        verdict = ("yes" if f.holds else "no") + (" (not worse)" if f.kind == "not worse" else "")
        lines.append(f"| {f.claim} | {f.effect} | {_number(f.estimate)} "
                     f"[{_number(f.low)}, {_number(f.high)}] | {f.seeds_holding} of {f.n} | "
                     f"{verdict} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- ablations

# What a learner change does to each experiment itself, paired by seed against the baseline:
# (experiment, label, per-run value, the better direction).
_CHANGES: tuple[tuple[str, str, Callable[[Run], float], int], ...] = (
    ("1", "exp 1 pats", successes, +1),
    ("1", "exp 1 first pat (robot s)", first_success, -1),
    ("2", "exp 2 pats", successes, +1),
    ("3", "exp 3 pats", successes, +1),
    ("3", "exp 3 first pat (robot s)", first_success, -1),
    ("3", "exp 3 pats in the second half", late_successes, +1),
)


def _cell(f: Finding) -> str:
    """An effect, its interval and seeds holding; bold when the finding holds."""
    text = f"{_number(f.estimate)} [{_number(f.low)}, {_number(f.high)}] {f.seeds_holding}/{f.n}"
    return f"**{text}**" if f.holds else text


def _reached(runs: Mapping[str, Runs], which: str) -> str:
    """Executions of at least two skills, over all seeds, that reached their option's event."""
    done = total = 0
    for res in runs.get(which, {}).values():
        for per in res["metrics"].get("option_executions", {}).values():
            done, total = done + per["reached"], total + per["executions"]
    return f"{done}/{total} ({100 * done / total:.0f}%)" if total else "-"


def side_by_side(settings: Mapping[str, Mapping[str, Runs]]) -> str:
    """Markdown: each finding (a row, in the order the settings first measure them) under every
    setting (a column), each over its own seeds and unpaired, e.g. a tuning run beside its
    confirmation on other seeds. A setting that cannot measure a finding (it lacks an
    experiment) shows "-".

    Raises :class:`~protocols.errors.BadArgument` without a setting, a setting named with a
    ``|`` (it would split the table), no finding in any setting, or as :func:`findings` does.
    """
    if not settings:
        raise BadArgument("side_by_side needs at least one setting")
    if any("|" in n for n in settings):
        raise BadArgument(f"a setting's name cannot hold '|': {list(settings)}")
    names = list(settings)
    found = {n: {f.effect: f for f in findings(runs)} for n, runs in settings.items()}
    rows_of: dict[str, Finding] = {}
    for n in names:
        for effect, f in found[n].items():
            rows_of.setdefault(effect, f)
    if not rows_of:
        raise BadArgument(f"no finding can be measured in any of {names}: each needs two "
                          "experiments paired by seed, experiment 2, or the lighting study")
    rows = ["| finding (effect) | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for effect, f in rows_of.items():
        cells = [_cell(found[n][effect]) if effect in found[n] else "-" for n in names]
        rows.append(f"| {f.claim} ({effect}) | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def ablation(base: Mapping[str, Runs], variants: Mapping[str, Mapping[str, Runs]],
             shared: Sequence[str] = ()) -> str:
    """Markdown: each finding under the baseline and under each variant (a learner change, or
    several), then what each variant changes in every experiment against the baseline, paired by
    seed, then how many learned-option executions reached their events. A variant without one
    of the ``shared`` experiments (one its change cannot touch, e.g. experiment 1 has no learned
    options) uses the baseline's runs of it, marked "= baseline".

    Raises :class:`~protocols.errors.BadArgument` if a variant shares no seed with the baseline
    or is called "baseline", or ``shared`` names an unknown experiment.
    """
    if set(shared) - set(DIRECTORIES):
        raise BadArgument(f"shared experiments must be among {sorted(DIRECTORIES)}, got "
                          f"{sorted(shared)}")
    if "baseline" in variants:
        raise BadArgument("a variant cannot be called 'baseline'")
    names = list(variants)
    merged = {}
    for name, runs in variants.items():
        if not set(seeds_of(runs)) & set(seeds_of(base)):
            raise BadArgument(f"{name}: no seed in common with the baseline")
        taken = {k: base[k] for k in shared if k in base and k not in runs}
        merged[name] = {**runs, **taken}
    rows = side_by_side({"baseline": base, **merged}).splitlines()
    rows += ["", "Each change against the baseline, paired by seed (variant - baseline; seeds "
             "where the variant is better):", "", "| | " + " | ".join(names) + " |",
             "|---|" + "---|" * len(names)]
    for which, label, value, direction in _CHANGES:
        if which not in base:
            continue
        cells = []
        for n in names:
            if which not in variants[n]:
                cells.append("= baseline" if which in shared else "-")
                continue
            f = paired(_between(variants[n][which], base[which], value), label, label,
                       direction=direction)
            cells.append(_cell(f))
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    rows += ["", "Executions of learned options (two skills or more) that reached their "
             "event, all seeds:", "", "| | baseline | " + " | ".join(names) + " |",
             "|---|" + "---|" * (len(names) + 1)]
    for which in ("2", "3"):
        rows.append(f"| exp {which} | {_reached(base, which)} | "
                    + " | ".join(_reached(merged[n], which) for n in names) + " |")
    return "\n".join(rows) + "\n"
