"""The Aibo Link envelope: the fixed 44-byte header at the front of every Link message.

Every Link message is ONE ZeroMQ frame: header, then body. One frame per message means a
conflating socket (``ZMQ_CONFLATE``, which silently breaks multipart messages) can never split a
header from its body, and a ``SUB`` prefix selects a stream (the header's first 7 bytes are its
topic). The spec, with byte examples, is protocols/LINK.md.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum
from typing import NamedTuple

from protocols.errors import AiboError, BadArgument, ProtocolError, WrongType

__all__ = [
    "HEADER",
    "MAGIC",
    "MAJOR",
    "MAX_BODY",
    "MAX_FRAME",
    "MINOR",
    "Envelope",
    "Frame",
    "MessageType",
    "Stream",
    "VersionMismatch",
    "decode",
    "encode",
    "topic",
]

MAGIC = b"ALNK"
MAJOR = 1  # a peer with another major is refused; the magic and this byte never move
MINOR = 0  # additions a major-compatible peer may ignore
#: magic, major, type, stream, minor, seq, ref, robot_time, send_time, body length.
#: Ordered so that magic + major + type + stream is a SUB topic prefix for one stream.
HEADER = struct.Struct("<4sBBBBQQdqI")
MAX_BODY = 2 * 1024 * 1024  # 2 MiB: a 30 s speaker upload is under 1 MiB, a raw frame 100 KB
MAX_FRAME = HEADER.size + MAX_BODY  # the largest message frame (a socket's maxmsgsize)
_U64 = 2**64


class MessageType(IntEnum):
    """What a message is; each type travels on one socket in one direction (LINK.md §2)."""

    HELLO = 1  # client -> server: who I am, which version I speak
    WELCOME = 2  # server -> client: version, robot and body model, streams, clock
    REFUSED = 3  # server -> client: not served, and why (another major version, ...)
    REQUEST = 4  # client -> server: one command, correlated by its seq
    REPLY = 5  # server -> client: the result or the error of the request whose seq is `ref`
    HEARTBEAT = 6  # client -> server: I am alive
    STATUS = 7  # server -> client: the heartbeat back (robot time, e-stop, lease)
    DATA = 8  # server -> subscribers: one stream message
    BYE = 9  # client -> server: I am leaving (drops my lease at once)


class Stream(IntEnum):
    """Stream ids of DATA messages (0 for every other type)."""

    NONE = 0
    SENSORS = 1
    CAMERA = 2
    AUDIO = 3
    OBSERVATION = 4


_TYPES = {t.value: t for t in MessageType}  # faster than calling the enum on every frame
_STREAMS = {s.value: s for s in Stream}


class VersionMismatch(ProtocolError):
    """The frame is an Aibo Link frame of another major version (``peer_major``)."""

    def __init__(self, peer_major: int, offset: int | None = 4) -> None:
        self.peer_major = peer_major
        super().__init__(
            f"the peer speaks Aibo Link {peer_major}.x, this side speaks {MAJOR}.x", offset
        )

    def __reduce__(self):
        return (type(self), (self.peer_major, self.offset))


class Envelope(NamedTuple):  # a NamedTuple: built for every message, and 5x cheaper to make
    """The header fields. ``seq`` counts the sender's messages of one kind (per stream for DATA,
    per client for REQUEST); ``ref`` is the seq of the request a REPLY answers (else 0).
    ``robot_time`` is seconds of robot time (NaN: none); ``send_time`` the sender's wall clock
    in ns since the Unix epoch (for latency figures only, never for control)."""

    type: MessageType
    stream: Stream = Stream.NONE
    seq: int = 0
    ref: int = 0
    robot_time: float = math.nan
    send_time: int = 0
    minor: int = MINOR


class Frame(NamedTuple):
    """A decoded message: its envelope and its body (a zero-copy view into the frame)."""

    envelope: Envelope
    body: memoryview


def topic(stream: Stream) -> bytes:
    """The SUB subscription prefix that selects the DATA messages of ``stream``."""
    return MAGIC + bytes((MAJOR, MessageType.DATA, stream))


def packing_error(err: Exception, what: object) -> AiboError:
    """The hierarchy's error for ``err``, a built-in error that packing ``what`` raised: a field
    of the wrong type (:class:`~protocols.errors.WrongType`) or value (``BadArgument``). Errors
    of the hierarchy pass through."""
    if isinstance(err, AiboError):
        return err
    kind = WrongType if isinstance(err, TypeError | AttributeError) else BadArgument
    shown = repr(what)[:200]  # a camera image's repr holds all its bytes
    return kind(f"{type(what).__name__} has a field the layout cannot hold ({err}): {shown}")


def encode(envelope: Envelope, body: bytes | bytearray | memoryview = b"") -> bytes:
    """One Link frame: the header for ``envelope`` and ``body``.

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) if a field is out of range or
    the body is over :data:`MAX_BODY`, :class:`~protocols.errors.WrongType` (a ``TypeError``) if
    a field or the body is of the wrong type.
    """
    try:
        return _encode(envelope, body)
    except (TypeError, AttributeError, ValueError, OverflowError, struct.error) as err:
        raise packing_error(err, envelope) from None


def _encode(envelope: Envelope, body: bytes | bytearray | memoryview) -> bytes:
    e = envelope
    _check(e)
    if len(body) > MAX_BODY:
        raise BadArgument(f"body of {len(body)} bytes is over the {MAX_BODY}-byte cap")
    header = HEADER.pack(
        MAGIC,
        MAJOR,
        e.type,
        e.stream,
        e.minor,
        e.seq,
        e.ref,
        e.robot_time,
        e.send_time,
        len(body),
    )
    return header + bytes(body)


def _check(e: Envelope) -> None:
    if not isinstance(e.type, MessageType) or not isinstance(e.stream, Stream):
        raise BadArgument(f"type and stream must be MessageType and Stream: {e!r}")
    if (e.type == MessageType.DATA) != (e.stream != Stream.NONE):
        raise BadArgument(f"DATA messages, and only they, carry a stream: {e!r}")
    if not (0 <= e.seq < _U64 and 0 <= e.ref < _U64 and 0 <= e.minor < 256):
        raise BadArgument(f"seq and ref must be u64, minor u8: {e!r}")
    if not (-(2**63) <= e.send_time < 2**63):
        raise BadArgument(f"send_time must fit an i64: {e!r}")
    if not (math.isnan(e.robot_time) or (math.isfinite(e.robot_time) and e.robot_time >= 0)):
        raise BadArgument(f"robot_time must be >= 0 s or NaN: {e!r}")


def decode(frame: bytes | bytearray | memoryview) -> Frame:
    """Decode one frame; :class:`ProtocolError` (``offset`` into the frame) if malformed,
    :class:`VersionMismatch` if the peer speaks another major version."""
    view = memoryview(frame)
    if view.ndim != 1 or view.itemsize != 1:
        view = view.cast("B")
    size = len(view)
    if size < 4 or view[:4] != MAGIC:
        raise ProtocolError(f"not an Aibo Link frame (starts {bytes(view[:8])!r})", 0)
    if size < 5:
        raise ProtocolError(f"truncated header: {size} of {HEADER.size} bytes", size)
    if view[4] != MAJOR:  # checked before the size: another major may have another header
        raise VersionMismatch(view[4])
    if size < HEADER.size:
        raise ProtocolError(f"truncated header: {size} of {HEADER.size} bytes", size)
    _, _, kind, stream, minor, seq, ref, robot_time, send_time, length = HEADER.unpack_from(view)
    kind_ = _TYPES.get(kind)
    if kind_ is None:
        raise ProtocolError(f"unknown message type {kind}", 5)
    stream_ = _STREAMS.get(stream)
    if stream_ is None:
        raise ProtocolError(f"unknown stream {stream}", 6)
    kind, stream = kind_, stream_
    if (kind == MessageType.DATA) != (stream != Stream.NONE):
        raise ProtocolError(f"{kind.name} message with stream {stream}", 6)
    if not (math.isnan(robot_time) or (math.isfinite(robot_time) and robot_time >= 0)):
        raise ProtocolError(f"robot time {robot_time!r} is not >= 0 s or NaN", 24)
    if length > MAX_BODY:
        raise ProtocolError(f"body length {length} is over the {MAX_BODY}-byte cap", 40)
    if length != size - HEADER.size:
        raise ProtocolError(
            f"body length field says {length} bytes, the frame carries {size - HEADER.size}", 40
        )
    envelope = Envelope(kind, stream, seq, ref, robot_time, send_time, minor)
    return Frame(envelope, view[HEADER.size :])
