"""``emulator://``: an embedded emulator on loopback, reached over URBI like a real robot.

This is the only module of the driver that imports :mod:`emulator`. The Robot cannot tell the
difference: it connects to ``127.0.0.1:<ephemeral port>`` with the URBI backend. The Emulator
object stays reachable as ``robot.emulator`` so that fault tests can kill and restart it.
"""

from __future__ import annotations

import logging

from ..url import RobotUrl
from .urbi import UrbiBackend

__all__ = ["EmulatorBackend"]

log = logging.getLogger(__name__)


class EmulatorBackend(UrbiBackend):
    """Starts ``Emulator(**url.emulator)`` on an ephemeral loopback port; stops it on close."""

    def __init__(self, url: RobotUrl) -> None:
        from emulator import Emulator

        super().__init__(url)
        self.emulator = Emulator(port=0, **url.emulator)
        self.emulator.start()
        speed = float(url.emulator.get("speed", 1.0))
        self.rate = 1.0 if url.lockstep else speed
        log.info("embedded emulator on 127.0.0.1:%d (%s)", self.emulator.port, url.emulator)

    @property
    def address(self) -> tuple[str, int]:
        return "127.0.0.1", self.emulator.port  # re-read: a restarted emulator may move

    def close(self) -> None:
        self.emulator.stop()
