"""The primitive options of Fig. 3 on the lockstep emulator: each terminates as specified.

The skills see only the Robot API; the tests set the scene and read the ground truth through the
emulator handle the driver exposes for tests (``robot.emulator.with_world``).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

import aibo_driver
from brain.skills import (
    ApproachBall,
    ApproachExperimenter,
    ApproachSound,
    CaptureBall,
    CheckBall,
    Explore,
    Ticker,
    make_skills,
)
from brain.state import NearnessThresholds, sound_level_db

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


def test_approach_ball_gives_up_on_a_ball_it_cannot_reach(robot, ticker) -> None:
    # The ball in the gap between the speaker box and the west wall; the box is in the way.
    scene(robot, (0.12, 0.87, 1.88), ball=(0.05, 1.1))
    result = ApproachBall(NearnessThresholds(ball_pixels=4000.0)).run(ticker)
    assert result.outcome == "blocked"
    assert result.detail["max_pixels"] < 4000.0 and result.duration < 5.0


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
    # calling the robot: each leg turns toward the claps (a quarter turn resolves front/back).
    scene(robot, (0.50, 1.07, math.pi), captured=True)  # the ball brought to the speaker
    ticker.wait(0.2)
    scene(robot, (0.45, 0.55, math.pi / 2), captured=True)
    skill = ApproachExperimenter(NearnessThresholds(), timeout=40.0)
    spot = (1.22, 0.30)
    before = math.dist(truth(robot)["pose"][:2], spot)
    result = skill.run(ticker)
    after = truth(robot)["pose"]
    assert result.detail["claps"] >= 3
    assert math.dist(after[:2], spot) < before - 0.2
    if result.outcome == "done":  # arrived: the east wall is right ahead
        assert result.arrived and result.detail["obstacle"] <= 0.13
        assert abs(math.atan2(spot[1] - after[1], spot[0] - after[0]) - after[2]) < 0.8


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
