"""The emulator SIGKILLed under a walking driver and restarted on the same port, as a robot that
loses power and reboots: the driver raises a typed, retryable error, reconnects by itself, and
the robot stands still until a fresh command. The emulator is a child process of the test
(``emulator.cli``, as ``emulator://?process=1`` runs it), so the kill is a real one: no close,
no goodbye, the kernel tears the sockets down."""

from __future__ import annotations

import math
import os
import signal
import time

import pytest

import aibo_driver
from aibo_driver import LinkLost, RetryableError
from aibo_driver.conformance import wait_for
from emulator.options import EmulatorOptions
from tests.chaos.procs import emulator_child
from tests.driver.test_stale import leg_spread

pytestmark = [pytest.mark.chaos, pytest.mark.realtime]


def test_a_killed_emulator_is_a_typed_error_a_reconnect_and_a_robot_standing_still(figures):
    options = EmulatorOptions(seed=9)
    first = emulator_child(options)
    second = None
    reconnects: list[int] = []
    try:
        url = f"urbi://127.0.0.1:{first.port}?camera=off"
        with aibo_driver.connect(url, on_reconnect=reconnects.append) as robot:
            robot.motors_on()
            for _ in range(4):
                robot.walk(0.08)
                time.sleep(0.1)
            assert leg_spread(robot, 0.2) > math.radians(4), "the walk did not start"
            os.kill(first.pid, signal.SIGKILL)
            killed = time.monotonic()
            error = None
            while error is None and time.monotonic() - killed < 2.0:
                try:
                    robot.walk(0.08)  # a brain that keeps walking into the outage
                except LinkLost as err:
                    error = err
                time.sleep(0.002)
            took = time.monotonic() - killed
            figures["typed error after (s)"] = round(took, 3)
            figures["error"] = type(error).__name__
            assert isinstance(error, RetryableError), "walk() kept returning after the kill"
            assert not robot.connected and not robot.safety.deadman.walking
            first.stop()  # reap it
            time.sleep(0.3)  # the robot reboots: a few failed attempts with backoff
            second = emulator_child(options, port=first.port)
            back = time.monotonic()
            assert wait_for(lambda: robot.reconnects == 1, 10.0), "no reconnect within 10 s"
            figures["reconnected after the restart (s)"] = round(time.monotonic() - back, 3)
            assert reconnects == [1] and robot.connected
            still = leg_spread(robot, 0.6)
            figures["leg range after the reconnect (deg)"] = round(math.degrees(still), 2)
            assert still < math.radians(1), "the robot walked on its own after the reconnect"
            assert not robot.safety.deadman.walking
            robot.motors_on()
            robot.walk(0.08)  # a fresh command walks again
            assert leg_spread(robot, 0.5) > math.radians(4)
            robot.stop()
    finally:
        first.stop()
        if second is not None:
            second.stop()
