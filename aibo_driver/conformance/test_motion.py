"""Motion: joints reach targets, limits hold, the e-stop latches, walking expires."""

import math

import pytest

from aibo_driver import EStopActive
from protocols import ers7

TOLERANCE = math.radians(3)


def test_a_joint_moves_to_its_target_and_reads_back(robot, settle):
    robot.set_joints({"headPan": 0.5}, duration=0.4)
    settle(0.9)
    assert robot.read("headPan") == pytest.approx(0.5, abs=TOLERANCE)
    robot.head(pan=0.0, duration=0.3)
    settle(0.6)
    assert robot.read("headPan") == pytest.approx(0.0, abs=TOLERANCE)


@pytest.mark.every_joint
def test_targets_beyond_the_limits_are_clamped(robot, settle):
    robot.set_joints({"tailPan": 3.0, "headTilt": 3.0}, duration=0.3)
    settle(0.8)
    for name in ("tailPan", "headTilt"):
        assert robot.read(name) == pytest.approx(ers7.joint(name).limit[1], abs=TOLERANCE)
    robot.set_joints({"tailPan": 0.0, "headTilt": 0.0}, duration=0.3)
    settle(0.5)


def test_estop_latches_until_released(robot, settle):
    robot.estop()
    try:
        assert robot.estop_active
        for command in (lambda: robot.walk(0.05), lambda: robot.head(pan=0.3), robot.motors_on):
            with pytest.raises(EStopActive):
                command()
    finally:
        robot.release_estop()
    assert not robot.estop_active
    robot.motors_on()  # motion is accepted again
    robot.head(pan=0.0, duration=0.2)
    settle(0.1)


@pytest.mark.urbi_only
def test_estop_cuts_motor_power_until_motors_on(robot, settle):
    robot.estop()
    try:
        settle(0.1)
        assert robot.request("headPan.load").value == 0.0
        assert robot.request("legRF2.load").value == 0.0
    finally:
        robot.release_estop()
    settle(0.1)
    assert robot.request("headPan.load").value == 0.0  # releasing never powers the motors
    robot.motors_on()
    settle(0.1)
    assert robot.request("headPan.load").value == 1.0


def spread(frames, joint):
    values = [f.joints[joint] for f in frames]
    return max(values) - min(values) if values else 0.0


@pytest.mark.realtime
def test_command_expiry_stops_a_walk(robot, frames_over):
    frames = []
    for _ in range(6):  # a brain renewing every 0.1 s
        robot.walk(0.08)
        frames += frames_over(0.1)
    assert max(spread(frames, j) for j in ("legLF1", "legRF1")) > math.radians(4), "no walk"
    frames_over(robot.command_expiry + 0.35)  # expiry plus settling back to the stance
    still = frames_over(0.5)
    assert len(still) >= 5
    assert max(spread(still, j) for j in ("legLF1", "legRF1", "legLH3")) < math.radians(1)
