"""Whole Link messages: a typed body in an envelope, to one frame and back.

``pack`` picks the message type (and the stream of a DATA body) from the body's class, so a
caller cannot put a sensors body under a camera header. ``unpack`` is the one entry point for
received bytes: every malformation is a :class:`ProtocolError` (:class:`VersionMismatch` for
another major version).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

from protocols.link.control import (
    Bye,
    Control,
    Heartbeat,
    Hello,
    Refused,
    Reply,
    Request,
    Status,
    Welcome,
    decode_control,
    encode_control,
)
from protocols.link.envelope import Envelope, MessageType, Stream, decode, encode
from protocols.link.streams import DataBody, decode_data, encode_data, stream_of

__all__ = ["CONTROL_TYPES", "Body", "Message", "pack", "unpack"]

Body = Control | DataBody
CONTROL_TYPES: dict[MessageType, type[Control]] = {
    MessageType.HELLO: Hello,
    MessageType.WELCOME: Welcome,
    MessageType.REFUSED: Refused,
    MessageType.REQUEST: Request,
    MessageType.REPLY: Reply,
    MessageType.HEARTBEAT: Heartbeat,
    MessageType.STATUS: Status,
    MessageType.BYE: Bye,
}
_TYPE_OF = {cls: kind for kind, cls in CONTROL_TYPES.items()}


class Message(NamedTuple):
    """A decoded message: its envelope and its typed body."""

    envelope: Envelope
    body: Body


def pack(
    body: Body,
    *,
    seq: int = 0,
    ref: int = 0,
    robot_time: float = math.nan,
    send_time: int = 0,
) -> bytes:
    """One frame carrying ``body`` (ValueError if a field is out of range)."""
    kind = _TYPE_OF.get(type(body))
    if kind is not None:
        envelope = Envelope(kind, Stream.NONE, seq, ref, robot_time, send_time)
        return encode(envelope, encode_control(body))  # type: ignore[arg-type]
    envelope = Envelope(MessageType.DATA, stream_of(body), seq, ref, robot_time, send_time)
    return encode(envelope, encode_data(body))  # type: ignore[arg-type]


def unpack(frame: bytes | bytearray | memoryview) -> Message:
    """Decode one frame into its envelope and typed body. Bodies are shared between equal
    frames (see ``_control``): treat them, and their dicts, as read-only."""
    envelope, body = decode(frame)
    if envelope.type == MessageType.DATA:
        return Message(envelope, decode_data(envelope.stream, body))
    kind = CONTROL_TYPES[envelope.type]
    if len(body) <= _CACHED_BODY:
        return Message(envelope, _control(kind, bytes(body)))
    return Message(envelope, decode_control(kind, body))


_CACHED_BODY = 256  # bytes


@functools.lru_cache(maxsize=512)
def _control(kind: type[Control], body: bytes) -> Control:
    """Small control bodies repeat (heartbeats, their status answers, pings, empty replies):
    decoding each distinct one once keeps JSON off the round trip. Errors are not cached."""
    return decode_control(kind, body)
