"""Conformance suite: what a real ERS-7 running URBI for Aibo 1.0 must do for the driver.

Run ``pytest aibo_driver/conformance --robot urbi://192.168.1.20`` against a robot, without
``--robot`` against an embedded emulator (``emulator://``), or with ``--robot link://HOST:PORT``
against a robot shared by ``aibo serve``. The ``--robot`` option is registered here,
so ``pytest --pyargs aibo_driver.conformance`` works from any directory.

Most tests use only the Robot API, so they hold for every backend. Markers say what else a
test needs; other URLs skip it, saying why:

* ``urbi_only``: the robot's own URBI server (a raw socket to it, ``robot.request``), which
  ``urbi://`` and ``emulator://`` give and ``link://`` and Tekkotsu robots do not;
* ``emulator_only``: an embedded URBI emulator to restart (``emulator://`` only);
* ``every_joint``: moves joints other than the head, which Tekkotsu's remote control cannot.

A Tekkotsu robot (``tekkotsu://``, or ``emulator://?firmware=tekkotsu``) counts as the robot
kind ``tekkotsu`` here (:func:`robot_kind`).

The robot moves during this suite (head, legs, a short walk): put it on the floor with room
around it, or on a stand.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest

import aibo_driver
from aibo_driver import RobotAPI
from aibo_driver.url import ROBOT_SCHEMES, URBI_SCHEMES, RobotUrl, parse_url, scheme_of

#: marker -> (the robot kinds (:func:`robot_kind`) that give what the test needs, why others
#: skip it)
NEEDS = {
    "urbi_only": (
        URBI_SCHEMES,
        "talks raw URBI to the robot's own server (a socket, robot.request); {scheme}:// "
        "offers the Robot API only",
    ),
    "emulator_only": (
        ("emulator",),
        "restarts the robot's server: needs an embedded URBI emulator (emulator://), not "
        "{scheme}://",
    ),
    "every_joint": (
        ("urbi", "emulator", "link", "replay"),
        "moves joints beyond the head, which Tekkotsu's remote control ({scheme}://) cannot",
    ),
}


def robot_kind(url: str) -> str:
    """What a robot URL reaches, for :data:`NEEDS`: its scheme, but ``tekkotsu`` for every
    Tekkotsu robot (an ``emulator://?firmware=tekkotsu`` too). Raises
    :class:`~aibo_driver.errors.BadUrl` for a URL :func:`aibo_driver.connect` cannot open."""
    scheme = scheme_of(url)
    if scheme in ROBOT_SCHEMES and parse_url(url).firmware == "tekkotsu":
        return "tekkotsu"
    return scheme


def pytest_addoption(parser):
    parser.addoption(
        "--robot",
        default="emulator://",
        help="robot URL for aibo_driver/conformance: urbi://HOST[:PORT] for a real ERS-7, "
        "tekkotsu://HOST[:PORT] for one running Tekkotsu, emulator://[?...] for an embedded "
        "emulator (default), or link://HOST:PORT for a robot shared by `aibo serve`",
    )


def pytest_configure(config: pytest.Config) -> None:
    for name, (schemes, _) in NEEDS.items():
        config.addinivalue_line(
            "markers", f"{name}: needs a {' or '.join(schemes)} URL; skipped for the others"
        )


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Skip, before any fixture connects, what the --robot URL cannot give."""
    scheme = robot_kind(item.config.getoption("--robot"))
    for name, (schemes, why) in NEEDS.items():
        if item.get_closest_marker(name) and scheme not in schemes:
            pytest.skip(why.format(scheme=scheme))


@pytest.fixture(scope="session")
def robot_url(request: pytest.FixtureRequest) -> str:
    return request.config.getoption("--robot")


@pytest.fixture(scope="session")
def parsed_url(robot_url: str) -> RobotUrl:
    """The URBI URL (urbi_only tests): host, port and lockstep of the robot's own server."""
    return parse_url(robot_url)


@pytest.fixture(scope="module")
def robot(robot_url: str) -> Iterator[RobotAPI]:
    """One connection per test module, motors on, e-stop released, walking stopped after."""
    with aibo_driver.connect(robot_url) as r:
        r.motors_on()
        yield r
        if r.connected:
            r.release_estop()
            r.stop()


@pytest.fixture(scope="module")
def address(robot: RobotAPI, parsed_url: RobotUrl) -> tuple[str, int]:
    """Where the URBI server listens (urbi_only tests; the embedded emulator's port for
    emulator://)."""
    if robot.emulator is not None:
        return "127.0.0.1", robot.emulator.port
    return parsed_url.host, parsed_url.port


@pytest.fixture
def settle(robot: RobotAPI):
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
def frames_over(robot: RobotAPI):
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
