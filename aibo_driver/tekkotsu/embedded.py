"""``emulator://?firmware=tekkotsu``: an embedded emulator serving Tekkotsu on loopback.

The Tekkotsu twin of :mod:`aibo_driver.urbi.embedded`, and the one module of this package that
imports the emulator: a :class:`emulator.tekkotsu.TekkotsuEmulator` thread on free loopback ports
(``free_ports``; a restarted one may move, so the ports are read again on each connect),
reachable as ``robot.emulator`` so that tests can stop and restart it. The Robot then connects
with the Tekkotsu backend, the same code path as a real robot.

Options (the query's other keys): ``seed`` (int), ``light`` (the World's lighting) and ``speed``
(real-time factor); ``lockstep=1`` and ``layout=`` are the URL's own.
"""

from __future__ import annotations

import logging

from aibo_driver.errors import BadUrl
from aibo_driver.tekkotsu.backend import SERVERS, TekkotsuBackend
from aibo_driver.url import RobotUrl

__all__ = ["TekkotsuEmulatorBackend", "emulator_kwargs"]

log = logging.getLogger(__name__)
_OPTIONS = {"seed": int, "light": str, "speed": float}


def emulator_kwargs(url: RobotUrl) -> dict[str, object]:
    """The TekkotsuEmulator keyword arguments of an ``emulator://?firmware=tekkotsu`` URL.

    Raises :class:`~aibo_driver.errors.BadUrl` for an unknown option or a value of the wrong kind.
    """
    out: dict[str, object] = {}
    for key, text in url.emulator.items():
        kind = _OPTIONS.get(key)
        if kind is None:
            raise BadUrl(
                url.text, f"unknown option {key!r} for firmware=tekkotsu; known: {sorted(_OPTIONS)}"
            )
        try:
            out[key] = kind(text)
        except ValueError:
            raise BadUrl(url.text, f"{key}={text!r} is not a {kind.__name__}") from None
    return out


class TekkotsuEmulatorBackend(TekkotsuBackend):
    """Starts a TekkotsuEmulator with the URL's options on free loopback ports; stops it on
    close. Raises :class:`~aibo_driver.errors.BadUrl` for bad emulator options in the URL."""

    def __init__(self, url: RobotUrl) -> None:
        kwargs = emulator_kwargs(url)
        super().__init__(url)
        from emulator.tekkotsu import TekkotsuEmulator  # only its users load the emulator

        try:
            self.emulator = TekkotsuEmulator(
                lockstep=url.lockstep, free_ports=True, layout=url.layout, **kwargs
            )
        except ValueError as err:  # ConfigError: a bad seed, light or speed
            raise BadUrl(url.text, str(err)) from None
        self.emulator.start()
        self.rate = 1.0 if url.lockstep else float(kwargs.get("speed", 1.0))
        log.info("embedded Tekkotsu emulator on 127.0.0.1: %s", self.emulator.ports)

    @property
    def address(self) -> tuple[str, dict[str, int]]:
        ports = self.emulator.ports  # re-read: a restarted emulator may move
        return "127.0.0.1", {name: ports[name] for name in SERVERS}

    def close(self) -> None:
        self.emulator.stop()
