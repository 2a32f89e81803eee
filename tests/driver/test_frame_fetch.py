"""``frames=fetch``: a lockstep emulator keeps each cycle's camera frame and the driver fetches
only the frames somebody looks at.

What a user must be able to rely on: the observations, the frames ``robot.camera()`` returns and
so the runs are those of a streamed camera, byte for byte, pipelined or not, however few frames
are looked at; a frame looked at too late is a clear, skipped :class:`CorruptFrame`.
"""

from __future__ import annotations

import hashlib

import pytest

import aibo_driver
from aibo_driver.errors import CorruptFrame
from aibo_driver.types import CameraFrame, HeldFrame
from protocols import ers7

CYCLE = ers7.TIMING.cycle
SEED = 6

pytestmark = pytest.mark.timeout(120)


def _run(url: str, looks: set[int], steps: int = 48) -> list[tuple]:
    """Walk and turn; at the steps in ``looks`` read the observation's ball and the frame."""
    out = []
    with aibo_driver.connect(url) as robot:
        robot.motors_on()
        for step in range(steps):
            if step == 4:
                robot.walk(0.12, 0.4)
            if step == 20:
                robot.head(pan=0.6, tilt=-0.3, duration=None)
            robot.advance(CYCLE)
            obs = robot.observe()
            if step in looks:
                frame = robot.camera()
                assert isinstance(frame, CameraFrame)
                digest = hashlib.sha1(frame.data).hexdigest()
                out.append((step, obs.robot_time, obs.camera_age, obs.ball, frame.robot_time,
                            frame.seq, frame.width, frame.format, digest))
    return out


@pytest.mark.parametrize("pipeline", ["pipeline=1&process=0", "pipeline=0"])
def test_fetched_frames_and_observations_are_the_streamed_ones(pipeline):
    looks = {0, 5, 6, 7, 13, 21, 22, 30, 41, 47}
    base = f"emulator://?lockstep=1&seed={SEED}&{pipeline}"
    streamed = _run(base, looks)
    fetched = _run(base + "&frames=fetch", looks)
    assert fetched == streamed
    assert len({row[-1] for row in fetched}) > 5  # the robot moved: the frames differ


def _walking_in_both(url: str, look) -> dict[str, object]:
    """``look(robot)`` on a walking, turning robot, with frames streamed and fetched."""
    out = {}
    for frames in ("stream", "fetch"):
        with aibo_driver.connect(f"{url}&frames={frames}") as robot:
            robot.motors_on()
            robot.walk(0.12, 0.4)
            out[frames] = look(robot)
    return out


def test_an_observation_read_late_fetches_its_own_frame():
    """The ball of an observation read a few cycles after it was made is that cycle's, as with
    a stream (the deferred frame, not the newest)."""

    def look(robot) -> list:
        kept = []
        for _ in range(10):
            robot.advance(CYCLE)
            kept.append(robot.observe())
        return [obs.ball for obs in kept[-4:]]  # the last four, read only now

    balls = _walking_in_both(f"emulator://?lockstep=1&seed={SEED}&pipeline=1&process=0", look)
    assert balls["fetch"] == balls["stream"]


def test_a_frame_no_longer_held_is_a_corrupt_frame_and_the_previous_state_is_kept():
    url = f"emulator://?lockstep=1&seed={SEED}&frames=fetch"
    with aibo_driver.connect(url) as robot:
        robot.advance(CYCLE)
        first = robot.observe()
        assert first.ball.pink_fraction >= 0.0  # looked at: fetched
        robot.advance(CYCLE)
        late = robot.observe()
        for _ in range(12):  # the emulator keeps the last 8 frames taken
            robot.advance(CYCLE)
        errors_before = robot.stats.protocol_errors
        # The observation made then is read now: its frame is gone, so the previous frame's
        # state stays (as for a frame that does not decode) and the loss is counted.
        assert late.camera_age == pytest.approx(CYCLE)
        assert late.ball == first.ball
        assert robot.stats.protocol_errors == errors_before + 1
        # The newest frame is fetched when asked for, once.
        frame = robot.camera()
        assert frame is robot.camera() and frame.robot_time == pytest.approx(robot.time())


def test_a_held_frame_is_fetched_once_and_asked_again_after_a_failure():
    frame = CameraFrame(0.064, 2, 208, 160, "jpeg", b"\xff\xd8\xff\xd9")
    calls = []

    def fetch(robot_time: float) -> CameraFrame:
        calls.append(robot_time)
        if len(calls) == 1:
            raise CorruptFrame("link down")
        return frame

    held = HeldFrame(0.064, fetch)
    assert (held.robot_time, held.seq) == (0.064, 2) and "held" in repr(held)
    with pytest.raises(CorruptFrame, match="link down"):
        held.fetch()
    assert held.fetch() is frame and held.fetch() is frame
    assert calls == [0.064, 0.064] and "fetched" in repr(held)


def test_a_long_pipelined_advance_keeps_the_frame_the_brain_is_at():
    """The frame of the brain's cycle is fetched behind the advance computed ahead, however many
    frames that one takes (more than the last 8 the emulator keeps)."""

    def look(robot) -> list:
        seen = []
        for dt in (0.5, 0.5, CYCLE, 1.0, CYCLE):
            robot.advance(dt)
            obs = robot.observe()
            seen.append((obs.robot_time, obs.ball, hashlib.sha1(robot.camera().data).digest()))
        return seen

    rows = _walking_in_both(f"emulator://?lockstep=1&seed={SEED}&pipeline=1&process=0", look)
    assert rows["fetch"] == rows["stream"]


def test_a_frame_whose_link_is_gone_is_skipped_not_raised():
    url = f"emulator://?lockstep=1&seed={SEED}&frames=fetch"
    robot = aibo_driver.connect(url)
    try:
        robot.advance(CYCLE)
        first = robot.observe()
        assert first.ball.pink_fraction >= 0.0
        robot.advance(CYCLE)
        unread = robot.observe()
    finally:
        robot.close()
    assert unread.ball == first.ball  # the frame could not be fetched: the previous state
