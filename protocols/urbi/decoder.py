"""Incremental, sans-I/O decoder of URBI 1.x server output (see protocols/URBI.md).

Feed it bytes as they arrive, split anywhere; take messages out with `next_message()`.
Every decision depends only on the bytes, never on how they were split, so a stream always
yields the same messages and errors.

Framing: a message is `[<ms>:<tag>] <payload>\\n` (or `[<ms>] ...`), except that a payload
`BIN <size> <params>` is followed by exactly `size` raw bytes and no newline.

Errors: `next_message()` raises `ProtocolError` and has already resynchronised:
  * a bad line prefix, a line longer than `max_line`, a bad or too large BIN header, or bytes
    that do not start with `[` where a message should start: the decoder skips to the next
    resync point, i.e. the next `[` + 8..20 digits + optional `:tag` + `] ` anywhere after the
    first bad byte (what every URBI kernel prints as a prefix);
  * a good prefix with a malformed string or list payload: it skips that one line.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator

from protocols.errors import BadArgument, ProtocolError
from protocols.urbi.messages import (
    IMAGE_FORMATS,
    SAMPLE_SIGNED,
    SAMPLE_UNSIGNED,
    SOUND_FORMATS,
    BinaryMessage,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UnknownMessage,
)

# `[` ms `:` tag `]` then the separating space(s). Later Urbi allows `.` in tags; liburbi 1.x
# caps tags at 64 characters.
PREFIX_RE = re.compile(rb"\[(\d{1,20})(?::([A-Za-z0-9_.]{1,64}))?\] *")
# A place to resume after garbage: a prefix as a kernel prints it (zero-padded to >= 8 digits,
# `] ` with its space). A false match inside random binary data is ~1e-14 per byte.
RESYNC_RE = re.compile(rb"\[\d{8,20}(?::[A-Za-z0-9_.]{1,64})?\] ")
RESYNC_MAX = 1 + 20 + 1 + 64 + 2  # bytes in the longest RESYNC_RE match
NUMBER_RE = re.compile(rb"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|(?i:nan|inf(?:inity)?))")
_STRING_BODY_RE = re.compile(rb'(?:[^"\\]|\\.)*', re.S)
_ESCAPE_RE = re.compile(rb"\\(.)", re.S)
_UNESCAPE = {b"n": b"\n", b"\\": b"\\", b'"': b'"'}  # what liburbi 1.x unescapes
_LIST_TOKEN_RE = re.compile(rb' *(?:([\[\],])|"((?:[^"\\]|\\.)*)"|([^,\[\]" ]+)) *', re.S)
# A flat list of numbers (a sensor loop's reply), in exactly the syntax `_parse_list` accepts:
# its elements go straight to float(), which ignores the spaces around them. Group 1 is the
# inside of the brackets, None for an empty list.
_NUMBER_LIST_RE = re.compile(
    rb"\[ *(?:((?:%(n)s) *(?:, *(?:%(n)s) *)*))?\] *" % {b"n": NUMBER_RE.pattern}
)
# Numbers as a kernel prints them (`%f`: -12.345678), no spaces: every match is one of
# _NUMBER_LIST_RE with the same inside, so it parses to the same tuple.
_PLAIN_LIST_RE = re.compile(rb"\[(-?\d+\.\d+(?:,-?\d+\.\d+)*)\]")
_SIZE_DIGITS_MAX = 18  # a longer size is refused outright, so int() never sees a huge string
_UINT_DIGITS_MAX = 9  # width, height, rate...: larger is not an image/sound header
_TAG_CACHE_MAX = 512
_NL = 0x0A
_LBRACKET = 0x5B
_Typed = tuple[type[Message], tuple] | None  # see _typed_params


class PayloadError(ProtocolError):
    """A malformed payload; `index` is relative to the payload start (the decoder reraises it as a
    plain :class:`ProtocolError` at the stream offset, so its ``offset`` is None)."""

    def __init__(self, reason: str, index: int) -> None:
        super().__init__(reason)
        self.index = index

    def __reduce__(self):
        return (type(self), (self.reason, self.index))


def is_bin_header(payload: bytes) -> bool:
    """True when a payload is a BIN header (`BIN` alone or followed by a space)."""
    return payload[:3] == b"BIN" and (len(payload) == 3 or payload[3] == 0x20)


def parse_payload(payload: bytes, time_ms: int, tag: str | None) -> Message:
    """Turn one line payload (not a BIN header) into a message; raise PayloadError.

    The first bytes decide the kind; a payload of a decided kind that does not parse is an
    error, a payload of no kind at all is an UnknownMessage.
    """
    # A number starts with none of `"`, `[`, `*`, `!`: those kinds are told apart first.
    first = payload[:1]
    if first == b'"':
        return StringMessage(time_ms, tag, _parse_string(payload))
    if first == b"[":
        return ListMessage(time_ms, tag, _parse_list(payload))
    if payload.startswith(b"***"):
        return SystemMessage(time_ms, tag, _after_marker(payload))
    if payload.startswith(b"!!!"):
        return ErrorMessage(time_ms, tag, _after_marker(payload))
    if NUMBER_RE.fullmatch(payload):
        return NumberMessage(time_ms, tag, float(payload))
    return UnknownMessage(time_ms, tag, payload.decode("latin-1"))


def _after_marker(payload: bytes) -> str:
    # `*** text` -> "text"; the banner rule `*****...` has no space after the marker.
    skip = 4 if payload[3:4] == b" " else 3
    return payload[skip:].decode("latin-1")


def _unescape(body: bytes) -> str:
    if b"\\" in body:
        body = _ESCAPE_RE.sub(lambda m: _UNESCAPE.get(m.group(1), m.group(0)), body)
    return body.decode("latin-1")


def _parse_string(payload: bytes) -> str:
    """Parse a payload that is one quoted string."""
    end = _STRING_BODY_RE.match(payload, 1).end()
    if end >= len(payload) or payload[end] != 0x22:
        raise PayloadError("unterminated string", 0)
    if end != len(payload) - 1:
        raise PayloadError("unescaped '\"' inside a string", end)
    return _unescape(payload[1:end])


# States of the list parser: what may come next.
_OUTER, _VALUE, _VALUE_OR_CLOSE, _COMMA_OR_CLOSE = range(4)


def _parse_list(payload: bytes) -> tuple:
    """Parse `[a,b,"c",[d]]`: numbers -> float, strings -> str, lists -> tuple."""
    plain = _PLAIN_LIST_RE.fullmatch(payload)
    if plain is not None:  # how a kernel prints a sensor list: ~2.5x cheaper to recognise
        return tuple(map(float, plain.group(1).split(b",")))
    flat = _NUMBER_LIST_RE.fullmatch(payload)
    if flat is None:
        return _parse_list_tokens(payload)
    # The common case (a sensor loop's reply), ~7x faster than the token loop.
    inside = flat.group(1)
    return tuple(map(float, inside.split(b","))) if inside is not None else ()


def _parse_list_tokens(payload: bytes) -> tuple:
    """The general list parser: any nesting of numbers, strings and lists, token by token."""
    stack: list[list] = []
    state, pos, size = _OUTER, 0, len(payload)
    while pos < size:
        m = _LIST_TOKEN_RE.match(payload, pos)
        if m is None:
            raise PayloadError("malformed list element", pos)
        punct, string, word = m.groups()
        if punct == b"[" and state != _COMMA_OR_CLOSE:
            stack.append([])
            state = _VALUE_OR_CLOSE
        elif punct == b"]" and state in (_VALUE_OR_CLOSE, _COMMA_OR_CLOSE):
            done = tuple(stack.pop())
            if not stack:
                if m.end() != size:
                    raise PayloadError("bytes after the end of a list", m.end())
                return done
            stack[-1].append(done)
            state = _COMMA_OR_CLOSE
        elif punct == b"," and state == _COMMA_OR_CLOSE:
            state = _VALUE
        elif punct is None and state in (_VALUE, _VALUE_OR_CLOSE):
            if string is not None:
                stack[-1].append(_unescape(string))
            elif NUMBER_RE.fullmatch(word):
                stack[-1].append(float(word))
            else:
                raise PayloadError(f"list element {word[:32]!r} is not a number", m.start(3))
            state = _COMMA_OR_CLOSE
        else:
            raise PayloadError("unexpected list token", pos)
        pos = m.end()
    raise PayloadError("unterminated list", size)


def _uint(text: str) -> int | None:
    if text.isascii() and text.isdigit() and len(text) <= _UINT_DIGITS_MAX:
        return int(text)
    return None


def _wav_params(data: bytes) -> tuple[int, int, int] | None:
    """(channels, rate, bits) from a PCM RIFF/WAVE header, or None if there is none."""
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        return None
    pos = 12
    for _ in range(64):  # a real file has fmt in the first few chunks
        if pos + 8 > len(data):
            return None
        chunk_size = int.from_bytes(data[pos + 4 : pos + 8], "little")
        if data[pos : pos + 4] == b"fmt ":
            if chunk_size < 16 or pos + 24 > len(data):
                return None
            fmt_tag, channels, rate = struct.unpack_from("<HHI", data, pos + 8)
            (bits,) = struct.unpack_from("<H", data, pos + 22)
            return (channels, rate, bits) if fmt_tag in (1, 0xFFFE) else None
        pos += 8 + chunk_size + (chunk_size & 1)
    return None


def binary_message(time_ms: int, tag: str | None, params: tuple[str, ...], data: bytes) -> Message:
    """Type a BIN by its params: image, sound, or a generic BinaryMessage if neither fits."""
    typed = _typed_params(params)
    if typed is not None:
        kind, fields = typed
        return kind(time_ms, tag, *fields, data)
    return _untyped_message(time_ms, tag, params, data)


def _typed_params(params: tuple[str, ...]) -> tuple[type[Message], tuple] | None:
    """The message type and header fields when ``params`` alone make the BIN an image or a
    sound; None when they do not (a wav typed by its data, or a BinaryMessage)."""
    kind = params[0] if params else ""
    if kind in IMAGE_FORMATS and len(params) == 3:
        width, height = _uint(params[1]), _uint(params[2])
        if width is not None and height is not None:
            return ImageMessage, (kind, width, height)
    elif kind in SOUND_FORMATS and len(params) == 5:
        numbers = [_uint(p) for p in params[1:]]
        if None not in numbers:
            return SoundMessage, (kind, *numbers)
    return None


def _untyped_message(
    time_ms: int, tag: str | None, params: tuple[str, ...], data: bytes
) -> Message:
    """A BIN whose params do not type it (see :func:`_typed_params`): a wav header's own
    figures, else a BinaryMessage."""
    if params == ("wav",):
        found = _wav_params(data)
        if found is not None:
            channels, rate, bits = found
            sample_format = SAMPLE_UNSIGNED if bits == 8 else SAMPLE_SIGNED  # as in WAV itself
            return SoundMessage(time_ms, tag, "wav", channels, rate, bits, sample_format, data)
    return BinaryMessage(time_ms, tag, params, data)


class UrbiDecoder:
    """Incremental decoder of the bytes an URBI 1.x server sends.

    After `next_message()` returns None, `buffered` is at most max(max_line, max_binary).
    """

    def __init__(self, *, max_line: int = 65536, max_binary: int = 1_048_576) -> None:
        if not isinstance(max_line, int) or max_line < 128:
            raise BadArgument(f"max_line must be an int >= 128, got {max_line!r}")
        if not isinstance(max_binary, int) or max_binary < 0:
            raise BadArgument(f"max_binary must be an int >= 0, got {max_binary!r}")
        self.max_line = max_line
        self.max_binary = max_binary
        self._buf = bytearray()
        self._pos = 0  # index in _buf of the first unconsumed byte
        self._base = 0  # stream offset of _buf[0]
        self._scan = 0  # index in _buf up to which the current line is known to have no \n
        self._skipping = False  # looking for a resync point after an error
        self._bin: tuple[int, str | None, tuple[str, ...], int, _Typed] | None = None  # header
        self._tags: dict[bytes, str] = {}
        # A BIN header's words after the size -> (params, typed): a stream repeats a few.
        self._bin_params: dict[bytes, tuple[tuple[str, ...], _Typed]] = {}

    @property
    def buffered(self) -> int:
        """Bytes fed but not yet returned or discarded."""
        return len(self._buf) - self._pos

    def feed(self, data: bytes) -> None:
        """Append bytes received from the server (any split, any size)."""
        if data:
            if self._pos:
                self._compact()
            self._buf += data

    def messages(self) -> Iterator[Message]:
        """Yield every message that is complete; ProtocolError propagates (call again)."""
        next_message = self.next_message
        while (message := next_message()) is not None:
            yield message

    def next_message(self) -> Message | None:
        """Return the next complete message, or None when more bytes are needed.

        Raises ProtocolError for malformed input, after resynchronising.
        """
        buf = self._buf
        while True:
            pos = self._pos
            if self._bin is not None:
                time_ms, tag, params, size, typed = self._bin
                end = pos + size
                if len(buf) < end:
                    return self._wait()
                data = bytes(memoryview(buf)[pos:end])
                self._pos = end
                self._bin = None
                if typed is not None:
                    kind, fields = typed
                    return kind(time_ms, tag, *fields, data)
                return _untyped_message(time_ms, tag, params, data)
            if self._skipping:
                match = RESYNC_RE.search(buf, pos)
                if match is None:
                    # Keep only a tail that may hold the start of a resync point.
                    self._pos = max(pos, len(buf) - (RESYNC_MAX - 1))
                    return self._wait()
                pos = self._pos = match.start()
                self._skipping = False
            if pos >= len(buf):
                return self._wait()
            first = buf[pos]
            if first != _LBRACKET:
                if first == _NL:  # tolerate blank lines between messages
                    self._pos = pos + 1
                    continue
                self._fail_skip(pos)
                raise ProtocolError(
                    f"expected '[' at the start of a message, got {bytes([first])!r}",
                    self._base + pos,
                )
            limit = pos + self.max_line + 1
            newline = buf.find(b"\n", self._scan if self._scan > pos else pos, limit)
            if newline < 0:
                if len(buf) < limit:
                    self._scan = len(buf)
                    return self._wait()
                self._fail_skip(pos)
                raise ProtocolError(
                    f"line longer than max_line={self.max_line} bytes", self._base + pos
                )
            prefix = PREFIX_RE.match(buf, pos, newline)
            if prefix is None:
                self._fail_skip(pos)
                raise ProtocolError(
                    "malformed prefix, expected '[<ms>:<tag>] ' or '[<ms>] '", self._base + pos
                )
            raw_time, raw_tag = prefix.groups()
            if raw_tag is None:
                tag = None
            else:
                tag = self._tags.get(raw_tag)
                if tag is None:
                    tag = raw_tag.decode("ascii")
                    if len(self._tags) < _TAG_CACHE_MAX:
                        self._tags[raw_tag] = tag
            start = prefix.end()
            payload = bytes(buf[start:newline])
            self._pos = newline + 1
            if payload[:3] == b"BIN" and (len(payload) == 3 or payload[3] == 0x20):  # BIN header
                self._bin = self._bin_header(payload, int(raw_time), tag, self._base + start)
                continue
            try:
                return parse_payload(payload, int(raw_time), tag)
            except PayloadError as exc:
                raise ProtocolError(exc.reason, self._base + start + exc.index) from None

    def _bin_header(
        self, payload: bytes, time_ms: int, tag: str | None, offset: int
    ) -> tuple[int, str | None, tuple[str, ...], int, _Typed]:
        """Check a BIN header; on error skip to a resync point (the data cannot be framed)."""
        # `BIN <size> <words>` with one space after BIN: the words split as below would split
        # them, and a stream repeats a few headers' words, so they are typed once.
        size_word, _, rest = payload[4:].partition(b" ")
        if size_word.isdigit() and len(size_word) <= _SIZE_DIGITS_MAX:
            size = int(size_word)
            if size <= self.max_binary:
                known = self._bin_params.get(rest)
                if known is None:
                    params = tuple(word.decode("latin-1") for word in rest.split(b" ") if word)
                    known = (params, _typed_params(params))
                    if len(self._bin_params) < _TAG_CACHE_MAX:
                        self._bin_params[rest] = known
                return (time_ms, tag, known[0], size, known[1])
        words = [word for word in payload.split(b" ") if word]
        size_word = words[1] if len(words) > 1 else b""
        if not size_word.isdigit():
            self._skipping = True
            raise ProtocolError(f"BIN header without a valid size: {payload[:40]!r}", offset)
        if len(size_word) > _SIZE_DIGITS_MAX or int(size_word) > self.max_binary:
            self._skipping = True
            raise ProtocolError(
                f"BIN size {size_word[:24].decode()} exceeds max_binary={self.max_binary}", offset
            )
        params = tuple(word.decode("latin-1") for word in words[2:])
        return (time_ms, tag, params, int(size_word), _typed_params(params))

    def _fail_skip(self, pos: int) -> None:
        # The bad bytes start at pos; look for a resync point from the next byte on.
        self._pos = pos + 1
        self._skipping = True

    def _wait(self) -> None:  # returns None so callers can `return self._wait()`
        if self._pos:
            self._compact()
        return None

    def _compact(self) -> None:
        pos = self._pos
        del self._buf[:pos]  # O(1) in CPython: a bytearray advances its start
        self._base += pos
        self._scan -= pos
        self._pos = 0
