"""The robot clock: NTP-style offset and round trip, robust to delayed replies."""

import random

import pytest

from aibo_driver.clock import RobotClock


def samples(offset, rtts, rate=1.0, start=100.0):
    """(sent, robot_time, received) triples for a robot clock = offset + rate * pc."""
    out, t = [], start
    for rtt in rtts:
        # the robot stamps at a random point of the round trip
        stamp = t + random.uniform(0.0, rtt)
        out.append((t, offset + rate * stamp, t + rtt))
        t += 1.0
    return out


def test_offset_and_rtt_from_clean_pings():
    clock = RobotClock()
    assert clock.offset is None and clock.now() is None
    for s in samples(-42.0, [0.001] * 10):
        clock.add_sample(*s)
    assert clock.offset == pytest.approx(-42.0, abs=0.001)
    assert clock.rtt == pytest.approx(0.001)
    assert clock.to_robot(200.0) == pytest.approx(158.0, abs=0.001)
    assert clock.to_local(158.0) == pytest.approx(200.0, abs=0.001)


def test_delayed_replies_do_not_move_the_offset():
    random.seed(3)
    clock = RobotClock()
    rtts = [0.002] * 20 + [0.4, 0.9, 0.25, 0.6, 0.3] * 2  # Nagle's 200 ms, Wi-Fi retries
    random.shuffle(rtts)
    for s in samples(5.0, rtts):
        clock.add_sample(*s)
    assert clock.offset == pytest.approx(5.0, abs=0.002)
    assert clock.rtt == pytest.approx(0.002)


def test_a_known_rate_is_used_for_fast_emulators():
    clock = RobotClock(rate=10.0)
    for s in samples(3.0, [0.001] * 5, rate=10.0):
        clock.add_sample(*s)
    assert clock.to_robot(1000.0) == pytest.approx(3.0 + 10_000.0, abs=0.01)


def test_a_robot_restart_resets_the_estimate():
    clock = RobotClock()
    for s in samples(500.0, [0.001] * 5):
        clock.add_sample(*s)
    for s in samples(-100.0, [0.001] * 2, start=200.0):  # robot time is back near 100 s
        clock.add_sample(*s)
    assert clock.offset == pytest.approx(-100.0, abs=0.001)
    assert clock.samples == 2


def test_a_reply_before_the_request_is_refused():
    with pytest.raises(ValueError):
        RobotClock().add_sample(2.0, 1.0, 1.0)


def test_stream_stamps_lift_an_estimate_biased_by_cycle_stamping():
    clock = RobotClock()
    # pongs stamped at the start of a 32 ms work cycle: the ping estimate is up to 32 ms low
    for i in range(10):
        t = 100.0 + i
        clock.add_sample(t, t - 50.030, t + 0.0002)
    assert clock.offset == pytest.approx(-50.030, abs=0.001)
    clock.observe_stamp(robot_time=60.0, received=110.0005)  # a frame stamped 0.5 ms ago
    assert clock.offset == pytest.approx(-50.0005, abs=0.0001)
    assert clock.to_robot(110.0005) >= 60.0  # a frame is never younger than zero


def test_old_stream_bounds_expire():
    clock = RobotClock(bound_window=5.0)
    clock.add_sample(100.0, 0.0, 100.001)
    clock.observe_stamp(robot_time=10.0, received=100.0)  # an outlier bound
    assert clock.offset == pytest.approx(-90.0)
    clock.observe_stamp(robot_time=6.0, received=106.0)
    assert clock.offset == pytest.approx(-100.0, abs=0.01)  # back to the pings and new bound
