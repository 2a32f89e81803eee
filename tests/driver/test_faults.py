"""Fault tests: the server killed mid-stream, a slow lossy-latency link, damaged replies."""

import logging
import math
import time

import pytest

import aibo_driver
from aibo_driver import LinkLost
from aibo_driver.conformance import wait_for
from aibo_driver.conformance.faultpeer import ALL_FAULTS, CorruptingProxy


def leg_spread(robot, seconds):
    values = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = robot.wait_sensors(timeout=1.0)
        if frame is not None:
            values.append(frame.joints["legLF1"])
    return max(values) - min(values)


@pytest.mark.realtime
def test_server_killed_and_restarted_mid_stream(caplog):
    caplog.set_level(logging.INFO, logger="aibo_driver")
    reconnects = []
    with aibo_driver.connect("emulator://?seed=2", on_reconnect=reconnects.append) as robot:
        robot.motors_on()
        robot.walk(0.1)
        assert leg_spread(robot, 0.3) > math.radians(4)
        list(robot.audio(timeout=0))
        emu = robot.emulator
        emu.stop()  # killed, mid-walk and mid-stream
        assert wait_for(lambda: not robot.connected, 5.0)
        with pytest.raises(LinkLost) as info:
            robot.walk(0.1)
        assert isinstance(info.value, aibo_driver.RetryableError)
        time.sleep(0.5)  # a few failed attempts with backoff
        emu.start()  # back on the same port, a fresh robot
        assert wait_for(lambda: robot.reconnects == 1, 10.0)
        assert reconnects == [1]
        assert robot.wait_sensors(timeout=2.0) is not None
        assert leg_spread(robot, 0.5) < math.radians(1)  # it did not walk on its own
        assert not robot.safety.deadman.walking
        # the sound lost during the outage shows up as a gap, never silently
        time.sleep(0.1)
        chunks = list(robot.audio(timeout=0))
        assert chunks and chunks[0].gap >= 10
    text = caplog.text
    assert "link to emulator://?seed=2 down" in text
    assert "reconnect attempt 1" in text and "reconnected to emulator://?seed=2" in text


@pytest.mark.realtime
def test_camera_flows_on_a_2_mbps_link_with_delayed_small_writes():
    url = "emulator://?bandwidth=2000000&small_write_delay=0.2"
    with aibo_driver.connect(url) as robot:
        first = robot.wait_camera(timeout=3.0)
        assert first is not None
        time.sleep(1.5)  # a slow consumer: 1.5 s without looking
        latest = robot.camera()
        assert latest.seq > first.seq + 10  # frames kept coming
        age = robot.time() - latest.robot_time
        assert age < 0.5, f"the consumer got a stale frame ({age:.2f} s old)"
        seen = {robot.wait_camera(timeout=1.0).seq for _ in range(5)}
        assert len(seen) == 5  # and keep coming, each newer than the last
        assert robot.stats.protocol_errors == 0


def test_damaged_replies_are_counted_logged_and_resynchronised(caplog):
    from emulator import Emulator

    with Emulator(seed=4, lockstep=True) as emu:
        proxy = CorruptingProxy(("127.0.0.1", emu.port), start_after=10, every=4)
        url = f"urbi://127.0.0.1:{proxy.port}?lockstep=1"
        with proxy, aibo_driver.connect(url) as robot:
            for _ in range(100):
                robot.advance(0.032)
                if proxy.done:
                    break
            robot.advance(0.32)
            stats = robot.stats
            latest = robot.sensors()
    assert proxy.injected == [f.__name__ for f in ALL_FAULTS]
    assert stats.protocol_errors >= len(ALL_FAULTS)
    assert stats.connected and stats.reconnects == 0
    assert latest.robot_time >= proxy.last_fault_time_ms / 1000 + 0.3  # frames still flow
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert sum("malformed" in w or "corrupt" in w for w in warnings) >= len(ALL_FAULTS)


def test_a_link_cut_inside_a_message_is_a_reconnect_not_a_crash():
    from emulator import Emulator

    with Emulator(seed=4) as emu:
        proxy = CorruptingProxy(("127.0.0.1", emu.port), faults=())
        with proxy, aibo_driver.connect(f"urbi://127.0.0.1:{proxy.port}") as robot:
            assert robot.wait_camera(timeout=2.0) is not None
            emu.drop_connections()  # the server vanishes, maybe half-way through a frame
            assert wait_for(lambda: robot.reconnects == 1, 10.0)
            assert robot.wait_sensors(timeout=2.0) is not None
