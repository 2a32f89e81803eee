"""Typed server messages of URBI 1.x (what the robot sends to a client).

Every message carries the prefix fields: `time_ms`, the server uptime in milliseconds, and
`tag`, the tag of the command that produced it (`"notag"` for untagged commands on URBI 1.0;
None for the tagless `[%08d] ` prefix of later Urbi).
"""

from __future__ import annotations

from dataclasses import dataclass

IMAGE_FORMATS = ("jpeg", "YCbCr", "rgb")
SOUND_FORMATS = ("raw", "wav")
SAMPLE_SIGNED = 1
SAMPLE_UNSIGNED = 2
# URBI_MAX_TAG_LENGTH, in both directions; liburbi 1.x reads tags with %64[...]
MAX_TAG_LENGTH = 64


@dataclass(frozen=True, slots=True)
class Message:
    """Base of every URBI server message."""

    time_ms: int
    tag: str | None


@dataclass(frozen=True, slots=True)
class NumberMessage(Message):
    """A number, e.g. `[00012345:pos] 15.103027`."""

    value: float


@dataclass(frozen=True, slots=True)
class StringMessage(Message):
    """A string value, unescaped (`\\n`, `\\\\` and `\\"` become newline, backslash, quote)."""

    value: str


@dataclass(frozen=True, slots=True)
class ListMessage(Message):
    """A list: floats, strs and nested tuples, e.g. `[1.000000,"a",[2.000000]]`."""

    items: tuple


@dataclass(frozen=True, slots=True)
class SystemMessage(Message):
    """A `*** ` line (echo, banner, pong, battery monitor); `text` follows the marker."""

    text: str


@dataclass(frozen=True, slots=True)
class ErrorMessage(Message):
    """A `!!! ` line, e.g. `!!! Unknown identifier: foo`; `text` follows the marker."""

    text: str


@dataclass(frozen=True, slots=True)
class ImageMessage(Message):
    """`BIN <n> <format> <width> <height>` with format "jpeg", "YCbCr" or "rgb"."""

    format: str
    width: int
    height: int
    data: bytes


@dataclass(frozen=True, slots=True)
class SoundMessage(Message):
    """`BIN <n> raw|wav <channels> <rate> <bits> <sample_format>` (1 signed, 2 unsigned)."""

    format: str
    channels: int
    rate: int
    bits: int
    sample_format: int
    data: bytes


@dataclass(frozen=True, slots=True)
class BinaryMessage(Message):
    """Any other `BIN <n> <params...>`; params are the header words after the size."""

    params: tuple[str, ...]
    data: bytes


@dataclass(frozen=True, slots=True)
class UnknownMessage(Message):
    """A well-framed line whose payload is of no known kind (e.g. `void`, `OBJ [...]`)."""

    text: str


MESSAGE_TYPES: tuple[type[Message], ...] = (
    NumberMessage,
    StringMessage,
    ListMessage,
    SystemMessage,
    ErrorMessage,
    ImageMessage,
    SoundMessage,
    BinaryMessage,
    UnknownMessage,
)
