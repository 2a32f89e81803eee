"""A cut link must not leave the robot walking: the driver's own expiry stops it.

Nothing in URBI 1.0's documentation says a kernel ends a client's jobs when its connection
closes (its jobs belong to the kernel; ``killall`` and tags end them), so the driver may not
count on it. Every walk the driver sends carries its duration (``robot.walk(ms)``, the command
expiry), so the robot stops by itself once renewals stop coming. Against an embedded emulator
this runs in the mode that keeps a closed connection's jobs running (``orphans=keep``), as
such a kernel would; against a robot, with whatever its kernel does.

The walker reaches the robot through a loopback proxy that is then stopped: its link is cut at
once, without a goodbye, and it cannot reconnect (a reconnect would stop the walk itself). A
second connection watches the legs.
"""

from __future__ import annotations

import math
import time
from urllib.parse import parse_qsl, urlencode, urlsplit

import pytest

import aibo_driver
from aibo_driver.conformance.faultpeer import CorruptingProxy
from aibo_driver.url import parse_url

pytestmark = [pytest.mark.urbi_only, pytest.mark.realtime]

LEGS = ("legLF1", "legRF1", "legLH1", "legRH1")


def keeping_orphans(url: str) -> str:
    """``url`` with ``orphans=keep`` for an emulator (a robot's kernel does what it does)."""
    parts = urlsplit(url)
    if parts.scheme != "emulator":
        return url
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    query["orphans"] = "keep"
    return parts._replace(query=urlencode(query)).geturl()


def leg_spread(robot, seconds: float) -> tuple[float, int]:
    """The largest range of a hip joint over ``seconds`` of frames, and how many frames."""
    frames = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = robot.wait_sensors(timeout=1.0)
        if frame is not None:
            frames.append(frame)
    spread = max((max(v) - min(v) for v in zip(*[[f.joints[j] for j in LEGS] for f in frames],
                                              strict=True)), default=0.0)
    return spread, len(frames)


def test_the_drivers_expiry_stops_a_walk_after_the_link_is_cut(robot_url):
    url = keeping_orphans(robot_url)
    if parse_url(url).lockstep:
        pytest.skip("a cut link in real time: lockstep robot time waits for the cut client")
    with aibo_driver.connect(url) as watcher:
        if watcher.emulator is not None:
            upstream = ("127.0.0.1", watcher.emulator.port)
        elif parse_url(url).scheme == "urbi":
            upstream = (parse_url(url).host, parse_url(url).port)
        else:
            pytest.skip("needs the robot's URBI address (an in-process emulator or urbi://)")
        with CorruptingProxy(upstream, faults=()) as proxy:
            walker = aibo_driver.connect(f"urbi://127.0.0.1:{proxy.port}?camera=off")
            try:
                walker.motors_on()
                expiry = walker.command_expiry
                for _ in range(6):  # a brain renewing every 0.1 s
                    walker.walk(0.08)
                    time.sleep(0.1)
                walking, _ = leg_spread(watcher, 0.1)
                assert walking > math.radians(2), "the walk did not start"
                walker.walk(0.08)
                proxy.stop()  # the link is cut: no stop, no more renewals, no reconnect
                cut = time.monotonic()
                if watcher.emulator is not None:  # the mode holds: the cut alone stopped nothing
                    still_walking, _ = leg_spread(watcher, 0.15)
                    assert still_walking > math.radians(2), "orphans=keep ended the walk"
                time.sleep(max(0.0, cut + expiry + 0.35 - time.monotonic()))  # to the stance
                spread, frames = leg_spread(watcher, 0.5)
            finally:
                walker.close()
    assert frames >= 5
    assert spread < math.radians(1), f"still walking {expiry + 0.35:.2f} s after the cut"
