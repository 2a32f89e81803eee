"""Every camera format and resolution decodes to the size the header promises."""

import time

import pytest

from protocols import ers7


def next_frame(robot, fmt, size, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if robot.lockstep:
            robot.advance(0.032)
            frame = robot.camera()
        else:
            frame = robot.wait_camera(timeout=0.5)
        if frame is not None and (frame.format, frame.width, frame.height) == (fmt, *size):
            return frame
    pytest.fail(f"no {fmt} {size} frame within {timeout} s")


@pytest.mark.parametrize("resolution", sorted(ers7.CAMERA.resolutions))
@pytest.mark.parametrize("fmt", ["jpeg", "YCbCr"])
def test_format_and_resolution_decode_to_the_right_size(robot, fmt, resolution):
    size = ers7.CAMERA.resolutions[resolution]
    robot.configure_camera(fmt, resolution)
    try:
        frame = next_frame(robot, fmt, size)
        assert frame.bgr().shape == (size[1], size[0], 3)
        later = next_frame(robot, fmt, size)
        assert later.robot_time > frame.robot_time and later.seq > frame.seq
    finally:
        robot.configure_camera("jpeg", 0)
