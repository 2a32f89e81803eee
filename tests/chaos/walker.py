"""A brain in a process of its own, for the fault suite: ``python -m tests.chaos.walker URL
[EXPIRY]`` connects to URL (any robot URL: ``urbi://``, ``link://``), switches the motors on
and walks forward, renewing the command every 0.1 s, until it is killed. It writes ``walking``
on stdout once the first walk is sent. A test freezes it (SIGSTOP) to see what the robot does
when its brain stops talking without closing anything."""

from __future__ import annotations

import sys
import time

import aibo_driver


def main(argv: list[str]) -> int:
    url = argv[0]
    expiry = float(argv[1]) if len(argv) > 1 else None
    robot = aibo_driver.connect(url, expiry=expiry)
    robot.motors_on()
    robot.walk(0.08)
    sys.stdout.write("walking\n")
    sys.stdout.flush()
    while True:
        time.sleep(0.1)
        robot.walk(0.08)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
