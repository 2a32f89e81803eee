"""The Tekkotsu backend: a robot running Tekkotsu (CMU), reached through its network servers.

* ``tekkotsu://host[:port]``: a real ERS-7 booted with Tekkotsu (or ``aibo emulator --firmware
  tekkotsu``); ``port`` is the ControllerGUI's (default 10020), the other servers sit at the
  same offset from their defaults.
* ``emulator://?firmware=tekkotsu``: an embedded emulator serving Tekkotsu on free loopback
  ports (:mod:`.embedded`, this package's one module that imports ``emulator``).

Both give the same :class:`~aibo_driver.robot.Robot` as ``urbi://``. Modules: ``units`` (every
conversion between Tekkotsu's numbers and the driver's), ``session`` (sans-I/O: bytes to events,
commands to bytes), ``backend`` (sockets and the reader thread).
"""

from __future__ import annotations

from aibo_driver.tekkotsu.backend import TekkotsuBackend
from aibo_driver.url import RobotUrl

__all__ = ["TekkotsuBackend", "open_backend"]


def open_backend(url: RobotUrl) -> TekkotsuBackend:
    """The backend for a parsed Tekkotsu URL (an ``emulator://`` one starts its emulator now)."""
    if url.scheme == "emulator":
        from aibo_driver.tekkotsu.embedded import (
            TekkotsuEmulatorBackend,  # only emulator:// users load the emulator
        )

        return TekkotsuEmulatorBackend(url)
    return TekkotsuBackend(url)
