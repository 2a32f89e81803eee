"""Seeded hill-climbing for one scalar option parameter (the paper's nearness threshold, Fig. 8).

The scheme is a one-dimensional Kohl & Stone-style finite-difference search, done in rounds:

1. around the current value theta, the candidates are theta - step, theta and theta + step
   (clipped to the bounds; a clipped candidate equal to theta is dropped);
2. each candidate is tried ``trials_per_candidate`` times, in a seeded random order, and each trial
   is scored by a cost the caller computes (the Aibo's Approach Ball: -threshold when the ball
   was kept, +threshold when it was lost); lower is better;
3. at the end of the round theta moves to the candidate with the lowest mean cost; when theta
   itself was best, the step shrinks by ``shrink`` (never below ``min_step``).

Averaging several trials per candidate is what lets it climb a noisy cost; shrinking only when the
centre wins lets it travel fast while far from the optimum and settle near it.
``trace`` holds theta after every trial, for plots like Fig. 8.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from protocols.errors import BadArgument, WrongState, WrongType


@dataclass(frozen=True)
class Trial:
    value: float  # parameter value used
    cost: float


class HillClimber:
    """Tune one scalar by trials: ``v = hc.propose()``, run the option with v, report its cost."""

    def __init__(
        self,
        initial: float,
        step: float,
        *,
        lower: float,
        upper: float,
        rng: np.random.Generator,
        trials_per_candidate: int = 3,
        shrink: float = 0.5,
        min_step: float | None = None,
    ) -> None:
        """Start at ``initial`` within [``lower``, ``upper``], trying ``initial`` +- ``step``.

        Raises :class:`~protocols.errors.BadArgument` if the bounds are not finite with
        ``lower < upper``, ``initial`` is outside them, ``step`` is not positive,
        ``trials_per_candidate`` is below 1, ``shrink`` is not in (0, 1) or ``min_step`` not in
        (0, ``step``]; :class:`~protocols.errors.WrongType` if ``rng`` is not a
        ``numpy.random.Generator``.
        """
        if not isinstance(rng, np.random.Generator):
            raise WrongType(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                            f"got {type(rng).__name__}")
        if not (math.isfinite(lower) and math.isfinite(upper)) or lower >= upper:
            raise BadArgument(f"need finite bounds lower < upper, got [{lower}, {upper}]")
        if not lower <= initial <= upper:
            raise BadArgument(f"initial value {initial} is outside [{lower}, {upper}]")
        if not step > 0.0:
            raise BadArgument(f"step must be > 0, got {step}")
        if trials_per_candidate < 1:
            raise BadArgument(f"trials_per_candidate must be >= 1, got {trials_per_candidate}")
        if not 0.0 < shrink < 1.0:
            raise BadArgument(f"shrink must be in (0, 1), got {shrink}")
        self.lower, self.upper = float(lower), float(upper)
        self.min_step = step / 64.0 if min_step is None else float(min_step)
        if not 0.0 < self.min_step <= step:
            raise BadArgument(f"min_step must be in (0, step], got {self.min_step}")
        self.value = float(initial)
        self.step = float(step)
        self.trials_per_candidate = trials_per_candidate
        self.shrink = shrink
        self.rng = rng
        self.trace: list[float] = []  # theta after each reported trial
        self.history: list[Trial] = []
        self._queue: list[float] = []  # candidate values still to try this round
        self._costs: dict[float, list[float]] = {}
        self._pending: float | None = None

    @property
    def converged(self) -> bool:
        """The step has shrunk to min_step."""
        return self.step <= self.min_step

    def propose(self) -> float:
        """Value to use for the next trial (the same one until :meth:`report` is called)."""
        if self._pending is None:
            if not self._queue:
                self._start_round()
            self._pending = self._queue.pop()
        return self._pending

    def report(self, cost: float) -> None:
        """Score the trial of the last proposed value (lower is better).

        Raises :class:`~protocols.errors.WrongState` if no value was proposed since the last
        report, :class:`~protocols.errors.BadArgument` if ``cost`` is not finite.
        """
        if self._pending is None:
            raise WrongState("report() without a proposed trial; call propose() first")
        cost = float(cost)
        if not math.isfinite(cost):
            raise BadArgument(f"cost must be finite, got {cost}")
        value, self._pending = self._pending, None
        self._costs[value].append(cost)
        self.history.append(Trial(value, cost))
        if not self._queue:
            self._end_round()
        self.trace.append(self.value)

    def run(self, cost_of: Callable[[float], float], trials: int) -> float:
        """Convenience loop: ``trials`` proposals scored by ``cost_of``; returns the final value."""
        for _ in range(trials):
            self.report(cost_of(self.propose()))
        return self.value

    def _start_round(self) -> None:
        candidates = {self.value}
        for v in (self.value - self.step, self.value + self.step):
            candidates.add(min(max(v, self.lower), self.upper))
        self._costs = {v: [] for v in sorted(candidates)}
        queue = [v for v in self._costs for _ in range(self.trials_per_candidate)]
        order = self.rng.permutation(len(queue))
        self._queue = [queue[int(i)] for i in order]

    def _end_round(self) -> None:
        means = {v: sum(c) / len(c) for v, c in self._costs.items()}
        best = min(means, key=lambda v: (means[v], v != self.value))  # ties keep theta
        if best == self.value:
            self.step = max(self.step * self.shrink, self.min_step)
        else:
            self.value = best
