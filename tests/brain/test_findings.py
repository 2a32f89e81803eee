"""Findings as effects over seeds: paired differences, bootstrap intervals, verdicts, reports."""

from __future__ import annotations

import json

import numpy as np
import pytest

from brain.aibo.findings import Finding, findings, late_successes, load_runs, markdown, paired
from brain.aibo.state import ACQUIRE_BALL, ARRIVE_AT_SOUND, ARRIVE_WITH_BALL, EVENTS
from protocols.errors import BadArgument


def run(seed: int, pats: list[float], minutes: float = 30.0, falloff=(None, None),
        dim_minus_bright: float | None = None, first_event: dict | None = None) -> dict:
    """The parts of a results.json the findings read."""
    if dim_minus_bright is not None:
        return {"seed": seed, "minutes": minutes, "metrics": {"dim_minus_bright": dim_minus_bright}}
    return {
        "seed": seed, "minutes": minutes,
        "metrics": {"successes": len(pats), "first_success": pats[0] if pats else None,
                    "falloff": {ARRIVE_AT_SOUND: falloff[0], ARRIVE_WITH_BALL: falloff[1]},
                    "first_event": first_event or {e: None for e in EVENTS}},
        "run": {"successes": pats, "events": {}},
    }


def test_a_clear_effect_holds_with_an_interval_around_its_mean():
    rng = np.random.default_rng(1)
    d = (-100.0 + 30.0 * rng.standard_normal(30)).tolist()
    f = paired(d, "earlier", "a - b (s)", direction=-1)
    assert f.n == 30 and f.estimate == pytest.approx(np.mean(d))
    assert f.low < f.estimate < f.high < 0.0
    assert f.holds and f.seeds_holding == sum(x < 0 for x in d)
    assert paired(d, "earlier", "a - b (s)", direction=-1) == f  # its own fixed stream
    assert not paired(d, "later", "a - b (s)", direction=+1).holds


def test_noise_around_zero_does_not_hold_but_is_not_worse():
    d = [3.0, -2.0, 1.0, -4.0, 2.0, 0.0, -1.0, 1.0]
    assert not paired(d, "more", "x", direction=+1).holds
    f = paired(d, "not fewer", "x", direction=+1, kind="not worse")
    assert f.low < 0.0 < f.high and f.holds
    assert f.seeds_holding == sum(x >= 0 for x in d)  # ties hold for a "not worse" claim
    assert not paired([-3.0, -4.0, -5.0, -3.5, -4.5], "not fewer", "x", direction=+1,
                      kind="not worse").holds


def test_degenerate_samples():
    same = paired([2.0, 2.0, 2.0], "more", "x", direction=+1)
    assert (same.low, same.estimate, same.high) == (2.0, 2.0, 2.0) and same.holds
    one = paired([5.0], "more", "x", direction=+1)
    assert one.n == 1 and np.isnan(one.low) and not one.holds
    assert paired([], "more", "x", direction=+1).n == 0
    with pytest.raises(BadArgument, match="direction"):
        paired([1.0], "c", "x", direction=0)
    with pytest.raises(BadArgument, match="kind"):
        paired([1.0], "c", "x", direction=1, kind="maybe")  # type: ignore[arg-type]
    with pytest.raises(BadArgument, match="finite"):
        paired([1.0, float("nan")], "c", "x", direction=1)


def test_findings_pair_experiments_by_seed_and_count_never_as_the_end():
    e1 = {s: run(s, [400.0 + 10 * s, 1500.0]) for s in range(6)}
    e1[6] = run(6, [])  # no pat: its first pat counts at 1800 s
    e3 = {s: run(s, [200.0 + 10 * s, 1000.0, 1200.0]) for s in range(7)}
    e3[99] = run(99, [10.0])  # only in exp 3: not paired
    e2 = {s: run(s, [900.0], falloff=(600.0 + s, None)) for s in range(5)}
    light = {s: run(s, [], dim_minus_bright=-500.0 - 50 * s) for s in range(5)}
    found = {f.effect: f for f in findings({"1": e1, "2": e2, "3": e3, "lighting": light})}
    first = found["exp 3 - exp 1, first pat (robot s)"]
    assert first.n == 7 and first.seeds_holding == 7
    assert first.estimate == pytest.approx((6 * -200.0 + (200.0 + 60 - 1800.0)) / 7)
    assert found["exp 3 - exp 1, pats in the run"].estimate == pytest.approx((6 * 1 + 3) / 7)
    late = found["exp 3 - exp 1, pats in the run's second half"]
    assert late.estimate == pytest.approx((6 * 1 + 2) / 7)  # exp 3: 1000, 1200 s; exp 1: 1500 s
    assert found["exp 2 - exp 1, pats in the run"].kind == "not worse"
    fall = found["exp 2, reward fall-off: sound - sound with ball (robot s)"]
    assert fall.estimate == pytest.approx(np.mean([600.0 + s - 1800.0 for s in range(5)]))
    assert fall.holds and found["lighting, final threshold: dim - bright (px)"].holds
    assert findings({"2": e2}) == [fall]


def test_fig7_pairs_each_events_first_time_and_counts_never_as_the_end():
    e1 = {s: run(s, [], first_event={ACQUIRE_BALL: 50.0 + s, ARRIVE_AT_SOUND: 100.0,
                                     ARRIVE_WITH_BALL: None}) for s in range(5)}
    e3 = {s: run(s, [], first_event={ACQUIRE_BALL: 30.0, ARRIVE_AT_SOUND: 100.0 + s,
                                     ARRIVE_WITH_BALL: 200.0 + s}) for s in range(5)}
    found = {f.effect: f for f in findings({"1": e1, "3": e3})}
    ball = found["exp 3 - exp 1, first acquire_ball (robot s)"]
    assert ball.estimate == pytest.approx(-22.0) and ball.holds and ball.seeds_holding == 5
    sound = found["exp 3 - exp 1, first arrive_at_sound (robot s)"]
    assert sound.estimate == pytest.approx(2.0) and not sound.holds and sound.seeds_holding == 0
    legs = found["exp 3 - exp 1, first arrive_at_sound_with_ball (robot s)"]
    assert legs.estimate == pytest.approx(202.0 - 1800.0) and legs.holds  # exp 1 never: 1800 s
    assert legs.claim == "the loaded options reach their events early (Fig. 7): " + ARRIVE_WITH_BALL


def test_sound_legs_of_the_first_half_are_paired_by_seed():
    def legs(seed, times):
        r = run(seed, [])
        r["run"]["events"] = {ARRIVE_WITH_BALL: [[t, 0.0] for t in times]}
        return r

    e1 = {s: legs(s, [800.0, 1000.0]) for s in range(4)}
    e3 = {s: legs(s, [100.0, 500.0, 900.0, 1700.0][: 2 + s % 2]) for s in range(4)}
    early = {f.effect: f for f in findings({"1": e1, "3": e3})}[
        "exp 3 - exp 1, sound legs in the run's first half"]
    assert early.estimate == pytest.approx(1.5) and early.holds  # 900 s is still the first half
    assert early.seeds_holding == 4


def test_late_successes_counts_the_second_half_only():
    # 900 s is the half (not after it), 1900 s past the run's end
    assert late_successes(run(0, [100.0, 900.0, 901.0, 1800.0, 1900.0])) == 2.0


def test_report_from_a_results_directory(tmp_path):
    for which, sub in (("1", "exp1"), ("3", "exp3")):
        for s in range(4):
            path = tmp_path / sub / f"seed_{s}" / "results.json"
            path.parent.mkdir(parents=True)
            pats = [300.0 + 50 * s] if which == "1" else [100.0 + 40 * s, 1000.0]
            path.write_text(json.dumps(run(s, pats)))
    runs = load_runs(tmp_path)
    assert set(runs) == {"1", "3"} and sorted(runs["3"]) == [0, 1, 2, 3]
    table = markdown(findings(runs))
    lines = table.splitlines()
    assert len(lines) == 2 + 3 + len(EVENTS) + 1
    assert lines[0].startswith("| finding | effect | mean [95% CI]")
    assert "| 4 of 4 | yes |" in lines[2]  # first pat: earlier in every seed
    (tmp_path / "exp1" / "seed_0" / "results.json").write_text("{not json")
    with pytest.raises(BadArgument, match="not a results file"):
        load_runs(tmp_path)
    with pytest.raises(BadArgument, match="holds no results"):
        load_runs(tmp_path / "empty")


def test_a_finding_without_an_interval_never_holds():
    f = Finding("c", "x", "better", 1, 1.0, float("nan"), float("nan"), 3, 3)
    assert not f.holds


def test_mean_band_brackets_the_mean_and_collapses_without_spread():
    from brain.aibo.findings import mean_band

    x = np.array([[0.0, 1.0, 2.0], [0.0, 3.0, 2.0], [0.0, 2.0, 5.0], [0.0, 2.0, 3.0]])
    mean, low, high = mean_band(x)
    assert mean.tolist() == [0.0, 2.0, 3.0]
    assert low[0] == high[0] == 0.0 and np.all(low[1:] < mean[1:]) and np.all(mean[1:] < high[1:])
    one = mean_band(x[:1])
    assert one[0].tolist() == one[1].tolist() == one[2].tolist() == [0.0, 1.0, 2.0]
    with pytest.raises(BadArgument, match="seeds x points"):
        mean_band(np.zeros(3))


def test_many_seed_figures(tmp_path):
    pytest.importorskip("matplotlib")
    from brain.aibo.plots import make_plots

    rng = np.random.default_rng(3)
    for sub, rate in (("exp1", 3), ("exp3", 5)):
        for s in range(6):
            pats = sorted(rng.uniform(0, 1800, rng.poisson(rate)).tolist())
            res = {**run(s, pats), "experiment": sub[-1], "robot_seconds": 1800.0}
            res["run"]["events"] = {}
            path = tmp_path / sub / f"seed_{s}" / "results.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(res))
    for s in range(6):
        for light, drift in (("bright", 40), ("dim", -40)):
            trace = [[0, 4000]] + [[c, 4000 + drift * c + int(rng.integers(-60, 60))]
                                   for c in range(1, 4 + s)]
            res = {**run(s, []), "robot_seconds": 1800.0, "experiment": "2"}
            res["run"].update(events={}, ball_threshold=trace)
            path = tmp_path / "lighting" / f"seed_{s}" / light / "results.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(res))
    names = sorted(p.name for p in make_plots(tmp_path))
    assert names == ["fig5_cumulative.png", "fig5_successes.png", "fig7_events.png",
                     "fig8_threshold.png"]
    assert all((tmp_path / n).stat().st_size > 10_000 for n in names)


def test_aibo_report_writes_the_findings(tmp_path, capsys):
    from aibo_cli import main

    for sub, base in (("exp1", 500.0), ("exp3", 200.0)):
        for s in range(5):
            path = tmp_path / sub / f"seed_{s}" / "results.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(run(s, [base + 30 * s])))
    assert main(["report", str(tmp_path), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"Findings of `{tmp_path}`: 5 seeds (0-4), 30 robot minutes a run; "
                          "experiments 1, 3.")
    assert (tmp_path / "findings.md").read_text() in out
    assert "| exp 3 - exp 1, first pat (robot s) | -300 [-300, -300] | 5 of 5 | yes |" in out
    assert main(["report", str(tmp_path / "nothing")]) == 2
    assert "holds no results" in capsys.readouterr().err


def write_runs(root, sub: str, pats_of) -> None:
    for s in range(5):
        path = root / sub / f"seed_{s}" / "results.json"
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps(run(s, pats_of(s))))


def test_an_ablation_sets_the_findings_side_by_side_and_pairs_each_change(tmp_path, capsys):
    from aibo_cli import main
    from brain.aibo.findings import ablation

    base, fix = tmp_path / "base", tmp_path / "fix"
    write_runs(base, "exp1", lambda s: [500.0 + 30 * s])
    write_runs(base, "exp3", lambda s: [520.0 + 30 * s])
    write_runs(fix, "exp3", lambda s: [200.0 + 30 * s, 900.0])  # exp 1 untouched by the fix
    runs, variant = load_runs(base), load_runs(fix)
    table = ablation(runs, {"fix": variant}, shared=["1"])
    lines = table.splitlines()
    assert lines[0] == "| finding (effect) | baseline | fix |"
    first = next(line for line in lines if "first pat (robot s)) |" in line)
    assert first.endswith("| 20 [20, 20] 0/5 | **-300 [-300, -300] 5/5** |")
    assert "| exp 1 pats | = baseline |" in lines
    assert "| exp 3 first pat (robot s) | **-320 [-320, -320] 5/5** |" in lines
    assert "| exp 3 pats | **1 [1, 1] 5/5** |" in lines
    # without shared experiments a variant's missing experiment is missing, not the baseline's
    alone = ablation(runs, {"fix": variant}).splitlines()
    assert next(line for line in alone if "first pat (robot s)) |" in line).endswith("| - |")
    assert "| exp 1 pats | - |" in alone
    with pytest.raises(BadArgument, match="no seed in common"):
        ablation(runs, {"other": {"3": {99: variant["3"][0]}}})
    with pytest.raises(BadArgument, match="shared"):
        ablation(runs, {"fix": variant}, shared=["4"])
    with pytest.raises(BadArgument, match="baseline"):
        ablation(runs, {"baseline": variant})
    out = tmp_path / "ablation.md"
    assert main(["ablation", str(base), f"fix={fix}", "--shared", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed == out.read_text()
    assert "bold: holds; a variant without experiment 1 uses" in printed
    assert main(["ablation", str(base), "fix"]) == 2
    assert "NAME=DIR" in capsys.readouterr().err
    assert main(["ablation", str(base), f"fix={tmp_path / 'none'}"]) == 2


def test_compare_sets_runs_on_different_seeds_side_by_side_unpaired(tmp_path, capsys):
    from aibo_cli import main
    from brain.aibo.findings import side_by_side

    tuning, confirm = tmp_path / "tuning", tmp_path / "confirm"
    write_runs(tuning, "exp1", lambda s: [500.0 + 30 * s])
    write_runs(tuning, "exp3", lambda s: [200.0 + 30 * s])
    for s in range(5):  # other seeds: exp 3 later than exp 1 there
        for sub, first in (("exp1", 300.0), ("exp3", 400.0)):
            path = confirm / sub / f"seed_{1000 + s}" / "results.json"
            path.parent.mkdir(parents=True)
            path.write_text(json.dumps(run(1000 + s, [first + 10 * s])))
    only1 = tmp_path / "only1"
    write_runs(only1, "exp1", lambda s: [100.0])
    table = side_by_side({"tuning": load_runs(tuning), "confirmation": load_runs(confirm),
                          "exp 1 only": load_runs(only1)}).splitlines()
    assert table[0] == "| finding (effect) | tuning | confirmation | exp 1 only |"
    first = next(line for line in table if "first pat (robot s)) |" in line)
    assert first.endswith("| **-300 [-300, -300] 5/5** | 100 [100, 100] 0/5 | - |")
    with pytest.raises(BadArgument, match="at least one"):
        side_by_side({})
    # rows come from every setting, in the order they are first measured
    later = side_by_side({"exp 1 only": load_runs(only1), "tuning": load_runs(tuning)})
    assert "| - | **-300 [-300, -300] 5/5** |" in later
    with pytest.raises(BadArgument, match="no finding can be measured"):
        side_by_side({"exp 1 only": load_runs(only1)})
    with pytest.raises(BadArgument, match="cannot hold"):
        side_by_side({"a|b": load_runs(tuning)})
    broken = {"1": {0: {"metrics": {}}}, "3": {0: {"metrics": {}}}}
    with pytest.raises(BadArgument, match="lacks what the findings read"):
        side_by_side({"broken": broken})
    out = tmp_path / "compare.md"
    assert main(["compare", f"tuning={tuning}", f"confirmation={confirm}", "--out",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed == out.read_text()
    assert printed.startswith(f"tuning: `{tuning}` (0-4); confirmation: `{confirm}` (1000-1004).")
    assert main(["compare", f"a={tuning}", f"a={confirm}"]) == 2
    assert "named twice" in capsys.readouterr().err
    assert main(["compare", f"a={tmp_path / 'none'}"]) == 2
    assert "holds no results" in capsys.readouterr().err
    assert main(["compare", f"a={tuning}", "--out", str(tmp_path / "no" / "such.md")]) == 2
    assert "aibo compare: cannot write" in capsys.readouterr().err
