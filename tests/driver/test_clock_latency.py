"""robot.time() over a slow link (issue 17 item 6): within 5 ms of the emulator's clock under a
symmetric delay; off by half the difference under an asymmetric one (NTP's error)."""

from __future__ import annotations

import statistics
import time

import pytest

import aibo_driver
from aibo_driver.clock import CYCLE, RobotClock

pytestmark = pytest.mark.timeout(60)


def clock_error(url: str, settle: float = 0.5) -> float:
    """Median of robot.time()'s estimate minus the emulator's own clock (s)."""
    with aibo_driver.connect(url) as robot:
        robot.wait_sensors(timeout=5.0)
        time.sleep(settle)  # stream messages to bound the offset
        errors = []
        for _ in range(15):
            pc, emulator_time = robot.emulator.clock_reading()
            errors.append(robot.clock.to_robot(pc) - emulator_time)
            time.sleep(0.011)
        return statistics.median(errors)


@pytest.mark.realtime
@pytest.mark.parametrize("query", ["", "?latency=0.05", "?latency=0.1&jitter=0.004"])
def test_robot_time_is_within_5_ms_under_a_symmetric_delay(query):
    assert abs(clock_error("emulator://" + query + ("&" if query else "?") + "camera=off")) < 0.005


@pytest.mark.realtime
def test_under_an_asymmetric_delay_robot_time_is_off_by_half_the_difference():
    error = clock_error("emulator://?latency_to_client=0.01&latency_from_client=0.07&camera=off")
    assert error == pytest.approx((0.07 - 0.01) / 2, abs=0.006)


def test_cycle_stamped_pongs_lift_the_stream_bound_by_half_the_round_trip():
    clock = RobotClock()
    offset, delay = -50.0, 0.1  # robot - PC; one-way delay each way
    for i in range(6):  # pongs stamped with their cycle, 0..32 ms before the robot's time
        t0 = 100.0 + i + 0.013 * i
        arrival = t0 + delay
        stamp = CYCLE * ((arrival + offset) // CYCLE)
        clock.add_sample(t0, stamp, arrival + delay)
    assert clock.offset < offset - 0.005  # the ping estimate is low (the bound is not in yet)
    for k in range(40):  # a stream message sent as its cycle ran arrives `delay` later
        stamp = CYCLE * (1700 + k)
        clock.observe_stamp(stamp, stamp - offset + delay)
    assert clock.offset == pytest.approx(offset, abs=0.0005)


def test_pongs_off_any_cycle_grid_keep_the_plain_estimate():
    clock = RobotClock()
    for i in range(6):
        t = 100.0 + i + 0.0171 * i
        clock.add_sample(t, t - 50.0 + 0.1, t + 0.2)  # exact stamps, 100 ms each way
    clock.observe_stamp(60.0, 110.1)  # a stream message 100 ms on its way
    assert clock.offset == pytest.approx(-50.0, abs=0.0005)  # the pings, not the bound
