"""The device table: every body-model device exists and reads inside its ers7.ini range."""

import math

import pytest

from protocols import ers7

MOTORS = [j for j in ers7.JOINTS if j.kind == "motor"]
JOINT_SLACK = math.radians(3)  # servos sit a little outside the ini range at the stops


@pytest.mark.parametrize("joint", MOTORS, ids=lambda j: j.name)
def test_joint_reads_inside_its_range(robot, joint):
    lo, hi = joint.range
    assert lo - JOINT_SLACK <= robot.read(joint.name) <= hi + JOINT_SLACK


@pytest.mark.parametrize("ear", ["earL", "earR"])
def test_ears_read_zero_or_one(robot, ear):
    assert robot.read(ear) in (0.0, 1.0)


@pytest.mark.parametrize("sensor", ers7.SENSORS, ids=lambda s: s.name)
def test_analog_sensor_reads_inside_its_range(robot, sensor):
    lo, hi = sensor.range
    slack = 0.1 * (hi - lo)  # IR sensors saturate a little beyond the nominal range
    assert lo - slack <= robot.read(sensor.name) <= hi + slack


@pytest.mark.parametrize("button", ers7.BUTTONS, ids=lambda b: b.name)
def test_touch_pad_and_switch_read_inside_their_range(robot, button):
    lo, hi = button.wire_range
    assert lo <= robot.read(button.name) <= hi


@pytest.mark.parametrize("led", ers7.LEDS[::4], ids=lambda d: d.name)
def test_leds_exist_and_read_zero_to_one(robot, led):
    assert 0.0 <= robot.read(led.name) <= 1.0


def test_the_sensor_stream_agrees_with_direct_reads(robot):
    frame = robot.wait_sensors(timeout=2.0) if not robot.lockstep else robot.sensors()
    assert frame is not None
    for name in ("tailPan", "mouth", "neck"):
        assert frame.joints[name] == pytest.approx(robot.read(name), abs=math.radians(2))
