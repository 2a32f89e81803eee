"""The tap counts what it never saw (a recording fed by it misses those frames) and says so
when it closes."""

from __future__ import annotations

import logging
import time

import pytest

from aibo_driver import connect
from aibo_driver.view.publisher import StreamTap

pytestmark = pytest.mark.timeout(60)


def _until(check, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not check() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_the_tap_counts_and_logs_the_frames_a_latest_wins_slot_hid_from_it(caplog):
    with connect("emulator://?lockstep=1&seed=4") as robot:
        tap = StreamTap(robot, [], perception=False, derived=False)
        robot.advance(0.032)
        _until(lambda: tap.counts["camera"] and tap.counts["sensors"])
        first = {s: tap._last_seq[s] - tap.counts[s] + 1 for s in ("camera", "sensors")}
        robot.advance(1.0)  # 31 cycles at once: the slots hold only the newest frame
        last = robot.camera().seq
        _until(lambda: tap._last_seq.get("camera") == last and tap._last_seq.get("sensors")
               == robot.sensors(timeout=0).seq)
        with caplog.at_level(logging.WARNING, logger="aibo_driver.view.publisher"):
            tap.close()
    for stream in ("camera", "sensors"):
        assert tap.skipped[stream] > 0
        assert tap.counts[stream] + tap.skipped[stream] == tap._last_seq[stream] - first[stream] + 1
    assert "the tap never saw" in caplog.text
