"""The emulator's errors, in the project's one hierarchy (:mod:`protocols.errors`).

Bad arguments to the World's and the Link's calls are the generic
:class:`~protocols.errors.BadArgument` / :class:`~protocols.errors.UnknownName`; these subclasses
tell the emulator's own faults apart. The URBI kernel never raises them to a client: what a robot
would refuse is a :class:`~emulator.urbi.devices.DeviceError`, sent as a ``!!!`` line.
"""

from __future__ import annotations

from protocols.errors import BadArgument, PersistentError

__all__ = ["ConfigError", "EmulatorError"]


class EmulatorError(PersistentError):
    """Base of the errors only the emulator raises."""


class ConfigError(EmulatorError, BadArgument):
    """A setting the emulator cannot run with (``Emulator(...)``'s seed, light, speed, port or link
    impairments, or a :class:`~emulator.world.config.RoomConfig` value); the message names the
    setting and what it accepts. Also a ``ValueError``, as before."""
