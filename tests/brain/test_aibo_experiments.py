"""The Aibo agent loop and the experiment runner: a short experiment 2 end to end on the lockstep
emulator writes its results, event log and options; experiment 3 loads those options; the
hill-climbing trials, the multi-seed summary, the acceptance findings and the plots."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from aibo_driver.perception.perceiver import Observation
from brain.aibo import cli
from brain.aibo.agent import ACTIONS, BallTuner, PlayroomSkills
from brain.aibo.experiments import (
    ExperimentError,
    acceptance,
    falloff_time,
    lighting_start,
    options_path,
    run_experiment,
    run_lighting,
    summarise,
)
from brain.aibo.plots import make_plots
from brain.aibo.skills import SkillResult
from brain.aibo.state import EVENTS, NearnessThresholds
from brain.core.hillclimb import HillClimber
from brain.core.imrl import STOP_REASONS

pytestmark = pytest.mark.timeout(120)

SEED = 0  # the scripted room of seed 0 gives all three salient events within 3 robot minutes


@pytest.fixture(scope="module")
def exp2(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("exp2")
    return out, run_experiment("2", out, seed=SEED, minutes=3.0)


def test_experiment_2_writes_results_log_and_options(exp2: tuple[Path, dict]) -> None:
    out, results = exp2
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["experiment"] == "2" and on_disk["seed"] == SEED
    assert on_disk["robot_seconds"] >= 180.0  # robot time, not the PC clock
    assert on_disk["metrics"] == json.loads(json.dumps(results["metrics"]))
    m = on_disk["metrics"]
    assert m["decisions"] > 10
    assert set(m["options_created"]) <= set(EVENTS) and m["options_created"]
    # Used: chosen by the behaviour or called by another option (E5); both counts are kept.
    run = on_disk["run"]
    assert set(m["options_chosen"]) == {k for k, v in run["option_starts"].items() if v}
    assert set(m["options_used"]) == set(m["options_chosen"]) | {
        k for k, v in run["option_calls"].items() if v}
    assert set(m["options_used"]) <= set(m["options_created"])
    # each created option appeared with its event, the first time the event happened
    for event in m["options_created"]:
        assert on_disk["run"]["options_created"][event] == pytest.approx(
            m["first_event"][event])
        assert on_disk["run"]["events"][event][0][1] == pytest.approx(1.0)  # P was 0: r = tau
    records = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert records[0]["kind"] == "header" and records[0]["robot"].startswith("emulator://")
    kinds = {r["kind"] for r in records}
    assert {"start", "decision", "salient", "option_created", "end"} <= kinds
    decisions = [r for r in records if r["kind"] == "decision"]
    assert len(decisions) == m["decisions"]
    assert all(r["skill"] in ACTIONS for r in decisions)
    times = [r["t"] for r in decisions]
    assert times == sorted(times)
    # The last leg's time is the skills begun after the ball was taken to the sound.
    assert m["last_leg_seconds"] == pytest.approx(sum(
        r["duration"] for r in decisions if r["state"][1] == "ball_taken_to_sound"), abs=0.01)
    assert m["trips"] >= 1 and m["last_leg_seconds"] > 0.0
    assert m["trips"] == sum("arrive_at_sound_with_ball" in r["events"] for r in decisions)
    assert sum(run["destination_time"].values()) == pytest.approx(
        sum(r["duration"] for r in decisions), abs=0.01)
    saved = json.loads((out / "options.json").read_text())
    assert sorted(o["name"] for o in saved["options"]) == sorted(m["options_created"])
    # Each execution of a learned option: its skills, its span, whether its event came in it.
    executions = run["option_executions"]
    assert sum(x["skills"] for x in executions) == sum(run["option_decisions"].values())
    for x in executions:
        assert x["option"] in m["options_created"] and x["skills"] >= 1
        assert x["start"] <= x["end"]
        assert x["reached"] is None or x["start"] <= x["reached"] <= x["end"] + 1e-6
        if x["reached"] is not None:
            assert any(abs(t - x["reached"]) < 1e-9 for t, _ in run["events"][x["option"]])
    # Every execution but the last one running at the run's end says why it ended.
    assert all(x["ended"] in STOP_REASONS for x in executions[:-1])
    for name, starts in run["option_starts"].items():  # back-to-back executions count apart
        assert sum(x["option"] == name for x in executions) >= starts
    for name, per in m["option_executions"].items():
        mine = [x for x in executions if x["option"] == name]
        assert per["executions"] + per["one_step"] == len(mine)
        assert per["reached"] == sum(x["skills"] >= 2 and x["reached"] is not None for x in mine)
        assert sum(per["ended"].values()) == sum(
            x["skills"] >= 2 and x["ended"] is not None for x in mine)
    assert m["options_executed"] == sorted(
        n for n, per in m["option_executions"].items() if per["executions"])


def test_option_executions_are_summarised_apart_from_one_step_uses() -> None:
    from brain.aibo.agent import OptionExecution, RunRecord
    from brain.aibo.experiments import _executions

    rec = RunRecord(executions=[
        OptionExecution("a", 10.0, skills=3, end=30.0, reached=25.0, ended="terminated"),
        OptionExecution("a", 40.0, skills=2, end=50.0, reached=None, ended="interrupted"),
        OptionExecution("a", 60.0, skills=4, end=90.0, reached=80.0, ended="terminated"),
        OptionExecution("a", 95.0, skills=1, end=96.0, reached=96.0, ended="time_out"),
        OptionExecution("b", 100.0, skills=1, end=101.0, reached=None),
    ])
    assert _executions(rec) == {
        "a": {"executions": 3, "reached": 2, "median_seconds_to_event": 17.5,
              "ended": {"terminated": 2, "interrupted": 1}, "one_step": 1, "one_step_reached": 1},
        "b": {"executions": 0, "reached": 0, "median_seconds_to_event": None, "ended": {},
              "one_step": 1, "one_step_reached": 0},
    }


def test_experiment_3_starts_with_the_options_of_experiment_2(
    exp2: tuple[Path, dict], tmp_path: Path,
) -> None:
    out2, results2 = exp2
    loaded = PlayroomSkills.load(options_path(out2), actions=ACTIONS)
    assert [o.name for o in loaded.options] == sorted(
        results2["metrics"]["options_created"], key=results2["run"]["options_created"].get)
    results3 = run_experiment("3", tmp_path, seed=SEED + 1, minutes=0.5, options_from=out2)
    assert results3["options_from"] == str(out2 / "options.json")
    m3, run3 = results3["metrics"], results3["run"]
    assert m3["options_created"] == []  # no salient events, no new options
    # ... but the loaded ones count as used when they run (E5)
    assert set(m3["options_used"]) == {
        k for k, v in (*run3["option_starts"].items(), *run3["option_calls"].items()) if v}
    assert set(m3["options_chosen"]) <= set(m3["options_used"]) <= {
        o.name for o in loaded.options}
    saved = json.loads((tmp_path / "options.json").read_text())
    assert [o["name"] for o in saved["options"]] == [o.name for o in loaded.options]


def test_lighting_study_starts_both_lights_in_the_middle_of_the_climbers_range(
    tmp_path: Path,
) -> None:
    assert lighting_start() == 6250.0  # E6: (500 + 12000) / 2, A9's bounds
    study = run_lighting(tmp_path, seed=SEED, minutes=1.0)
    for light in ("bright", "dim"):
        res = json.loads((tmp_path / light / "results.json").read_text())
        assert res["light"] == light and res["robot"].endswith(f"light={light}")
        assert res["config"]["thresholds"]["ball_pixels"] == 6250.0
        assert study["ball_threshold"][light][0] == [0, 6250.0]
    assert study["metrics"]["dim_minus_bright"] == (
        study["final_ball_threshold"]["dim"] - study["final_ball_threshold"]["bright"])
    other = run_lighting(tmp_path / "other", seed=SEED, minutes=0.2, start=3000.0)
    assert other["ball_threshold"]["dim"][0] == [0, 3000.0]


def test_an_emulator_url_without_a_seed_or_light_gets_the_runs() -> None:
    from brain.aibo.experiments import robot_url

    tek = "emulator://?firmware=tekkotsu&lockstep=1"
    assert [robot_url(tek, s, "dim") for s in (0, 1)] == [
        tek + "&seed=0&light=dim", tek + "&seed=1&light=dim"]
    assert robot_url("emulator://", 4, "bright") == "emulator://?seed=4&light=bright"
    assert robot_url("emulator://?seed=7&light=dim", 4, "bright") == "emulator://?seed=7&light=dim"
    assert robot_url("urbi://aibo.local", 4, "bright") == "urbi://aibo.local"  # a real robot
    assert robot_url(None, 2, "dim").endswith("seed=2&light=dim")
    with pytest.raises(ExperimentError, match="light"):
        robot_url(tek, 0, "dusk")


def test_experiment_arguments_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ExperimentError, match="options"):
        run_experiment("3", tmp_path, minutes=1.0)
    with pytest.raises(ExperimentError, match=r"no options\.json"):
        run_experiment("3", tmp_path, minutes=1.0, options_from=tmp_path)
    (tmp_path / "options.json").write_text("{not json")
    with pytest.raises(ExperimentError, match="cannot load"):
        run_experiment("3", tmp_path / "x", minutes=1.0, options_from=tmp_path)
    with pytest.raises(ExperimentError, match="only experiment 3"):
        run_experiment("1", tmp_path, minutes=1.0, options_from=tmp_path)
    with pytest.raises(ExperimentError, match="minutes"):
        run_experiment("1", tmp_path, minutes=0.0)
    with pytest.raises(ExperimentError, match="light"):
        run_experiment("1", tmp_path, minutes=1.0, light="dark")
    assert not (tmp_path / "x").exists()  # nothing was started


def test_plots_are_drawn_from_a_run(exp2: tuple[Path, dict], tmp_path: Path) -> None:
    written = make_plots(exp2[0], tmp_path)
    names = sorted(p.name for p in written)
    assert names == ["fig5_successes.png", "fig6_intrinsic.png", "fig8_threshold.png"]
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def _result(name: str, start: float, end: float, outcome: str = "done",
            check: bool | None = None, seen: float = 1500.0) -> SkillResult:
    return SkillResult(name=name, start=start, end=end, outcome=outcome,
                       observation=_dummy_observation(), check=check,
                       detail={"max_pixels": seen})


def _dummy_observation() -> Observation:
    return Observation.from_vector(np.zeros(len(Observation.FIELDS)))


def test_ball_tuner_scores_approach_then_capture() -> None:
    th = NearnessThresholds(ball_pixels=2000.0)
    climber = HillClimber(2000.0, 500.0, lower=500.0, upper=8000.0,
                          rng=np.random.default_rng(0), trials_per_candidate=1)
    tuner = BallTuner(climber, th)
    tried = th.ball_pixels
    tuner.before("approach_ball", 10.0)
    assert tuner.after(_result("approach_ball", 10.0, 14.0)) is None  # capture decides
    tuner.before("capture_ball", 14.0)
    trial = tuner.after(_result("capture_ball", 14.0, 21.0, check=True))
    # A kept ball scores -threshold (closer is better), a lost one +threshold (lower is safer).
    assert trial["tried"] == tried and trial["kept"] and trial["cost"] == -tried
    assert trial["seconds"] == pytest.approx(11.0)
    assert tuner.captures == 1
    # A blocked approach, one that never saw the ball, or another skill in between say nothing
    # about the threshold: no trial.
    tuner.before("approach_ball", 30.0)
    lost_at = th.ball_pixels
    lost = tuner.after(_result("approach_ball", 30.0, 31.0, "lost"))
    assert not lost["kept"] and lost["cost"] == lost_at
    tuner.before("approach_ball", 32.0)
    assert tuner.after(_result("approach_ball", 32.0, 35.0, "blocked")) is None
    tuner.before("approach_ball", 35.0)
    assert tuner.after(_result("approach_ball", 35.0, 35.5, "lost", seen=0.0)) is None
    tuner.before("approach_ball", 40.0)
    tuner.after(_result("approach_ball", 40.0, 44.0))
    tuner.before("check_ball", 44.0)
    tuner.after(_result("check_ball", 44.0, 45.0, check=False))
    tuner.before("capture_ball", 45.0)
    assert tuner.after(_result("capture_ball", 45.0, 50.0, check=True)) is None
    assert len(climber.history) == 2
    assert th.ball_pixels == climber.propose()  # the skills see the next value to try


@pytest.mark.parametrize("safe_up_to", [2500.0, 5500.0])
def test_ball_tuner_settles_at_the_closest_threshold_that_keeps_the_ball(safe_up_to: float) -> None:
    # A light where every approach stopping at <= safe_up_to px keeps the ball, any higher loses
    # it (in dim light the pink count peaks lower): the climber ends just below the edge.
    th = NearnessThresholds(ball_pixels=4000.0)
    climber = HillClimber(4000.0, 1000.0, lower=500.0, upper=12000.0,
                          rng=np.random.default_rng(1), trials_per_candidate=1)
    tuner = BallTuner(climber, th)
    t = 0.0
    for _ in range(40):
        kept = th.ball_pixels <= safe_up_to
        tuner.before("approach_ball", t)
        tuner.after(_result("approach_ball", t, t + 3.0))
        tuner.before("capture_ball", t + 3.0)
        tuner.after(_result("capture_ball", t + 3.0, t + 6.0, check=kept))
        t += 10.0
    assert safe_up_to - 1000.0 < climber.value <= safe_up_to


def test_summary_and_acceptance_from_results() -> None:
    def run(successes: list[float], events: dict, created: list[str], ball: float) -> dict:
        return {"robot_per_wall": 10.0, "metrics": {
            "successes": len(successes), "first_success": successes[0] if successes else None,
            "decisions": 100,
            "first_event": {e: (events[e][0][0] if events.get(e) else None) for e in EVENTS},
            "falloff": {e: falloff_time(events.get(e, []), 1.0) for e in EVENTS},
            "options_created": created, "options_used": created, "options_chosen": created[:2],
            "final_ball_threshold": ball, "final_sound_threshold": -25.0}}

    ev = {"acquire_ball": [(10.0, 1.0), (50.0, 0.3)], "arrive_at_sound": [(20.0, 1.0),
          (60.0, 0.4)], "arrive_at_sound_with_ball": [(90.0, 1.0), (300.0, 0.2)]}
    exp1 = summarise("1", [run([500.0, 900.0], {}, [], 2000.0), run([700.0], {}, [], 2000.0)])
    exp2 = summarise("2", [run([600.0, 1000.0], ev, list(EVENTS), 2000.0)] * 2)
    exp3 = summarise("3", [run([200.0, 400.0, 800.0], ev, [], 2000.0)] * 2)
    light = summarise("lighting", [{"metrics": {"final_ball_threshold_bright": 4000.0,
                                                "final_ball_threshold_dim": 2500.0,
                                                "dim_minus_bright": -1500.0}}])
    assert exp1["metrics"]["successes"]["median"] == 1.5
    assert exp1["metrics"]["first_success"]["min"] == 500.0
    verdicts = acceptance(exp1, exp2, exp3, light, minutes=30.0)
    assert [held for _, held, _ in verdicts] == [True] * 5
    assert "all three used in 2 of 2 seeds, chosen by the behaviour itself in 0" in verdicts[1][2]
    # "Used" is read as the acceptance reads every finding: the median over seeds.
    two = run([600.0], ev, list(EVENTS)[:2], 2000.0)
    three = run([600.0], ev, list(EVENTS), 2000.0)
    assert acceptance(exp1, summarise("2", [two, three, three]), exp3, light, 30.0)[1][1]
    assert not acceptance(exp1, summarise("2", [two, two, three]), exp3, light, 30.0)[1][1]
    # A run that never succeeds counts as succeeding at the end, not as missing.
    never = summarise("3", [run([], {}, [], 2000.0)] * 3)
    assert not acceptance(exp1, exp2, never, light, minutes=30.0)[3][1]
    # An early reward with the events late in the run (after its first tenth) is not "early".
    late = {e: [(t + 1000.0, r) for t, r in v] for e, v in ev.items()}
    slow = summarise("3", [run([200.0, 400.0], late, [], 2000.0)] * 2)
    assert not acceptance(exp1, exp2, slow, light, minutes=30.0)[3][1]
    assert summarise("1", [])["metrics"] == {}


def test_the_command_line(exp2: tuple[Path, dict], tmp_path: Path,
                          capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.run_plot(argparse.Namespace(dir=exp2[0], out=tmp_path)) == 0
    assert "fig6_intrinsic.png" in capsys.readouterr().out
    assert cli.run_plot(argparse.Namespace(dir=tmp_path / "none", out=None)) == 2
    assert cli.main(["3", "--minutes", "1", "--out", str(tmp_path / "e3")]) == 2
    assert "--options-from" in capsys.readouterr().err
    assert cli.main(["1", "--seeds", "0"]) == 2
