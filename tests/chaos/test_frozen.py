"""Frozen brains: a driver (URBI) or a Link commander in a process of its own, walking the
robot, is stopped with SIGSTOP: its sockets stay open and nothing more comes from it, as when a
laptop hangs. The robot must stop by itself: by the walk command's expiry (every walk the
driver sends carries its duration), or, over the Link, by the lease the server drops when the
commander's heartbeats stop. A second connection watches the legs; the test's own processes
are killed after."""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest

import aibo_driver
from aibo_driver.link.server import LinkServer
from aibo_driver.safety import DEFAULT_EXPIRY
from emulator import Emulator
from tests.chaos.procs import walker
from tests.driver.test_stale import leg_spread

pytestmark = [
    pytest.mark.chaos,
    pytest.mark.realtime,
    pytest.mark.skipif(not hasattr(signal, "SIGSTOP"), reason="needs SIGSTOP"),
]
LEGS = ("legLF1", "legRF1", "legLH1", "legRH1")
STILL = math.radians(0.5)  # legs within this of their final pose are still


def watch_legs(robot, seconds: float) -> list[tuple[float, np.ndarray]]:
    """(arrival monotonic s, hip angles) of every sensor frame for ``seconds``."""
    frames = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = robot.wait_sensors(timeout=1.0)
        if frame is not None:
            frames.append((time.monotonic(), np.array([frame.joints[j] for j in LEGS])))
    return frames


def still_since(frames: list[tuple[float, np.ndarray]]) -> float:
    """When the legs last moved: the arrival of the first frame from which every later one
    stays within STILL of the last frame's pose."""
    final = frames[-1][1]
    moving = [t for t, legs in frames if np.abs(legs - final).max() > STILL]
    later = [t for t, _ in frames if not moving or t > moving[-1]]
    return later[0]


def test_a_frozen_driver_stops_walking_by_the_walk_commands_expiry(figures):
    with (
        Emulator(seed=7) as emu,
        aibo_driver.connect(f"urbi://127.0.0.1:{emu.port}?camera=off") as watcher,
        walker(f"urbi://127.0.0.1:{emu.port}?camera=off") as brain,
    ):
        assert leg_spread(watcher, 0.4) > math.radians(4), "the walk did not start"
        os.kill(brain.pid, signal.SIGSTOP)
        frozen = time.monotonic()
        frames = watch_legs(watcher, 1.5)
        stopped = still_since(frames) - frozen
        spread = np.ptp(np.array([legs for t, legs in frames if t > frozen + 1.0]), axis=0)
    figures["legs still after (s)"] = round(stopped, 3)
    figures["command expiry (s)"] = DEFAULT_EXPIRY
    assert spread.max() < math.radians(1), "still walking 1 s after the freeze"
    assert stopped < 0.5, f"the legs moved {stopped:.2f} s after the freeze"


def test_a_frozen_link_commander_loses_its_lease_and_the_robot_stops(figures):
    """The commander sets a 5 s command expiry, so that only the lease rule can stop the walk
    within the test (the served robot's walk would otherwise expire by itself first)."""
    with (
        aibo_driver.connect("emulator://?seed=8&camera=off") as served,
        LinkServer(served, "tcp://127.0.0.1:0") as server,
        walker(server.url, "5.0") as brain,
    ):
        lease = server.lease_timeout
        assert leg_spread(served, 0.4) > math.radians(4), "the walk did not start"
        assert server.commander is not None and served.command_expiry == 5.0
        os.kill(brain.pid, signal.SIGSTOP)
        frozen = time.monotonic()
        dropped = walking = None
        while time.monotonic() - frozen < lease + 2.0 and walking is None:
            if dropped is None and server.commander is None:
                dropped = time.monotonic() - frozen
            if walking is None and not served.safety.deadman.walking:
                walking = time.monotonic() - frozen
            time.sleep(0.005)
        frames = watch_legs(served, 1.0)
        stopped = still_since(frames) - frozen
        figures["lease timeout (s)"] = lease
        figures["lease dropped after (s)"] = None if dropped is None else round(dropped, 3)
        figures["walk stopped after (s)"] = None if walking is None else round(walking, 3)
        figures["legs still after (s)"] = round(stopped, 3)
        assert dropped is not None and walking is not None, "the frozen commander kept the lease"
        # from the last heartbeat, which came up to a heartbeat interval before the freeze
        assert lease - 0.5 <= dropped < lease + 0.5
        assert walking < lease + 0.5
        assert stopped < lease + 1.0
        assert server.stats.quiet_commanders == 1
        with aibo_driver.connect(server.url) as other:  # the lease is free for another brain
            other.motors_on()
            other.walk(0.08)
            assert other.has_lease
            other.stop()
