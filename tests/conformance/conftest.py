"""Conformance suite: what a real ERS-7 running URBI for Aibo 1.0 must do for the driver.

Run ``pytest tests/conformance --robot urbi://192.168.1.20`` against a robot, or without
``--robot`` against an embedded emulator (``emulator://``). The ``--robot`` option itself is
registered in ``tests/conftest.py`` so that it works from any directory. Tests observe only what
the URBI server sends; tests marked ``emulator_only`` need to restart the server and are skipped
for other URLs.

The robot moves during this suite (head, legs, a short walk): put it on the floor with room
around it, or on a stand.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

import aibo_driver
from aibo_driver import Robot
from aibo_driver.url import RobotUrl, parse_url


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "emulator_only: needs an embedded emulator (emulator://); skipped otherwise"
    )


@pytest.fixture(scope="session")
def robot_url(request: pytest.FixtureRequest) -> str:
    return request.config.getoption("--robot")


@pytest.fixture(scope="session")
def parsed_url(robot_url: str) -> RobotUrl:
    return parse_url(robot_url)


@pytest.fixture(autouse=True)
def _emulator_only(request: pytest.FixtureRequest, parsed_url: RobotUrl) -> None:
    if request.node.get_closest_marker("emulator_only") and parsed_url.scheme != "emulator":
        pytest.skip("needs to restart the server: only with an emulator:// URL")


@pytest.fixture(scope="module")
def robot(robot_url: str) -> Iterator[Robot]:
    """One connection per test module, motors on, e-stop released, walking stopped after."""
    with aibo_driver.connect(robot_url) as r:
        r.motors_on()
        yield r
        if r.connected:
            r.release_estop()
            r.stop()


@pytest.fixture(scope="module")
def address(robot: Robot, parsed_url: RobotUrl) -> tuple[str, int]:
    """Where the URBI server listens (the embedded emulator's port for emulator://)."""
    if robot.emulator is not None:
        return "127.0.0.1", robot.emulator.port
    return parsed_url.host, parsed_url.port


@pytest.fixture
def settle(robot: Robot):
    """``settle(seconds)``: let robot time pass (advance in lockstep, sleep in real time)."""

    def run(seconds: float) -> None:
        if robot.lockstep:
            robot.advance(seconds)
            return
        # Real time: wait in robot time (sensor frame stamps), not on the PC clock, so a robot
        # or emulator that runs behind (a busy machine, a slow link) still gets its `seconds`.
        until = robot.sensors().robot_time + seconds
        deadline = time.monotonic() + 10 * seconds + 2.0
        while robot.sensors().robot_time < until and time.monotonic() < deadline:
            robot.wait_sensors(timeout=0.1)

    return run


@pytest.fixture
def frames_over(robot: Robot):
    """``frames_over(seconds)``: every sensor frame that arrives during that much robot time."""

    def run(seconds: float) -> list:
        frames = []
        if robot.lockstep:
            for _ in range(max(1, round(seconds / 0.032))):
                robot.advance(0.032)
                frames.append(robot.sensors())
            return frames
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            frame = robot.wait_sensors(timeout=1.0)
            if frame is not None:
                frames.append(frame)
        return frames

    return run
