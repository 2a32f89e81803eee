"""The two incremental decoders every Tekkotsu stream uses: binary packets and text lines.

Feed bytes split anywhere; take whole messages out with ``next_message()`` (None: more bytes are
needed) or ``messages()``. Every decision depends only on the bytes, never on how they were
split, so a stream always gives the same messages and the same errors.

Caps: a decoder never holds more than ``max_message`` bytes once ``next_message()`` has returned
None (``buffered`` says how many it holds). A message that declares itself longer (a count, a
length or a line past the cap) is a :class:`~protocols.errors.ProtocolError` as soon as the
declaration is read, not after its bytes arrived.

Errors: ``next_message()`` raises :class:`~protocols.errors.ProtocolError` (``offset`` is the
stream offset of the bad byte) and has already recovered:

* a binary message whose length was known is skipped whole;
* otherwise the decoder hunts, silently, for the next offset where a whole message parses
  (from the byte after the bad message's start; a subclass may jump to its marker);
* a text line that breaks the protocol is skipped (a multi-line message: the lines read so far);
  a line longer than ``max_line`` is skipped up to its newline.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

from protocols.errors import BadArgument, ProtocolError
from protocols.tekkotsu.loadsave import Malformed, NeedMore, Reader

__all__ = ["LineCursor", "LineDecoder", "PacketDecoder"]

M = TypeVar("M")


class _Buffered:
    """The byte buffer both decoders share: consumed bytes are dropped, offsets stay absolute."""

    def __init__(self, max_message: int, smallest: int) -> None:
        if isinstance(max_message, bool) or not isinstance(max_message, int):
            raise BadArgument(f"max_message must be an int, got {max_message!r}")
        if max_message < smallest:
            raise BadArgument(f"max_message must be >= {smallest}, got {max_message}")
        self.max_message = max_message
        self._buf = bytearray()
        self._pos = 0  # index in _buf of the first unconsumed byte
        self._base = 0  # stream offset of _buf[0]

    @property
    def buffered(self) -> int:
        """Bytes fed but not yet returned as a message or discarded."""
        return len(self._buf) - self._pos

    def feed(self, data: bytes | bytearray | memoryview) -> None:
        """Append received bytes (any split, any size)."""
        if data:
            if self._pos:
                self._compact()
            self._buf += data

    def _compact(self) -> None:
        del self._buf[: self._pos]  # O(1) in CPython: a bytearray advances its start
        self._base += self._pos
        self._moved(self._pos)
        self._pos = 0

    def _moved(self, by: int) -> None:
        """Indices into _buf kept by a subclass shift down by ``by``."""

    def _wait(self) -> None:
        if self._pos:
            self._compact()

    def messages(self) -> Iterator:
        """Yield every complete message; a ProtocolError propagates (call again after it)."""
        while (message := self.next_message()) is not None:
            yield message

    def next_message(self):  # pragma: no cover - overridden
        raise NotImplementedError


class PacketDecoder(_Buffered, Generic[M]):
    """Base of the binary decoders: a subclass says how one message is read (``_parse``)."""

    #: Longest byte run ``_resync`` may need to recognise a message start (its marker).
    _MARKER_KEEP = 0

    def __init__(self, *, max_message: int, smallest: int = 16) -> None:
        super().__init__(max_message, smallest)
        self._need = 0  # bytes (from _pos) the message at _pos is known to need
        self._hunting = False

    def _parse(self, reader: Reader) -> M:
        """Read one message at ``reader.pos``; raise NeedMore or Malformed."""
        raise NotImplementedError

    def _resync(self, buf: bytearray, pos: int) -> int | None:
        """The first index >= pos where a message may start (None: none in the buffer yet)."""
        return pos

    def next_message(self) -> M | None:
        """The next complete message, or None when more bytes are needed.

        Raises ProtocolError for bytes that break the protocol, after recovering (see the
        module's docstring); call again for the messages after them.
        """
        buf = self._buf
        while True:
            pos = self._pos
            if self._hunting:
                found = self._resync(buf, pos)
                if found is None:
                    self._pos = max(pos, len(buf) - self._MARKER_KEEP)
                    self._wait()
                    return None
                if found != pos:
                    self._pos, pos, self._need = found, found, 0
            available = len(buf) - pos
            if available <= 0 or available < self._need:
                self._wait()
                return None
            reader = Reader(buf, pos, len(buf), self.max_message)
            try:
                message = self._parse(reader)
            except NeedMore as more:
                self._need = more.need
                self._wait()
                return None
            except Malformed as bad:
                self._need = 0
                if self._hunting:  # not a message start after all: try the next byte
                    self._pos = pos + 1
                    continue
                if bad.resume is not None:
                    self._pos = bad.resume
                else:
                    self._pos = pos + 1
                    self._hunting = True
                raise ProtocolError(bad.reason, self._base + bad.index) from None
            self._pos, self._need, self._hunting = reader.pos, 0, False
            return message


class _DropLine(Exception):
    """Internal: a line too long, or one that would take its message past max_message: the
    message is dropped and the line skipped up to its newline."""

    def __init__(self, reason: str, index: int, line_start: int) -> None:
        super().__init__(reason)
        self.reason, self.index, self.line_start = reason, index, line_start


def _check_partial(start: int, line_start: int, end: int, max_line: int, max_message: int) -> None:
    """Raise _DropLine if the line at ``line_start``, of which no newline is in ``buf[:end]``
    yet, already breaks a cap. Both checks use what is known of the line alone (at most
    max_line + 1 of its bytes) and "too long a message" goes first, from a lower bound of the
    line's end, so the outcome is the same for any split of the stream."""
    known = min(end, line_start + max_line + 1)  # no newline in buf[line_start:known]
    if known + 1 - start > max_message:
        raise _DropLine(f"message longer than max_message={max_message} bytes", start, line_start)
    if known - line_start > max_line:
        raise _DropLine(f"line longer than max_line={max_line} bytes", line_start, line_start)


class LineCursor:
    """Reads newline-terminated lines from ``buf[pos:]`` for one message."""

    __slots__ = ("buf", "end", "max_line", "max_message", "pos", "start")

    def __init__(self, buf: bytearray, pos: int, max_line: int, max_message: int) -> None:
        self.buf = buf
        self.start = self.pos = pos
        self.end = len(buf)
        self.max_line = max_line
        self.max_message = max_message

    def line(self) -> bytes:
        """The next line without its newline; NeedMore when it is not complete yet."""
        pos = self.pos
        newline = self.buf.find(b"\n", pos, min(self.end, pos + self.max_line + 1))
        if newline < 0:
            _check_partial(self.start, pos, self.end, self.max_line, self.max_message)
            raise NeedMore(self.end - self.start + 1)
        if newline + 1 - self.start > self.max_message:
            raise _DropLine(
                f"message longer than max_message={self.max_message} bytes", self.start, pos
            )
        self.pos = newline + 1
        return bytes(self.buf[pos:newline])

    def bad(self, reason: str, at: int) -> Malformed:
        """A Malformed for the line starting at ``at``: the lines read so far are dropped."""
        return Malformed(reason, at, self.pos)


class LineDecoder(_Buffered, Generic[M]):
    """Base of the text decoders: a subclass reads one message's lines (``_parse``)."""

    def __init__(self, *, max_line: int, max_message: int) -> None:
        if isinstance(max_line, bool) or not isinstance(max_line, int) or max_line < 16:
            raise BadArgument(f"max_line must be an int >= 16, got {max_line!r}")
        super().__init__(max_message, max_line + 1)
        self.max_line = max_line
        self._scan = -1  # index in _buf from which no newline is pending (-1: parse again)
        self._line_start = 0  # index in _buf of the incomplete line the parse waited for
        self._skipping = False  # dropping a line up to its newline

    def _moved(self, by: int) -> None:
        if self._scan >= 0:
            self._scan -= by
            self._line_start -= by

    def _parse(self, cursor: LineCursor) -> M:
        """Read one message's lines; raise NeedMore or Malformed (via ``cursor.bad``)."""
        raise NotImplementedError

    def next_message(self) -> M | None:
        """The next complete message, or None when more bytes are needed.

        Raises ProtocolError for a line that breaks the protocol or a cap, after skipping it;
        call again for the messages after it.
        """
        buf = self._buf
        while True:
            pos = self._pos
            if self._skipping:
                newline = buf.find(b"\n", pos)
                if newline < 0:
                    self._pos = len(buf)
                    self._wait()
                    return None
                self._pos, self._skipping = newline + 1, False
                continue
            if pos >= len(buf):
                self._wait()
                return None
            try:
                if self._scan >= 0 and buf.find(b"\n", self._scan) < 0:
                    # No newline since the last attempt: only the caps can decide anything.
                    _check_partial(pos, self._line_start, len(buf), self.max_line, self.max_message)
                    self._scan = len(buf)
                    self._wait()
                    return None
                cursor = LineCursor(buf, pos, self.max_line, self.max_message)
                message = self._parse(cursor)
            except NeedMore:
                self._scan, self._line_start = len(buf), cursor.pos
                self._wait()
                return None
            except Malformed as bad:
                self._pos, self._scan = bad.resume, -1
                raise ProtocolError(bad.reason, self._base + bad.index) from None
            except _DropLine as drop:
                self._pos, self._skipping, self._scan = drop.line_start, True, -1
                raise ProtocolError(drop.reason, self._base + drop.index) from None
            self._pos, self._scan = cursor.pos, -1
            return message
