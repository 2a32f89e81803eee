"""Damaged replies (bad prefixes, line noise, truncated lists and binaries, absurd sizes) are
reported as typed errors and the connection resynchronises without a reconnect. The damage is
done by a loopback proxy to the robot under test (aibo_driver/conformance/faultpeer.py)."""

import time

import pytest

import aibo_driver
from aibo_driver.conformance.faultpeer import ALL_FAULTS, CorruptingProxy

pytestmark = pytest.mark.urbi_only  # the proxy damages URBI bytes


def test_the_driver_survives_malformed_replies(address, parsed_url, caplog):
    with CorruptingProxy(address, start_after=30, every=5) as proxy:
        url = f"urbi://127.0.0.1:{proxy.port}" + ("?lockstep=1" if parsed_url.lockstep else "")
        with aibo_driver.connect(url) as robot:
            end = time.monotonic() + 10.0
            while not proxy.done and time.monotonic() < end:
                if robot.lockstep:
                    robot.advance(0.032)
                else:
                    time.sleep(0.05)
            assert proxy.done, f"only {proxy.injected} injected"
            fault_time = proxy.last_fault_time_ms / 1000.0
            frame = None
            end = time.monotonic() + 3.0
            while time.monotonic() < end:  # the streams carry on past the damage
                if robot.lockstep:
                    robot.advance(0.032)
                frame = robot.wait_sensors(timeout=0.5) if not robot.lockstep else robot.sensors()
                if frame is not None and frame.robot_time > fault_time + 0.1:
                    break
            stats = robot.stats
    assert frame is not None and frame.robot_time > fault_time + 0.1
    assert stats.reconnects == 0 and stats.connected
    assert stats.protocol_errors >= len(ALL_FAULTS) - 1  # a truncated BIN may hide one more
    assert any("malformed" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize("fault", ALL_FAULTS, ids=lambda f: f.__name__)
def test_each_fault_alone_is_counted(address, parsed_url, fault):
    with CorruptingProxy(address, faults=(fault,), start_after=10, every=1) as proxy:
        url = f"urbi://127.0.0.1:{proxy.port}" + ("?lockstep=1" if parsed_url.lockstep else "")
        with aibo_driver.connect(url) as robot:
            end = time.monotonic() + 5.0
            while (not proxy.done or robot.stats.protocol_errors == 0) and time.monotonic() < end:
                if robot.lockstep:
                    robot.advance(0.032)
                else:
                    time.sleep(0.05)
            assert robot.stats.protocol_errors >= 1
            assert robot.connected
