"""Tekkotsu's LoadSave encoding: the primitives every Tekkotsu stream is made of.

Facts (``aibo-remote-interfaces.md`` section 2.2): little-endian; ``unsigned int`` and IEEE-754
``float`` are 4 bytes each; a string is ``uint32 len`` + ``len`` bytes + one NUL (so a string
costs ``len + 5`` bytes). Text is read and written as Latin-1, so every byte string round-trips.

Decoding goes through :class:`Reader`, which the incremental decoders in
:mod:`protocols.tekkotsu.framing` drive: running out of bytes raises :class:`NeedMore` (wait
for more), bytes that break the format raise :class:`Malformed`. Both are internal signals that
never leave a decoder; callers see :class:`~protocols.errors.ProtocolError`. Floats are read as
float32 and refused when they would not survive being written again (a signalling NaN comes back
quiet), so every accepted packet re-encodes to the same bytes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable

from protocols.errors import BadArgument, WrongType

__all__ = [
    "STRINGPAD",
    "EncodeError",
    "Malformed",
    "NeedMore",
    "Reader",
    "check_uint",
    "f32",
    "f32_tuple",
    "float32s",
    "int32",
    "lsstring",
    "text_bytes",
    "uint8",
    "uint16",
    "uint32",
]

#: Bytes a string costs beyond its characters: the uint32 length and the NUL (LoadSave.h).
STRINGPAD = 5

_U8, _U16, _U32, _I32, _F32 = (struct.Struct(f) for f in ("<B", "<H", "<I", "<i", "<f"))
UINT32_MAX = 0xFFFF_FFFF
_FLOAT32_MAX = 3.4028234663852886e38


class EncodeError(BadArgument):
    """A value that Tekkotsu's encoding cannot carry (out of range, not Latin-1, a NUL inside a
    NUL-terminated name...); a :class:`~protocols.errors.BadArgument`, so also a ``ValueError``."""


class NeedMore(Exception):
    """Internal: the message is not complete; `need` is the bytes it needs from its start."""

    def __init__(self, need: int) -> None:
        super().__init__(need)
        self.need = need


class Malformed(Exception):
    """Internal: bytes that break the format. `index` is the buffer index of the bad byte;
    `resume` the buffer index where the next message starts when the bad one could still be
    framed (its length was known), None when it could not."""

    def __init__(self, reason: str, index: int, resume: int | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.index = index
        self.resume = resume


class Reader:
    """Reads LoadSave fields from ``buf[pos:end]``; a message may not reach past ``limit``."""

    __slots__ = ("buf", "end", "limit", "max_message", "pos", "start")

    def __init__(self, buf: bytes | bytearray, pos: int, end: int, max_message: int) -> None:
        self.buf = buf
        self.start = self.pos = pos
        self.end = end
        self.max_message = max_message
        self.limit = pos + max_message

    def need(self, n: int) -> None:
        """Make sure ``n`` more bytes are there: Malformed past the cap, else NeedMore."""
        stop = self.pos + n
        if stop > self.limit:
            raise Malformed(f"message longer than max_message={self.max_message} bytes", self.start)
        if stop > self.end:
            raise NeedMore(stop - self.start)

    def u8(self) -> int:
        self.need(1)
        self.pos += 1
        return self.buf[self.pos - 1]

    def u16(self) -> int:
        self.need(2)
        (value,) = _U16.unpack_from(self.buf, self.pos)
        self.pos += 2
        return value

    def u32(self) -> int:
        self.need(4)
        (value,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return value

    def i32(self) -> int:
        self.need(4)
        (value,) = _I32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return value

    def count(self, what: str, signed: bool = False) -> int:
        """An element count; its elements must fit in the cap (checked by the caller's need())."""
        at = self.pos
        value = self.i32() if signed else self.u32()
        if value < 0:
            raise Malformed(f"negative {what} count {value}", at)
        return value

    def floats(self, n: int) -> tuple[float, ...]:
        self.need(4 * n)
        at = self.pos
        values = struct.unpack_from(f"<{n}f", self.buf, at)
        self.pos += 4 * n
        if any(v != v for v in values):  # NaN: only a quiet one survives a round trip
            raw = bytes(self.buf[at : self.pos])
            if struct.pack(f"<{n}f", *values) != raw:
                raise Malformed("a signalling NaN (it would not re-encode to the same bytes)", at)
        return values

    def raw(self, n: int) -> bytes:
        self.need(n)
        self.pos += n
        return bytes(self.buf[self.pos - n : self.pos])

    def lsstring(self, max_len: int | None = None) -> str:
        """``uint32 len`` + ``len`` bytes + NUL, as Latin-1 text."""
        at = self.pos
        length = self.u32()
        if max_len is not None and length > max_len:
            raise Malformed(f"string of {length} bytes, longer than the {max_len} expected", at)
        self.need(length + 1)
        end = self.pos + length
        if self.buf[end] != 0:
            raise Malformed("string not followed by its NUL", end)
        text = bytes(self.buf[self.pos : end]).decode("latin-1")
        self.pos = end + 1
        return text

    def cstring(self, max_len: int) -> bytes:
        """Bytes up to a NUL (not included), at most ``max_len`` of them before it."""
        stop = min(self.end, self.pos + max_len + 1)
        nul = self.buf.find(b"\0", self.pos, stop)
        if nul < 0:
            if stop - self.pos > max_len:
                raise Malformed(f"no NUL within {max_len + 1} bytes", self.pos)
            self.need(stop - self.pos + 1)
        value = bytes(self.buf[self.pos : nul])
        self.pos = nul + 1
        return value


# -- encoding ------------------------------------------------------------------------------------


def check_uint(value: int, what: str, bits: int = 32) -> int:
    """``value`` if it is an int in 0..2**bits-1; else WrongType / EncodeError."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise WrongType(f"{what} must be an int, got {type(value).__name__}")
    if not 0 <= value < 1 << bits:
        raise EncodeError(f"{what} must be in 0..{(1 << bits) - 1}, got {value}")
    return value


def uint8(value: int, what: str = "uint8") -> bytes:
    return _U8.pack(check_uint(value, what, 8))


def uint16(value: int, what: str = "uint16") -> bytes:
    return _U16.pack(check_uint(value, what, 16))


def uint32(value: int, what: str = "uint32") -> bytes:
    return _U32.pack(check_uint(value, what))


def int32(value: int, what: str = "int32") -> bytes:
    if isinstance(value, bool) or not isinstance(value, int):
        raise WrongType(f"{what} must be an int, got {type(value).__name__}")
    if not -(1 << 31) <= value < 1 << 31:
        raise EncodeError(f"{what} must be in -2**31..2**31-1, got {value}")
    return _I32.pack(value)


def text_bytes(text: str, what: str) -> bytes:
    """``text`` as Latin-1 bytes; WrongType / EncodeError when it is not a Latin-1 str."""
    if not isinstance(text, str):
        raise WrongType(f"{what} must be a str, got {type(text).__name__}")
    try:
        return text.encode("latin-1")
    except UnicodeEncodeError:
        raise EncodeError(f"{what} has a character above U+00FF: {text[:40]!r}") from None


def lsstring(text: str, what: str = "string") -> bytes:
    """``uint32 len`` + the Latin-1 bytes + NUL (``LoadSave::encode(const char*)``)."""
    raw = text_bytes(text, what)
    return _U32.pack(len(raw)) + raw + b"\0"


def f32(value: float, what: str = "float") -> float:
    """``value`` rounded to the nearest float32, as the wire will carry it.

    Raises WrongType for a non-number and EncodeError for a finite value beyond float32's range.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WrongType(f"{what} must be a number, got {type(value).__name__}")
    if math.isfinite(value) and abs(value) > _FLOAT32_MAX:
        raise EncodeError(f"{what} {value!r} is beyond the float32 range")
    try:
        return _F32.unpack(_F32.pack(value))[0]
    except OverflowError:  # rounds up past FLT_MAX
        raise EncodeError(f"{what} {value!r} is beyond the float32 range") from None


def f32_tuple(values: Iterable[float], what: str) -> tuple[float, ...]:
    """Every value rounded to float32 (see :func:`f32`), as a tuple."""
    if isinstance(values, str | bytes | bytearray) or not isinstance(values, Iterable):
        raise WrongType(f"{what} must be a sequence of numbers, got {type(values).__name__}")
    items = tuple(values)
    try:
        return struct.unpack(f"<{len(items)}f", struct.pack(f"<{len(items)}f", *items))
    except (struct.error, OverflowError, TypeError):  # one bad item: name it
        return tuple(f32(v, f"{what}[{i}]") for i, v in enumerate(items))


def float32s(values: tuple[float, ...]) -> bytes:
    """Values already rounded to float32 (a message field), packed little-endian."""
    return struct.pack(f"<{len(values)}f", *values)
