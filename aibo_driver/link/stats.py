"""What ``aibo serve`` counts, shared by the server and its stream publisher.

The server counts requests, refusals and lease changes; the publisher counts what it sends on
each stream. Both write into one :class:`ServerStats`, which lives here so that neither module
imports the other for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocols.link import Stream

__all__ = ["STREAM_NAMES", "ServerStats"]

#: Stream -> its name in the stats, in the marks of an ``advance`` reply and in the catalogue.
STREAM_NAMES = {s: s.name.lower() for s in Stream if s != Stream.NONE}


@dataclass(slots=True)
class ServerStats:
    """Counters of a LinkServer (for logs, ``aibo status`` and the tests)."""

    published: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys(STREAM_NAMES.values(), 0)
    )
    requests: int = 0
    refused: int = 0
    malformed: int = 0
    dropped_late: int = 0  # requests that waited past their timeout and were not run
    lease_changes: int = 0
    quiet_commanders: int = 0
