"""The driver's errors, in the project's one hierarchy (:mod:`protocols.errors`).

Every error the driver raises is an :class:`AiboError`. The two branches tell a caller what to do:

* :class:`RetryableError`: the same call may succeed later without changing anything (the link
  dropped and is being restored, a reply timed out, the command stream is over its rate limit).
* :class:`PersistentError`: retrying will not help until someone changes something (a bad URL, a
  feature the robot does not have, a latched e-stop, a robot that speaks another protocol).

Each message says what to check, because "connection refused" alone sends users hunting.
"""

from __future__ import annotations

from protocols.errors import (
    AiboError,
    BadArgument,
    PersistentError,
    ProtocolError,
    RetryableError,
    UnknownName,
    WrongState,
    WrongType,
)
from protocols.extras import MissingExtra

__all__ = [
    "AiboError",
    "BadArgument",
    "BadRecording",
    "BadUrl",
    "CommandRejected",
    "CorruptFrame",
    "EStopActive",
    "InvalidCommand",
    "LeaseHeld",
    "LinkLost",
    "LinkRefused",
    "LinkServerLost",
    "LinkStale",
    "LinkVersionError",
    "MissingExtra",
    "PersistentError",
    "ProtocolError",
    "ProtocolVersionError",
    "RetryableError",
    "RobotBusy",
    "Timeout",
    "UnknownName",
    "Unsupported",
    "WrongState",
    "WrongType",
]


class LinkLost(RetryableError):
    """The TCP link to the robot is down or cannot be made (once connected, the driver
    reconnects by itself with backoff)."""

    def __init__(self, url: str, detail: str = "", reconnecting: bool = True) -> None:
        why = f" ({detail})" if detail else ""
        then = "; the driver is reconnecting" if reconnecting else ""
        stick = "Tekkotsu" if url.startswith("tekkotsu:") or "firmware=tekkotsu" in url else "URBI"
        super().__init__(
            f"link to {url} lost{why}{then}. Check that the robot is powered, booted from the "
            f"{stick} memory stick and on the same Wi-Fi network, and the address and port "
            "(for emulator:// check the emulator log)."
        )
        self.url = url


class LinkStale(LinkLost):
    """The TCP link is up but nothing has arrived from the robot for longer than the stale
    bound, although a real-time robot streams every 32 ms: commands would not reach it now.
    A stale link either comes back by itself or is declared lost (and reconnected) once the
    keep-alive ping times out; catching :class:`LinkLost` catches both."""

    def __init__(self, url: str, silence: float, bound: float) -> None:
        RetryableError.__init__(
            self,
            f"link to {url} stale: nothing received for {silence:.2f} s (bound {bound:.2f} s), "
            "so commands would not reach the robot; the driver waits for the stream to come "
            "back, else reconnects. Check the Wi-Fi signal and that the robot (for emulator:// "
            "the emulator process) is running and not frozen; on a slow link raise the URL's "
            "stale= bound.",
        )
        self.url = url
        self.silence = silence
        self.bound = bound


class Timeout(RetryableError):
    """The robot did not answer a request in time."""

    def __init__(self, what: str, seconds: float, url: str) -> None:
        super().__init__(
            f"no reply to {what} from {url} within {seconds:.2f} s; check the link quality "
            "(802.11b is slow) and that no other client is flooding the robot."
        )
        self.what = what
        self.seconds = seconds


class RobotBusy(RetryableError):
    """The command stream is over its rate limit; send fewer commands per second."""

    def __init__(self, kind: str, rate_hz: float) -> None:
        super().__init__(
            f"{kind} commands exceed the limit of {rate_hz:g}/s; the ERS-7 runs one motion "
            "cycle every 32 ms, so send at most one command per cycle (retry a little later)."
        )
        self.kind = kind
        self.rate_hz = rate_hz


class CorruptFrame(RetryableError):
    """A camera frame's bytes do not decode; the next frame usually will."""


class BadUrl(PersistentError):
    """The robot URL cannot be understood."""

    def __init__(self, url: str, detail: str) -> None:
        super().__init__(
            f"bad robot URL {url!r}: {detail}. Use urbi://HOST[:PORT] (default port 54000), "
            "tekkotsu://HOST[:PORT] (Tekkotsu; the ControllerGUI port, default 10020), "
            "emulator://[?seed=N&light=bright|dim&speed=X&lockstep=0|1&firmware=urbi|tekkotsu], "
            "link://HOST[:PORT] (a robot shared by `aibo serve`, default port 5555) or "
            "replay://FILE.mcap[?speed=1|max|X]."
        )
        self.url = url


class BadRecording(PersistentError):
    """A recording that cannot be read: not MCAP, corrupt, or a message that breaks its schema
    (``aibo record`` files, ``replay://``)."""


class Unsupported(PersistentError):
    """The robot (or this backend) does not have the requested feature."""


class InvalidCommand(BadArgument):
    """A command argument is wrong (unknown device name, NaN target, bad array shape)."""


class EStopActive(PersistentError):
    """A motion command was refused because the e-stop is latched."""

    def __init__(self, command: str) -> None:
        super().__init__(
            f"{command} refused: the e-stop is latched. Make the robot safe, then call "
            "robot.release_estop() and robot.motors_on()."
        )
        self.command = command


class ProtocolVersionError(PersistentError):
    """The peer does not speak URBI 1.x the way the ERS-7 memory stick does."""

    def __init__(self, url: str, detail: str) -> None:
        super().__init__(
            f"{url} does not look like an URBI 1.x server for the Aibo ({detail}); check the "
            "port (URBI listens on 54000) and that the robot booted the URBI memory stick."
        )
        self.url = url


class CommandRejected(PersistentError):
    """The robot answered a request with an URBI error (`!!! ...`)."""

    def __init__(self, command: str, text: str) -> None:
        super().__init__(
            f"the robot rejected {command!r}: {text}. Check the device name and the URBI "
            "syntax accepted by the kernel on the memory stick."
        )
        self.command = command
        self.text = text


# -- the Aibo Link (link://): a robot shared by `aibo serve` ------------------------------------


class LinkServerLost(LinkLost):
    """The Aibo Link server cannot be reached or has stopped answering heartbeats."""

    def __init__(self, url: str, detail: str = "", reconnecting: bool = True) -> None:
        why = f" ({detail})" if detail else ""
        then = "; the client is reconnecting" if reconnecting else ""
        RetryableError.__init__(
            self,
            f"Aibo Link server {url} unreachable{why}{then}. Check that `aibo serve` runs "
            "there, the host and port (default 5555), and for a server on a LAN address that "
            "the URL names the client keys (link://HOST:PORT?keys=DIR).",
        )
        self.url = url


class LinkVersionError(ProtocolVersionError):
    """The Aibo Link peer speaks another major version of the protocol."""

    def __init__(self, url: str, detail: str) -> None:
        PersistentError.__init__(
            self,
            f"{url}: {detail}. Both ends of an Aibo Link must have the same major protocol "
            "version: upgrade the older of the server (`aibo serve`) and this client.",
        )
        self.url = url


class LinkRefused(PersistentError):
    """The Aibo Link server refused this client (its CURVE key is not allowed, or the hello
    was not understood)."""

    def __init__(self, url: str, detail: str) -> None:
        super().__init__(f"the Aibo Link server {url} refused this client: {detail}")
        self.url = url
        self.detail = detail


class LeaseHeld(PersistentError):
    """A command was refused because another client holds the command lease."""

    def __init__(self, command: str, holder: str) -> None:
        super().__init__(
            f"{command} refused: {holder or 'another client'} holds the command lease of this "
            "robot. This client can still observe; call robot.take_lease() to take over "
            "explicitly (the other client's walk stops)."
        )
        self.command = command
        self.holder = holder
