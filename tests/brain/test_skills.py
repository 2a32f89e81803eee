"""The primitive options of Fig. 3 on the lockstep emulator: each terminates as specified.

The skills see only the Robot API; the tests set the scene and read the ground truth through the
emulator handle the driver exposes for tests (``robot.emulator.with_world``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

import aibo_driver
from brain.aibo.skills import (
    BOTTOM_EDGE,
    LOOK_AHEAD,
    LOOK_DOWN,
    ApproachBall,
    ApproachExperimenter,
    ApproachSound,
    CaptureBall,
    CheckBall,
    Explore,
    Ticker,
    make_skills,
)
from brain.aibo.state import NearnessThresholds, sound_level_db

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def robot() -> Iterator[aibo_driver.Robot]:
    with aibo_driver.connect("emulator://?lockstep=1&seed=11") as bot:
        bot.motors_on()
        yield bot


@pytest.fixture
def ticker(robot: aibo_driver.Robot) -> Ticker:
    t = Ticker(robot)
    t.wait(0.1)
    return t


def scene(robot: aibo_driver.Robot, pose: tuple[float, float, float],
          ball: tuple[float, float] | None = None, captured: bool = False) -> None:
    """Place the robot, and the ball at a world point or held between the fore limbs."""

    def place(w) -> None:
        w.place_robot(*pose)
        if captured:
            w.place_ball(*w.room.to_world(w.config.capture_offset, 0.0))
            w.room.captured = True
        elif ball is not None:
            w.place_ball(*ball)

    robot.emulator.with_world(place)


def truth(robot: aibo_driver.Robot) -> dict:
    def read(w) -> dict:
        bx, by = w.ball_position
        x, y, h = w.robot_pose
        return {"pose": (x, y, h), "ball": (bx, by), "captured": w.ball_captured,
                "ball_in_body": w.room.to_body(bx, by)}

    return robot.emulator.with_world(read)


def test_explore_turns_clockwise_until_the_ball_is_visible(robot, ticker) -> None:
    # Facing east with the ball 0.5 m to the south: a quarter turn clockwise finds it.
    scene(robot, (0.6, 0.7, 0.0), ball=(0.6, 0.2))
    result = Explore().run(ticker)
    assert result.outcome == "done" and result.observation.ball.visible
    assert 0.5 < result.detail["turned"] < math.pi  # clockwise: west would take 3/4 of a turn
    heading = truth(robot)["pose"][2]
    assert -math.pi / 2 - 0.7 < heading < -0.2  # it turned right, toward the ball


def test_explore_gives_up_after_its_turns(robot, ticker) -> None:
    # The ball straight behind: a quarter turn (a shortened Explore) never brings it into view.
    scene(robot, (0.8, 0.6, 0.0), ball=(0.3, 0.6))
    result = Explore(turns=0.25).run(ticker)
    assert result.outcome == "gave_up"
    assert result.detail["turned"] == pytest.approx(math.pi / 2, abs=0.1)
    assert not result.observation.ball.visible


def test_approach_ball_stops_at_the_nearness_threshold(robot, ticker) -> None:
    th = NearnessThresholds(ball_pixels=3000.0)
    scene(robot, (0.3, 0.6, 0.0), ball=(0.95, 0.62))
    result = ApproachBall(th).run(ticker)
    assert result.outcome == "done"
    assert result.detail["pixels"] >= 3000.0
    after = truth(robot)
    ticker.wait(0.3)
    assert truth(robot)["pose"][:2] == pytest.approx(after["pose"][:2], abs=0.01)  # stopped
    gap = math.dist(after["pose"][:2], after["ball"]) - 0.15  # chest front to ball centre
    assert 0.05 < gap < 0.45  # near, but it did not run into the ball
    assert after["ball"] == pytest.approx((0.95, 0.62), abs=0.01)  # untouched


def test_approach_ball_reports_a_ball_out_of_sight_as_lost(robot, ticker) -> None:
    scene(robot, (0.8, 0.6, 0.0), ball=(0.3, 0.6))  # behind
    result = ApproachBall(NearnessThresholds()).run(ticker)
    assert result.outcome == "lost" and result.duration < 1.5


def test_approach_ball_backs_off_a_ball_seen_only_looking_down(robot, ticker) -> None:
    # 0.18 m ahead (centres): in view with the head down (as Explore's second turn leaves it),
    # below the look-ahead view. Walking on would lose it; it backs off until it is in view.
    scene(robot, (0.4, 0.6, 0.0), ball=(0.58, 0.62))
    robot.head(pan=0.0, neck=LOOK_DOWN, tilt=0.0, duration=None)
    ticker.wait(0.8)
    assert ticker.last.ball.visible
    result = ApproachBall(NearnessThresholds(ball_pixels=3000.0)).run(ticker)
    assert result.outcome == "done" and result.detail["backed"] > 0.3
    after = truth(robot)
    assert after["pose"][0] < 0.38  # it walked backwards
    assert after["ball"] == pytest.approx((0.58, 0.62), abs=0.01)  # untouched


def test_approach_ball_backs_off_a_ball_cut_off_by_the_bottom_of_the_view(robot, ticker) -> None:
    # 0.22 m ahead: only its top shows at the bottom edge of the look-ahead view, a few hundred
    # pixels. Walking on would run into it before the count could reach the threshold.
    scene(robot, (0.4, 0.6, 0.0), ball=(0.62, 0.62))
    robot.head(pan=0.0, neck=LOOK_AHEAD, tilt=0.0, duration=None)
    ticker.wait(0.8)
    assert ticker.last.ball.visible and ticker.last.ball.y >= BOTTOM_EDGE
    result = ApproachBall(NearnessThresholds(ball_pixels=4000.0)).run(ticker)
    assert result.outcome == "done" and result.detail["backed"] > 0.3
    assert truth(robot)["pose"][0] < 0.38  # it walked backwards
    assert truth(robot)["ball"] == pytest.approx((0.62, 0.62), abs=0.01)  # untouched


def test_approach_ball_gives_up_on_a_ball_it_cannot_reach(robot, ticker) -> None:
    # The ball in the gap between the speaker box and the west wall; the box is in the way, and
    # stops the robot before the ball fills 7000 px (it fills ~6000 px there from the best spot).
    scene(robot, (0.12, 0.87, 1.88), ball=(0.05, 1.1))
    result = ApproachBall(NearnessThresholds(ball_pixels=7000.0)).run(ticker)
    assert result.outcome == "blocked"
    assert result.detail["max_pixels"] < 7000.0 and result.duration < 5.0


def test_capture_ball_gets_it_between_the_fore_limbs(robot, ticker) -> None:
    scene(robot, (0.4, 0.6, 0.0), ball=(0.75, 0.61))
    result = CaptureBall().run(ticker)
    assert result.outcome == "done"
    assert result.check is True
    assert truth(robot)["captured"]


def test_check_ball_reports_the_ball_when_captured_and_not_otherwise(robot, ticker) -> None:
    scene(robot, (0.6, 0.6, 0.5), captured=True)
    held = CheckBall().run(ticker)
    assert held.outcome == "done" and held.check is True
    assert truth(robot)["captured"]  # looking does not lose it
    scene(robot, (0.6, 0.6, 0.5), ball=(0.3, 0.3))
    empty = CheckBall().run(ticker)
    assert empty.check is False


def test_approach_sound_walks_to_the_speaker_until_the_threshold(robot, ticker) -> None:
    th = NearnessThresholds(sound_db=-27.0)
    speaker = (0.15, 1.07)  # the play room's tone speaker
    scene(robot, (0.55, 0.7, 2.0), ball=(1.1, 0.2))
    before = math.dist(truth(robot)["pose"][:2], speaker)
    result = ApproachSound(th, timeout=30.0).run(ticker)
    assert result.outcome == "done"
    assert sound_level_db(result.observation.tone) >= -27.0
    assert math.dist(truth(robot)["pose"][:2], speaker) < before - 0.1


def test_approach_experimenter_turns_toward_the_claps_and_walks_to_them(robot, ticker) -> None:
    # Facing north, away from the experimenter (outside the east wall at y = 0.30), who is
    # calling the robot: each leg turns toward the claps. The calls come at random (a gap may
    # outlast the skill's listening), so the skill runs again, as the learner would run it.
    _calling(robot, ticker)
    scene(robot, (0.45, 0.55, math.pi / 2), captured=True)
    skill = ApproachExperimenter(NearnessThresholds(), timeout=40.0)
    spot = (1.22, 0.30)
    before = math.dist(truth(robot)["pose"][:2], spot)
    results = _runs(skill, ticker, lambda rs: sum(r.detail.get("claps", 0) for r in rs) >= 3)
    result, after = results[-1], truth(robot)["pose"]
    assert sum(r.detail.get("claps", 0) for r in results) >= 3
    assert math.dist(after[:2], spot) < before - 0.2 or result.patted
    if result.outcome == "done":  # arrived: the east wall is right ahead
        assert result.arrived and result.detail["obstacle"] <= 0.13
        assert abs(math.atan2(spot[1] - after[1], spot[0] - after[0]) - after[2]) < 0.8


def _runs(skill, ticker: Ticker, enough, limit: float = 60.0) -> list:
    """Run ``skill`` again and again (as the learner would) until ``enough(results)`` or
    ``limit`` robot seconds: the experimenter's calls come at random, and a gap between two
    may outlast the skill's listening."""
    start, results = ticker.now, []
    while not (results and enough(results)) and ticker.now - start < limit:
        results.append(skill.run(ticker))
        if results[-1].patted:
            break
    return results


def _calling(robot: aibo_driver.Robot, ticker: Ticker) -> None:
    """Bring the ball to the speaker, so that the experimenter calls the robot over, and wait
    for the first clap (Approach Sound(experimenter) gives up at once if nobody called lately)."""
    while ticker.patting:  # an earlier test earned a pat: the experimenter resets the room after
        ticker.step()
    ticker.wait(0.2)
    scene(robot, (0.50, 1.07, math.pi), captured=True)
    start = ticker.now
    while ticker.last_clap < start and ticker.now - start < 15.0:
        ticker.step()
    assert ticker.last_clap >= start, "the experimenter did not call"
    ticker.wait(1.0)  # the clap is over (its direction was heard from here)


def test_approach_experimenter_turns_its_head_to_tell_a_clap_behind(robot, ticker) -> None:
    # The experimenter (outside the east wall at y = 0.30) straight behind the robot: the level
    # difference reads ~0 as if ahead; with the head turned left the clap is louder on the left
    # ear, which now faces back, so the robot turns around rather than walking away.
    _calling(robot, ticker)
    scene(robot, (0.40, 0.90, 2.63), captured=True)
    spot = (1.22, 0.30)
    before = math.dist(truth(robot)["pose"][:2], spot)
    skill = ApproachExperimenter(NearnessThresholds())
    results = _runs(skill, ticker, lambda rs: sum(r.detail.get("walked", 0) for r in rs) > 8)
    assert sum(r.detail.get("behind", 0) for r in results) >= 1
    assert math.dist(truth(robot)["pose"][:2], spot) < before - 0.05 or results[-1].patted


def test_approach_experimenter_gives_up_at_once_when_nobody_is_calling() -> None:
    # A room of its own: in the shared one the experimenter is still calling.
    with aibo_driver.connect("emulator://?lockstep=1&seed=12") as bot:
        bot.motors_on()
        fresh = Ticker(bot)  # has heard no clap
        result = ApproachExperimenter(NearnessThresholds()).run(fresh)
    assert result.outcome == "timeout"
    # The head's settling (at most 0.6 s) and then 1 s of listening, unless a clap came.
    assert result.duration < 2.0 or result.detail.get("claps", 0) >= 1


def test_approach_experimenter_slides_along_the_wall_toward_the_claps(robot, ticker) -> None:
    # At the east wall but 0.27 m north of the experimenter's spot, facing the wall: no pat
    # comes, so the next clap's side says which way along the wall to go.
    _calling(robot, ticker)
    scene(robot, (0.97, 0.57, -0.34), captured=True)
    skill = ApproachExperimenter(NearnessThresholds())  # the learner's 12 s time-out

    def near(results) -> bool:
        return robot.emulator.with_world(lambda w: w.room.near_experimenter())

    assert not near([])
    results = _runs(skill, ticker, near)
    assert results[-1].patted or near(results)
    assert sum(r.detail.get("slides", 0) for r in results) >= 1


def test_every_skill_times_out_in_robot_time(robot, ticker) -> None:
    th = NearnessThresholds(sound_db=0.0)  # a level no tone reaches
    scene(robot, (0.6, 0.3, 0.0), ball=(1.1, 1.1))
    start = ticker.now
    result = ApproachSound(th, timeout=1.0).run(ticker)
    assert result.outcome == "timeout"
    assert result.start == pytest.approx(start) and 1.0 <= result.duration < 1.1
    assert ticker.now == pytest.approx(result.end)


def test_a_pat_interrupts_the_running_skill(robot, ticker) -> None:
    scene(robot, (0.6, 0.3, 0.0), ball=(1.1, 1.1))
    robot.emulator.with_world(lambda w: w.press("backSensorM", 0.5))
    result = ApproachSound(NearnessThresholds(sound_db=0.0), timeout=5.0).run(ticker)
    assert result.outcome == "interrupted" and result.patted
    assert result.duration < 1.0


def test_make_skills_names_the_primitive_options() -> None:
    assert sorted(make_skills(NearnessThresholds())) == sorted([
        "explore", "approach_ball", "capture_ball", "check_ball", "approach_sound:tone",
        "approach_sound:whistle"])
