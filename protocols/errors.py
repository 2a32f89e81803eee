"""Errors shared by the wire codecs in `protocols`."""

from __future__ import annotations


class ProtocolError(Exception):
    """Bytes on the wire that do not follow the protocol.

    `offset` is the absolute byte offset in the stream (counted from the first byte ever fed
    to the decoder) where the problem starts, or None when it is not tied to a position.
    `reason` says what was wrong, without the position.
    """

    def __init__(self, reason: str, offset: int | None = None) -> None:
        self.reason = reason
        self.offset = offset
        where = f" at byte {offset}" if offset is not None else ""
        super().__init__(f"{reason}{where}")

    def __reduce__(self):  # keep both attributes when pickled (e.g. across processes)
        return (type(self), (self.reason, self.offset))
