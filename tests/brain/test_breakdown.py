"""What the runs did: robot time by destination and the options' executions by where they began,
read from a real run (experiment 3, tuning seed 0, 30 robot minutes, options from its experiment
2: ``tests/brain/data/exp3/seed_0``, the run of the session-7 sweep at 78cbffc)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from brain.aibo.breakdown import (
    breakdown,
    executions_by_start,
    intrinsic_by_period,
    last_leg,
    load_decisions,
    thresholds_by_light,
)
from brain.aibo.findings import load_runs
from brain.aibo.state import ACQUIRE_BALL, BALL_TO_SOUND, DESTINATIONS, EVENTS
from protocols.errors import BadArgument

DATA = Path(__file__).parent / "data"


@pytest.fixture
def results(tmp_path: Path) -> Path:
    """A copy of the real run, laid out as ``aibo experiment all`` writes it."""
    shutil.copytree(DATA, tmp_path, dirs_exist_ok=True)
    return tmp_path


def test_every_skills_time_counts_where_it_began_and_under_whom(results: Path) -> None:
    # A second seed, the same run: a mean over the two is seed 0's value, a sum would double it.
    shutil.copytree(results / "exp3" / "seed_0", results / "exp3" / "seed_1")
    copy = results / "exp3" / "seed_1" / "results.json"
    copy.write_text(copy.read_text().replace('"seed": 0,', '"seed": 1,', 1))
    runs = load_runs(results)
    assert sorted(runs["3"]) == [0, 1]
    run = runs["3"][0]
    decisions = load_decisions(results, runs)
    log = decisions["3"][0]
    assert len(log) == run["metrics"]["decisions"]
    spent = run["run"]["destination_time"]
    row = next(line for line in breakdown(results, runs).splitlines()
               if line.startswith("| exp 3 (2 seeds) |"))
    cells = [c.strip() for c in row.split("|")[2:2 + len(DESTINATIONS)]]
    under_options = 0.0
    for d, cell in zip(DESTINATIONS, cells, strict=True):
        total, under = map(int, re.fullmatch(r"(\d+) \((\d+)\)", cell).groups())
        # The results' own count of robot time per destination and the event log's agree ...
        logged = sum(x["duration"] for x in log if x["state"][1] == d)
        assert logged == pytest.approx(spent.get(d, 0.0), abs=0.01)
        mine = sum(x["duration"] for x in log if x["state"][1] == d and x["option"] is not None)
        assert total == round(spent.get(d, 0.0)) and under == round(mine) <= total + 1
        under_options += mine
    assert under_options > 60.0  # the loaded options ran: the brackets are not all zero
    legs = len(run["run"]["events"]["arrive_at_sound_with_ball"])
    assert row.endswith(f"| {legs:.2f} | {run['metrics']['successes'] / legs:.2f} |")


def test_each_execution_is_found_at_the_skill_it_began_with(results: Path) -> None:
    runs = load_runs(results)
    table = executions_by_start(runs, load_decisions(results, runs))
    rows = re.findall(r"\| (\w+) \| `(\w+)` \| - \| (\d+)/(\d+) \(\d+%\)(?:, (\d+) s)? \|",
                      table)
    per_option = runs["3"][0]["metrics"]["option_executions"]
    for name, summary in per_option.items():
        mine = [r for r in rows if r[0] == name]
        assert sum(int(n) for _, _, _, n, _ in mine) == summary["executions"]
        assert sum(int(k) for _, _, k, _, _ in mine) == summary["reached"]
        # a median only where some execution reached the event
        assert all((k != "0") == bool(median) for _, _, k, _, median in mine)


def test_executions_are_counted_at_their_first_skill_with_the_median_time_to_the_event() -> None:
    def skill(t: float, duration: float, destination: str, option: str | None) -> dict:
        return {"kind": "decision", "t": t, "duration": duration, "option": option,
                "state": ["lost", destination]}

    log = [skill(10.0, 10.0, "near_sound", "o"), skill(20.0, 10.0, BALL_TO_SOUND, "o"),
           skill(30.0, 10.0, "near_sound", "o"), skill(60.0, 30.0, "near_sound", "o"),
           skill(70.0, 10.0, BALL_TO_SOUND, "o"), skill(80.0, 10.0, "near_sound", None)]
    executions = [  # (start, skills, reached): at 0 s (near_sound), 20 s (near_sound), 60 s
        {"option": "o", "start": 0.0, "skills": 2, "reached": 10.0},
        {"option": "o", "start": 20.0, "skills": 2, "reached": 50.0},
        {"option": "o", "start": 60.0, "skills": 2, "reached": None},
        {"option": "o", "start": 70.0, "skills": 1, "reached": None},  # a one-step use: apart
    ]
    runs = {"2": {0: {"run": {"option_executions": executions}}}}
    table = executions_by_start(runs, {"2": {0: log}})
    assert table.splitlines()[2:] == [
        "| o | `near_sound` | 2/2 (100%), 20 s | - |",  # 10 and 30 s: the median is 20
        "| o | `ball_taken_to_sound` | 0/1 (0%) | - |",
    ]
    executions[0]["option"] = "p"  # at a skill the log says another option chose
    with pytest.raises(BadArgument, match="begins at no logged skill of it"):
        executions_by_start(runs, {"2": {0: log}})


def test_a_log_that_does_not_match_its_results_is_refused(results: Path) -> None:
    runs = load_runs(results)
    decisions = load_decisions(results, runs)
    long = [x for x in runs["3"][0]["run"]["option_executions"] if x["skills"] >= 2]
    long[0]["start"] += 0.5  # between two skills
    with pytest.raises(BadArgument, match="begins at no logged skill"):
        executions_by_start(runs, decisions)
    log = results / "exp3" / "seed_0" / "events.jsonl"
    text = log.read_text()
    log.write_text(text[:-20])  # a torn last line
    with pytest.raises(BadArgument, match="not a readable event log"):
        load_decisions(results, runs)
    bad = {"kind": "decision", "t": 1.0, "duration": 1.0, "state": ["lost", "nowhere"],
           "option": None}
    for record in (bad, {**bad, "state": ["lost", "near_sound"], "duration": "1"}):
        log.write_text(text + json.dumps(record) + "\n")
        with pytest.raises(BadArgument, match="a decision without"):
            load_decisions(results, runs)
    log.unlink()
    with pytest.raises(BadArgument, match="not a readable event log"):
        load_decisions(results, runs)


def test_results_without_what_the_tables_read_are_refused(results: Path) -> None:
    for spoil in (lambda run: run.pop("destination_time"), lambda run: run.update(events=[])):
        runs = load_runs(results)
        spoil(runs["3"][0]["run"])
        with pytest.raises(BadArgument, match="lacks what the breakdown reads"):
            breakdown(results, runs)


def test_aibo_report_adds_the_breakdown_or_says_why_not(results: Path, capsys) -> None:
    from aibo_cli import main

    (results / "exp1" / "seed_0").mkdir(parents=True)
    exp1 = json.loads((results / "exp3" / "seed_0" / "results.json").read_text())
    exp1["experiment"], exp1["run"]["option_executions"] = "1", []
    (results / "exp1" / "seed_0" / "results.json").write_text(json.dumps(exp1))
    assert main(["report", str(results), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "No breakdown of the runs" in out and "exp1/seed_0/events.jsonl" in out
    shutil.copy(results / "exp3" / "seed_0" / "events.jsonl", results / "exp1" / "seed_0")
    assert main(["report", str(results), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "| exp 1 (1 seeds) |" in out and "| exp 3 (1 seeds) |" in out
    assert "first arrive_at_sound_with_ball (robot s) | 0 [-, -] | 0 of 1 | no |" in out


def test_intrinsic_rewards_by_sixth_of_a_run(results: Path) -> None:
    runs = load_runs(results)
    real = intrinsic_by_period(runs["3"])  # experiment 3 logs its events with no reward
    events = runs["3"][0]["run"]["events"]
    for e in EVENTS:
        row = next(line for line in real.splitlines() if line.startswith(f"| {e} |"))
        counts = re.findall(r"(\d+\.\d) x (\d\.\d\d)", row)
        assert sum(float(n) for n, _ in counts) == pytest.approx(len(events[e]), abs=0.3)
        assert all(r == "0.00" for _, r in counts)
    made = {s: {"minutes": 30.0, "run": {"events": {
        ACQUIRE_BALL: [[10.0, 1.0], [20.0, 0.5], [299.9, 0.3], [300.0, 0.6], [1700.0, 0.2],
                       [1801.0, 0.1]]}}} for s in range(2)}
    row = intrinsic_by_period(made).splitlines()[2]
    # 299.9 s is the first sixth, 300 s the second; 1801 s (after the end) the last
    assert row == "| acquire_ball | 3.0 x 0.60 | 1.0 x 0.60 | - | - | - | 2.0 x 0.15 |"
    assert intrinsic_by_period({}) == ""
    with pytest.raises(ValueError, match="positive"):
        intrinsic_by_period({0: {"minutes": 0.0, "run": {"events": {}}}})


def test_the_last_leg_side_by_side(results: Path, tmp_path_factory, capsys) -> None:
    from aibo_cli import main

    runs = load_runs(results)
    run = runs["3"][0]
    log = load_decisions(results, runs)["3"][0]
    on_leg = run["run"]["destination_time"][BALL_TO_SOUND]
    mine = sum(d["duration"] for d in log if d["state"][1] == BALL_TO_SOUND and d["option"])
    legs = len(run["run"]["events"]["arrive_at_sound_with_ball"])
    cell = f"{on_leg:.0f} s ({mine:.0f}), {run['metrics']['successes'] / legs:.2f} pats a leg"
    table = last_leg({"baseline": (results, runs), "fix": (results, runs)}, shared=["1"])
    assert table.splitlines() == ["| | baseline | fix |", "|---|---|---|",
                                  f"| exp 3 | {cell} | {cell} |"]
    # by the command line, with an experiment the variant shares with the baseline
    other = tmp_path_factory.mktemp("variant")
    shutil.copytree(results / "exp3", other / "exp3")
    shutil.copytree(results / "exp3", results / "exp1")
    assert main(["ablation", str(results), f"fix={other}", "--shared", "1"]) == 0
    out = capsys.readouterr().out
    assert "| exp 1 | " in out and "| = baseline |" in out and f"| exp 3 | {cell} | {cell} |" in out
    (other / "exp3" / "seed_0" / "events.jsonl").unlink()
    assert main(["ablation", str(results), f"fix={other}"]) == 0
    assert "No last-leg table:" in capsys.readouterr().out


def test_the_lighting_thresholds_say_where_each_light_ended_against_its_start(
    tmp_path, capsys
) -> None:
    from aibo_cli import main

    finals = {"dim": [5000.0, 6250.0, 7000.0, 4000.0], "bright": [6500.0, 6750.0, 6250.0, 7250.0]}
    for s in range(4):
        res = {"seed": s, "minutes": 30.0, "experiment": "lighting",
               "final_ball_threshold": {light: finals[light][s] for light in finals},
               "ball_threshold": {light: [[0, 6250.0], [3, finals[light][s]]] for light in finals},
               "metrics": {"dim_minus_bright": finals["dim"][s] - finals["bright"][s]}}
        path = tmp_path / "lighting" / f"seed_{s}" / "results.json"
        path.parent.mkdir(parents=True)
        path.write_text(json.dumps(res))
    runs = load_runs(tmp_path)
    table = thresholds_by_light(runs["lighting"])
    lines = table.splitlines()
    assert lines[2] == "| dim | 4 | 6250 | 5625 [4750, 6438] | 2 / 1 / 1 |"
    assert lines[3] == "| bright | 4 | 6250 | 6625 [6438, 6875] | 0 / 1 / 3 |"
    assert thresholds_by_light({}) == ""
    # a lighting study alone gets its table in the report (no task, no event logs)
    assert main(["report", str(tmp_path), "--no-plots"]) == 0
    assert table in capsys.readouterr().out
    # a light that only some seeds ran counts those seeds
    one = {0: {"final_ball_threshold": {"dim": 5000.0},
               "ball_threshold": {"dim": [[0, 6250.0]]}}, 1: runs["lighting"][1]}
    assert "| dim | 2 | 6250 | 5625 [5312, 5938] | 1 / 1 / 0 |" in thresholds_by_light(one)
    assert "| bright | 1 | 6250 | 6750 [6750, 6750] | 0 / 0 / 1 |" in thresholds_by_light(one)
    # what cannot be read is refused as such, and the report says so instead of the table
    for bad in ({"dim": []}, {"dim": [[0, "x"]]}, {"dim": [[0, float("nan")]]}, {}):
        broken = {0: {"final_ball_threshold": {"dim": 5000.0}, "ball_threshold": bad}}
        with pytest.raises(BadArgument, match=r"lighting|finite"):
            thresholds_by_light(broken)
    res = json.loads((tmp_path / "lighting" / "seed_2" / "results.json").read_text())
    res["ball_threshold"]["dim"] = []
    (tmp_path / "lighting" / "seed_2" / "results.json").write_text(json.dumps(res))
    assert main(["report", str(tmp_path), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "No table of the lighting thresholds: a lighting results file lacks" in out
    assert "| lighting, final threshold: dim - bright (px) |" in out  # the finding stands
