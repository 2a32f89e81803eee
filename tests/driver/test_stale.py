"""Stale-link detection: a real-time robot streams every 32 ms, so a link that carries nothing
is noticed long before the keep-alive ping times out. The emulator runs in its own process so
that SIGSTOP freezes it without closing anything, as a robot out of Wi-Fi range does."""

import math
import os
import signal
import time

import pytest

import aibo_driver
from aibo_driver import LinkLost, LinkStale, RetryableError
from aibo_driver.conformance import wait_for
from aibo_driver.errors import BadArgument
from aibo_driver.robot import Robot
from aibo_driver.safety import DEFAULT_STALE, StaleWatch
from aibo_driver.urbi import open_backend
from aibo_driver.urbi.backend import UrbiBackend
from aibo_driver.url import parse_url

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs SIGSTOP")
URL = "emulator://?process=1&camera=off&seed=4"


# ---- the age of the newest data, with a fake clock


def test_the_watch_goes_stale_past_its_bound_and_fresh_with_new_data():
    watch = StaleWatch(0.3)
    assert watch.update(heard=10.0, now=10.25) == (False, False)
    assert watch.update(heard=10.0, now=10.31) == (True, True)
    assert watch.since == 10.0  # the silence began with the last data
    assert watch.update(heard=10.0, now=12.0) == (True, False)
    assert watch.since == 10.0
    assert watch.update(heard=12.1, now=12.1) == (False, True)
    assert watch.since is None
    assert not watch.stale(heard=12.1, now=12.35) and watch.stale(heard=12.1, now=12.45)


def test_a_watch_without_a_bound_never_goes_stale():
    watch = StaleWatch(None)
    assert watch.update(heard=0.0, now=1e6) == (False, False)


@pytest.mark.parametrize("bound", [0, -0.1, math.nan, "0.3"])
def test_a_bad_bound_is_a_bad_argument(bound):
    with pytest.raises(BadArgument, match="stale-link bound"):
        StaleWatch(bound)


@pytest.mark.parametrize("bound", [-1.0, math.nan, "0.3"])
def test_a_robot_with_a_bad_bound_is_refused_before_it_connects(bound):
    parsed = parse_url("urbi://127.0.0.1:1")
    with pytest.raises(BadArgument, match="stale-link bound"):
        Robot(UrbiBackend(parsed), parsed, stale=bound)


def test_a_robot_takes_its_bound_from_the_url_or_its_argument():
    parsed = parse_url("urbi://127.0.0.1:1?stale=0.8")
    assert Robot(UrbiBackend(parsed), parsed).stale_after == 0.8
    assert Robot(UrbiBackend(parsed), parsed, stale=0.4).stale_after == 0.4
    assert Robot(UrbiBackend(parsed), parsed, stale=0).stale_after is None


def test_a_slowed_emulator_gets_a_wider_bound_and_stays_fresh():
    with aibo_driver.connect("emulator://?speed=0.05&camera=off") as robot:
        assert robot.stale_after == pytest.approx(DEFAULT_STALE / 0.05)
        robot.motors_on()
        for _ in range(3):  # a frame every 640 ms of PC time: more than the plain bound
            robot.wait_sensors(timeout=2.0)
            time.sleep(0.6)
            robot.walk(0.05)
            assert robot.connected


def test_the_url_sets_the_bound_and_lockstep_has_none():
    assert parse_url("urbi://h").stale == DEFAULT_STALE
    assert parse_url("urbi://h?stale=1.5").stale == 1.5
    assert parse_url("urbi://h?stale=0").stale is None
    assert parse_url("emulator://?lockstep=1").stale is None
    assert parse_url("emulator://?lockstep=1&stale=0").stale is None


def test_lockstep_silence_between_advances_is_normal():
    with aibo_driver.connect("emulator://?lockstep=1") as robot:
        assert robot.stale_after is None
        robot.motors_on()
        time.sleep(DEFAULT_STALE + 0.2)  # a brain thinking for a long time
        assert robot.connected
        robot.walk(0.08)
        robot.advance(0.032)


def test_link_stale_is_a_retryable_lost_link():
    err = LinkStale("urbi://aibo", 0.42, 0.3)
    assert isinstance(err, LinkLost) and isinstance(err, RetryableError)
    assert "0.42 s" in str(err) and "stale=" in str(err) and err.bound == 0.3


# ---- a frozen emulator process


def frozen_robot(**kwargs) -> Robot:
    """A real-time robot on an emulator child process (``robot.pid``), walking."""
    parsed = parse_url(URL)
    backend = open_backend(parsed)
    robot = Robot(backend, parsed, **kwargs)
    try:
        robot.open()
    except BaseException:
        robot.close()
        raise
    robot.pid = backend.process.pid
    robot.motors_on()
    return robot


@pytest.fixture
def robot():
    robot = frozen_robot()
    yield robot
    os.kill(robot.pid, signal.SIGCONT)  # never leave a stopped child behind
    robot.close()


def walk_until_stale(robot, limit: float = 2.0) -> float:
    """Walk every 32 ms; SIGSTOP the emulator; seconds until walk() raised LinkStale."""
    for _ in range(10):
        robot.walk(0.08)
        time.sleep(0.032)
    os.kill(robot.pid, signal.SIGSTOP)
    start = time.monotonic()
    with pytest.raises(LinkStale):
        while time.monotonic() - start < limit:
            robot.walk(0.08)
            time.sleep(0.005)
    return time.monotonic() - start


def leg_spread(robot, seconds: float) -> float:
    values = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = robot.wait_sensors(timeout=1.0)
        if frame is not None:
            values.append(frame.joints["legLF1"])
    return max(values) - min(values)


@pytest.mark.realtime
def test_a_frozen_robot_makes_walk_raise_within_half_a_second_and_recovers(robot):
    took = walk_until_stale(robot)
    assert took < 0.5, f"walk() raised LinkStale {took:.3f} s after SIGSTOP"
    assert not robot.connected and robot.data_age > robot.stale_after
    assert not robot.safety.deadman.walking  # nothing renews the walk into the silence
    with pytest.raises(LinkStale):
        robot.set_led("ledBFC", 1.0)
    with pytest.raises(LinkStale):  # stop() is queued for when the robot hears again
        robot.stop()
    time.sleep(0.3)
    os.kill(robot.pid, signal.SIGCONT)
    assert wait_for(lambda: robot.connected, 1.0), "the stream did not come back"
    assert robot.reconnects == 0  # the same connection
    assert leg_spread(robot, 0.6) < math.radians(1)  # the queued stop ran; no walk resumed
    robot.walk(0.08)  # commands work again
    robot.set_led("ledBFC", 1.0)
    assert robot.ping() < 0.5
    assert robot.reconnects == 0


@pytest.mark.realtime
def test_a_robot_frozen_past_the_ping_timeout_is_lost_and_reconnected_standing():
    robot = frozen_robot(link_timeout=1.0, ping_interval=0.2, connect_timeout=1.0)
    try:
        walk_until_stale(robot)
        assert wait_for(lambda: robot.data_age is None, 3.0), "the ping timeout did not run"
        with pytest.raises(LinkLost):
            robot.walk(0.08)
        os.kill(robot.pid, signal.SIGCONT)
        assert wait_for(lambda: robot.reconnects == 1, 10.0), "no reconnect within 10 s"
        assert wait_for(lambda: robot.connected, 2.0)
        assert leg_spread(robot, 0.6) < math.radians(1)  # it did not walk on its own
        assert not robot.safety.deadman.walking
        robot.walk(0.08)
        robot.stop()
    finally:
        os.kill(robot.pid, signal.SIGCONT)
        robot.close()
