"""Hill-climbing of one option parameter: convergence on a noisy cost, bounds, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from brain.core.hillclimb import HillClimber, Trial
from protocols.errors import BadArgument, WrongState


def noisy_bowl(optimum: float, noise: float, seed: int):
    rng = np.random.default_rng(seed)
    return lambda v: (v - optimum) ** 2 + rng.normal(0.0, noise)


def climber(seed=0, initial=0.0, **kwargs) -> HillClimber:
    kwargs = {"step": 2.0, "lower": -10.0, "upper": 10.0, **kwargs}
    return HillClimber(initial, rng=np.random.default_rng(seed), **kwargs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_converges_to_the_minimum_of_a_noisy_cost(seed):
    hc = climber(seed)
    final = hc.run(noisy_bowl(3.7, noise=0.5, seed=seed + 10), trials=400)
    assert final == pytest.approx(3.7, abs=0.35)
    assert hc.converged
    assert len(hc.trace) == len(hc.history) == 400
    # It climbed: the first trials were far from the optimum, the last ones are near it.
    assert abs(hc.trace[5] - 3.7) > 2.0 and abs(np.mean(hc.trace[-50:]) - 3.7) < 0.35


def test_respects_bounds_when_the_optimum_lies_outside():
    hc = climber(initial=8.0, upper=9.0)
    hc.run(noisy_bowl(15.0, noise=0.1, seed=0), trials=120)
    assert hc.value == 9.0
    assert all(-10.0 <= t.value <= 9.0 for t in hc.history)
    assert max(t.value for t in hc.history) == 9.0


def test_seeded_runs_are_reproducible():
    def trace(seed):
        hc = climber(seed)
        hc.run(noisy_bowl(-4.0, noise=1.0, seed=99), trials=150)
        return hc.trace, hc.history

    assert trace(3) == trace(3)
    assert trace(3)[1] != trace(4)[1]  # a different seed tries the candidates in another order


def test_propose_report_protocol():
    hc = climber(trials_per_candidate=2)
    v = hc.propose()
    assert hc.propose() == v  # pending until reported
    hc.report(1.0)
    assert hc.history == [Trial(v, 1.0)] and hc.trace == [0.0]
    with pytest.raises(WrongState, match="propose"):
        hc.report(2.0)
    hc.propose()
    with pytest.raises(BadArgument, match="finite"):
        hc.report(float("nan"))
    # One round tries theta - step, theta and theta + step twice each.
    hc = climber(trials_per_candidate=2)
    values = []
    for _ in range(6):
        values.append(hc.propose())
        hc.report(abs(values[-1] - 2.0))
    assert sorted(values) == [-2.0, -2.0, 0.0, 0.0, 2.0, 2.0]
    assert hc.value == 2.0 and hc.trace[-1] == 2.0 and hc.trace[:5] == [0.0] * 5


def test_step_shrinks_only_when_the_centre_wins():
    hc = climber(initial=1.0, step=1.0, trials_per_candidate=1, shrink=0.5, min_step=0.25)
    hc.run(lambda v: abs(v - 1.0), trials=3)
    assert hc.value == 1.0 and hc.step == 0.5
    hc.run(lambda v: abs(v - 1.0), trials=9)
    assert hc.step == 0.25 and hc.converged


@pytest.mark.parametrize(
    "kwargs",
    [dict(lower=1.0, upper=1.0), dict(initial=11.0), dict(step=0.0), dict(trials_per_candidate=0),
     dict(shrink=1.0), dict(min_step=3.0), dict(lower=float("-inf"))],
)
def test_bad_settings_are_rejected(kwargs):
    with pytest.raises(BadArgument):
        climber(**kwargs)
