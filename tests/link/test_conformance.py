"""A representative subset of the conformance suite (tests/conformance), run through link://.

The conformance checks are imported as they are and run against a LinkRobot: an embedded
lockstep emulator served by a LinkServer on an ephemeral loopback port. The checks left out
talk raw URBI to the robot (banner, tags, malformed replies, ``robot.request``) or restart the
emulator's server (``emulator_only``); tests/link/test_serve.py covers the Link's own
reconnects and its real-time streams.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

import aibo_driver
from aibo_driver.link import LinkRobot
from aibo_driver.serve import LinkServer
from tests.conformance.conftest import frames_over, settle
from tests.conformance.test_camera import test_format_and_resolution_decode_to_the_right_size
from tests.conformance.test_devices import (
    test_analog_sensor_reads_inside_its_range,
    test_joint_reads_inside_its_range,
    test_the_sensor_stream_agrees_with_direct_reads,
)
from tests.conformance.test_microphone import (
    test_microphone_format,
    test_microphone_is_continuous_over_many_chunks,
)
from tests.conformance.test_motion import (
    test_a_joint_moves_to_its_target_and_reads_back,
    test_command_expiry_stops_a_walk,
    test_targets_beyond_the_limits_are_clamped,
)
from tests.conformance.test_sensors import (
    test_distances_and_gravity_are_sane,
    test_sensor_frames_come_every_work_cycle,
    test_touch_pads_and_switches_are_sane,
)
from tests.conformance.test_session import test_the_driver_keeps_the_kernel_id

__all__ = [  # what pytest collects from here, with the fixtures below
    "frames_over",
    "settle",
    "test_a_joint_moves_to_its_target_and_reads_back",
    "test_analog_sensor_reads_inside_its_range",
    "test_command_expiry_stops_a_walk",
    "test_distances_and_gravity_are_sane",
    "test_format_and_resolution_decode_to_the_right_size",
    "test_joint_reads_inside_its_range",
    "test_microphone_format",
    "test_microphone_is_continuous_over_many_chunks",
    "test_sensor_frames_come_every_work_cycle",
    "test_targets_beyond_the_limits_are_clamped",
    "test_the_driver_keeps_the_kernel_id",
    "test_the_sensor_stream_agrees_with_direct_reads",
    "test_touch_pads_and_switches_are_sane",
]


@pytest.fixture(scope="module")
def robot() -> Iterator[LinkRobot]:
    """The conformance suite's robot through link://, in lockstep (exactly reproducible: the
    real-time checks of this suite depend on the machine keeping up with real time)."""
    with (
        aibo_driver.connect("emulator://?seed=7&lockstep=1") as served,
        LinkServer(served, "tcp://127.0.0.1:0") as server,
        aibo_driver.connect(server.url) as link_robot,
    ):
        assert isinstance(link_robot, LinkRobot)
        assert link_robot.lockstep == served.lockstep
        link_robot.motors_on()
        yield link_robot
        if link_robot.connected:
            link_robot.release_estop()
            link_robot.stop()
