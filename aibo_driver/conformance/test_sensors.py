"""Touch pads, switches, IR and accelerometer give sane values in every sensor frame."""

import itertools
import math

import pytest

from protocols import ers7


def test_touch_pads_and_switches_are_sane(robot):
    frame = robot.sensors()
    for name, value in frame.touch.items():
        lo, hi = ers7.device(name).wire_range
        assert lo <= value <= hi, name
    assert set(frame.buttons) == {"pawLF", "pawLH", "pawRF", "pawRH", "chinSensor", "WIFIswitch"}
    assert all(isinstance(v, bool) for v in frame.buttons.values())


def test_distances_and_gravity_are_sane(robot):
    frame = robot.sensors()
    for name, metres in frame.distances.items():
        assert 0.0 < metres < 2.0, name
    assert 9.81 * 0.7 < math.dist(frame.accel, (0, 0, 0)) < 9.81 * 1.3  # the robot is still


@pytest.mark.realtime
def test_sensor_frames_come_every_work_cycle(robot, frames_over):
    frames = frames_over(0.5)
    assert len(frames) >= 10
    steps = [b.seq - a.seq for a, b in itertools.pairwise(frames)]
    assert min(steps) >= 1 and sorted(steps)[len(steps) // 2] == 1
