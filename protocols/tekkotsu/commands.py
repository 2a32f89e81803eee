"""The command servers: walk (10050) and head (10052) 5-byte commands, e-stop (10053) lines.

Facts: ``aibo-remote-interfaces.md`` sections 2.5 and 2.8b.

* Walk and head take ``uint8 code`` + ``float32 LE value`` (5 bytes; the robot reassembles
  them from any split). Walk: ``'f'`` forward (-1 back .. +1 forward), ``'s'`` strafe (-1 right ..
  +1 left), ``'r'`` rotate (-1 clockwise .. +1 left), each times the walk's maximum speed;
  ``'0'..'9'`` are option buttons (``'5'..'9'`` play sounds). With no command for 3 s the walk
  stops. Head: ``'t'`` tilt, ``'p'`` pan, ``'r'`` nod (on the ERS-7), -1..1, the target being
  ``|v|`` times the joint's range end on the value's side.
* E-stop, PC -> robot: ``start\\n`` (motors on, e-stop off), ``stop\\n`` (e-stop on),
  ``refresh\\n``; robot -> PC: ``on\\n`` / ``off\\n`` (the e-stop's state), on ``refresh`` and
  whenever it changes.

Values are carried as sent: the decoders do not clamp to -1..1 (the servers decide what to do
with them); a value must only be a float32 that re-encodes to the same bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import ClassVar, Literal

from protocols.errors import WrongType
from protocols.tekkotsu.framing import LineCursor, LineDecoder, PacketDecoder
from protocols.tekkotsu.loadsave import EncodeError, Malformed, Reader, f32

__all__ = [
    "COMMAND_SIZE",
    "ESTOP_REQUESTS",
    "HEAD_CODES",
    "HEAD_NOD",
    "HEAD_PAN",
    "HEAD_TILT",
    "WALK_CODES",
    "WALK_FORWARD",
    "WALK_MAX_FORWARD",
    "WALK_MAX_STRAFE",
    "WALK_MAX_TURN",
    "WALK_OPTION_SOUNDS",
    "WALK_ROTATE",
    "WALK_STRAFE",
    "WALK_WATCHDOG",
    "EStopDecoder",
    "EStopRequest",
    "EStopRequestDecoder",
    "EStopState",
    "HeadCommand",
    "HeadDecoder",
    "WalkCommand",
    "WalkDecoder",
    "encode_command",
    "encode_estop",
]

COMMAND_SIZE = 5
WALK_FORWARD, WALK_STRAFE, WALK_ROTATE = "f", "s", "r"
WALK_CODES = (WALK_FORWARD, WALK_STRAFE, WALK_ROTATE, *"0123456789")
#: Option buttons '5'..'9' play these sounds.
WALK_OPTION_SOUNDS = {"5": "howl", "6": "yap", "7": "whimper", "8": "growl", "9": "barkmed"}
#: The walk's maxima when it is not CMPack's (then ``max_vel``): m/s, m/s, rad/s.
WALK_MAX_FORWARD = 0.180
WALK_MAX_STRAFE = 0.140
WALK_MAX_TURN = 1.8
#: Seconds without a command after which the walk stops; a client sends a heartbeat well
#: inside it (every ~0.5 s; the Java client every 1 s).
WALK_WATCHDOG = 3.0
HEAD_TILT, HEAD_PAN, HEAD_NOD = "t", "p", "r"
HEAD_CODES = (HEAD_TILT, HEAD_PAN, HEAD_NOD)
_COMMAND = struct.Struct("<Bf")


@dataclass(frozen=True, slots=True)
class _Command:
    code: str
    value: float = 0.0
    CODES: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        if self.code not in self.CODES:
            raise EncodeError(
                f"{type(self).__name__} code must be one of {self.CODES}, got {self.code!r}"
            )
        object.__setattr__(self, "value", f32(self.value, "value"))


@dataclass(frozen=True, slots=True)
class WalkCommand(_Command):
    """A walk command: ``code`` one of WALK_CODES, ``value`` -1..1 (rounded to float32).

    Raises WrongType / :class:`EncodeError` for an unknown code or a value float32 cannot hold.
    """

    CODES: ClassVar[tuple[str, ...]] = WALK_CODES


@dataclass(frozen=True, slots=True)
class HeadCommand(_Command):
    """A head command: ``code`` one of HEAD_CODES, ``value`` -1..1 (rounded to float32).

    Raises WrongType / :class:`EncodeError` for an unknown code or a value float32 cannot hold.
    """

    CODES: ClassVar[tuple[str, ...]] = HEAD_CODES


def encode_command(command: WalkCommand | HeadCommand) -> bytes:
    """The 5 bytes of a walk or head command (Pyro: ``struct.pack('<bf', ord('f'), 0.5)``).

    Raises :class:`~protocols.errors.WrongType` for anything else.
    """
    if not isinstance(command, WalkCommand | HeadCommand):
        raise WrongType(f"not a walk or head command: {type(command).__name__}")
    return _COMMAND.pack(ord(command.code), command.value)


class _CommandDecoder(PacketDecoder):
    _TYPE: type[_Command]

    def __init__(self) -> None:
        super().__init__(max_message=COMMAND_SIZE, smallest=COMMAND_SIZE)

    def _parse(self, reader: Reader) -> _Command:
        at = reader.pos
        raw = reader.raw(COMMAND_SIZE)
        number, value = _COMMAND.unpack(raw)
        code = chr(number)
        if code not in self._TYPE.CODES:
            raise Malformed(f"unknown command code {code!r}", at, at + COMMAND_SIZE)
        if value != value and _COMMAND.pack(number, value) != raw:
            raise Malformed("a signalling NaN value", at + 1, at + COMMAND_SIZE)
        return self._TYPE(code, value)


class WalkDecoder(_CommandDecoder):
    """Incremental decoder of the walk server's input: yields :class:`WalkCommand`. A command
    with an unknown code is a ProtocolError and skipped (5 bytes)."""

    _TYPE = WalkCommand


class HeadDecoder(_CommandDecoder):
    """Incremental decoder of the head server's input: yields :class:`HeadCommand`. A command
    with an unknown code is a ProtocolError and skipped (5 bytes)."""

    _TYPE = HeadCommand


# -- e-stop ------------------------------------------------------------------------------------

ESTOP_REQUESTS = ("start", "stop", "refresh")
_ESTOP_MAX_LINE = 64


@dataclass(frozen=True, slots=True)
class EStopRequest:
    """A line to the e-stop server: ``"start"`` (e-stop off), ``"stop"`` (on) or ``"refresh"``.

    Raises :class:`EncodeError` for another request.
    """

    request: Literal["start", "stop", "refresh"]

    def __post_init__(self) -> None:
        if self.request not in ESTOP_REQUESTS:
            raise EncodeError(f"e-stop request must be one of {ESTOP_REQUESTS}: {self.request!r}")


@dataclass(frozen=True, slots=True)
class EStopState:
    """The e-stop server's report: ``stopped`` is True for ``on`` (motors held)."""

    stopped: bool

    def __post_init__(self) -> None:
        if not isinstance(self.stopped, bool):
            raise WrongType(f"stopped must be a bool, got {type(self.stopped).__name__}")


def encode_estop(message: EStopRequest | EStopState) -> bytes:
    """The line of an e-stop request or state. Raises :class:`~protocols.errors.WrongType`."""
    if isinstance(message, EStopRequest):
        return message.request.encode("ascii") + b"\n"
    if isinstance(message, EStopState):
        return b"on\n" if message.stopped else b"off\n"
    raise WrongType(f"not an e-stop message: {type(message).__name__}")


_STATES = {b"on": EStopState(True), b"off": EStopState(False)}
_REQUESTS = {r.encode("ascii"): EStopRequest(r) for r in ESTOP_REQUESTS}  # type: ignore[arg-type]


class EStopDecoder(LineDecoder):
    """Incremental decoder of what the e-stop server sends (a client's side): yields
    :class:`EStopState`; any other line is a ProtocolError and skipped."""

    _TABLE: dict[bytes, object] = _STATES

    def __init__(self) -> None:
        super().__init__(max_line=_ESTOP_MAX_LINE, max_message=_ESTOP_MAX_LINE + 1)

    def _parse(self, cursor: LineCursor):
        at = cursor.pos
        line = cursor.line()
        found = self._TABLE.get(line)
        if found is None:
            raise cursor.bad(f"unknown e-stop line {line[:32]!r}", at)
        return found


class EStopRequestDecoder(EStopDecoder):
    """Incremental decoder of what a client sends the e-stop server (the robot's side): yields
    :class:`EStopRequest`; any other line is a ProtocolError and skipped."""

    _TABLE = _REQUESTS
