"""`aibo view` on a lockstep robot: one work cycle per cycle of PC time, whatever an advance
costs, and a lost link is a one-line error with exit status 1, not a traceback."""

from __future__ import annotations

import argparse
import threading
import time

import pytest

from aibo_driver import connect
from aibo_driver.view import cli
from protocols.ers7 import TIMING

pytestmark = pytest.mark.timeout(60)

URL = "emulator://?lockstep=1&seed=1"


class _SlowCycles:
    """The lockstep emulator with each advance costing 10 ms more of PC time (a loaded
    machine, a bigger world)."""

    lockstep = True

    def __init__(self, robot) -> None:
        self._robot = robot

    def advance(self, dt: float) -> float:
        time.sleep(0.010)
        return self._robot.advance(dt)

    def audio(self, timeout: float = 0):
        return self._robot.audio(timeout=timeout)


def test_a_lockstep_robot_keeps_real_time_when_each_advance_costs_10_ms():
    with connect(URL) as robot:
        t0, wall = robot.time(), time.monotonic()
        cli._serve(_SlowCycles(robot), 2.0, threading.Event())
        ratio = (robot.time() - t0) / (time.monotonic() - wall)
    assert 0.93 <= ratio <= 1.05, f"{ratio:.2f}x real time"
    assert TIMING.cycle == pytest.approx(0.032)


def test_a_lost_link_is_one_line_and_exit_status_1(capsys, monkeypatch):
    robots = []

    def connect_and_lose(url):
        robot = connect(url)
        robots.append(robot)
        threading.Timer(0.5, robot.close).start()  # the link goes while the view serves
        return robot

    monkeypatch.setattr("aibo_driver.connect", connect_and_lose)
    args = argparse.Namespace(url=URL, host="127.0.0.1", port=0, seconds=20.0)
    assert cli.run(args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"aibo view: {URL}: link to") and "Traceback" not in "\n".join(err)
