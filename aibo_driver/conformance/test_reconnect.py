"""After the server goes away the driver reconnects by itself, restores the streams, says so,
and never moves the robot again without a fresh command. Restarting the server needs the
embedded emulator, so these run only with an emulator:// URL."""

import math
import time

import pytest

import aibo_driver
from aibo_driver import LinkLost
from aibo_driver.conformance import wait_for

pytestmark = pytest.mark.emulator_only


def leg_frames(robot, seconds):
    frames = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if robot.lockstep:
            robot.advance(0.032)
            frames.append(robot.sensors())
        else:
            frame = robot.wait_sensors(timeout=1.0)
            if frame is not None:
                frames.append(frame)
    return frames


def spread(frames):
    values = [f.joints["legLF1"] for f in frames]
    return max(values) - min(values)


@pytest.fixture
def own_robot(robot_url):
    calls = []
    with aibo_driver.connect(robot_url, on_reconnect=calls.append) as r:
        r.motors_on()
        r.calls = calls
        yield r


@pytest.mark.realtime
def test_reconnect_after_the_server_restarts(own_robot):
    robot = own_robot
    robot.walk(0.08)
    leg_frames(robot, 0.2)
    robot.emulator.restart()
    with pytest.raises(LinkLost):  # while down, commands fail with a retryable error
        wait_for(lambda: not robot.connected, 2.0)
        robot.walk(0.08)
    assert wait_for(lambda: robot.reconnects == 1, 10.0), "no reconnect within 10 s"
    assert robot.calls == [1] and robot.connected
    frames = leg_frames(robot, 0.3)
    assert frames[0].robot_time < 1.0  # a rebooted robot: its clock started again
    assert frames and frames[-1].seq > frames[0].seq  # streams restored
    assert robot.camera() is not None


def test_a_dropped_link_never_resumes_motion(own_robot):
    robot = own_robot
    for _ in range(3):
        robot.walk(0.08)
        leg_frames(robot, 0.1)
    robot.emulator.drop_connections()  # the robot lives on; only the link went
    assert wait_for(lambda: robot.reconnects == 1, 10.0), "no reconnect within 10 s"
    leg_frames(robot, robot.command_expiry + 0.3)  # the robot-side bound ran out meanwhile
    assert spread(leg_frames(robot, 0.5)) < math.radians(1), "the walk resumed by itself"
    robot.walk(0.08)  # a fresh command walks again
    assert spread(leg_frames(robot, 0.4)) > math.radians(4)
    robot.stop()
