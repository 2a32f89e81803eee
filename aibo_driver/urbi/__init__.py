"""Backends: how the Robot reaches a robot. Every backend ends in an URBI connection.

* ``urbi://host[:port]``: a real ERS-7 running the URBI 1.0 memory stick (or any server that
  speaks the same bytes, e.g. ``aibo emulator``).
* ``emulator://``: starts an embedded emulator on loopback and connects to it over URBI, the
  same code path as a real robot (:mod:`.embedded`, the one module that imports ``emulator``),
  in a thread or (``?process=1``) a child process.

Both take ``?lockstep=1&pipeline=1``: the connection keeps the robot one advance ahead of the
caller (:meth:`.urbi.UrbiConnection.advance`); and, with lockstep, ``frames=fetch``: the camera
loop only takes frames and the ones looked at are fetched
(:meth:`.urbi.UrbiConnection.fetch_frame`).
"""

from __future__ import annotations

from aibo_driver.urbi.backend import UrbiBackend
from aibo_driver.url import RobotUrl

__all__ = ["Backend", "open_backend"]

Backend = UrbiBackend  # the interface: .rate, .connect(on_event, on_down, timeout), .close()


def open_backend(url: RobotUrl) -> Backend:
    """The backend for a parsed URL (an ``emulator://`` one starts its emulator now)."""
    if url.scheme == "emulator":
        from aibo_driver.urbi.embedded import (
            EmulatorBackend,  # only emulator:// users load the emulator
        )

        return EmulatorBackend(url)
    return UrbiBackend(url)
