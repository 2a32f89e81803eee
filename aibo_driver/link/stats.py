"""What ``aibo serve`` counts, shared by the server, its client table and its stream publisher.

The server counts requests, refusals and lease changes; the publisher counts what it sends on
each stream. Both write into one :class:`ServerStats`, which lives here so that neither module
imports the other for it. :class:`LogThrottle` counts (and mostly holds back) the log lines
that a peer can cause once per frame, so that a flood of frames cannot flood the log too.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

from protocols.link import Stream

__all__ = ["LOG_INTERVAL", "STREAM_NAMES", "LogThrottle", "ServerStats", "ThrottledLogger"]

#: Stream -> its name in the stats, in the marks of an ``advance`` reply and in the catalogue.
STREAM_NAMES = {s: s.name.lower() for s in Stream if s != Stream.NONE}
#: s: of each kind of per-frame log line, at most one is logged per interval, plus one summary.
LOG_INTERVAL = 1.0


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


class _Kind:
    __slots__ = ("held", "level", "logger", "since")

    def __init__(self, logger: logging.Logger, level: int, since: float) -> None:
        self.logger, self.level, self.since, self.held = logger, level, since, 0


class LogThrottle:
    """The server side's per-frame log lines (one a peer can cause with every frame it sends),
    rate-limited: of each ``kind``, the first line of an ``interval`` (s) is logged, the rest of
    that interval are counted, and one summary line per interval says how many were held back.
    Thread-safe. ``kind`` names what is logged, as the summary says it (``"version
    refusals"``); use a fixed set of kinds, never one per client.

    :meth:`flush` logs the summaries of intervals that are over; the server calls it
    periodically, so a summary is at most about one interval late even when the flood stops.
    """

    def __init__(self, interval: float = LOG_INTERVAL) -> None:
        self.interval = interval
        self.held = 0  # lines held back so far, all kinds
        self._kinds: dict[str, _Kind] = {}
        self._lock = threading.Lock()

    def bind(self, logger: logging.Logger) -> ThrottledLogger:
        """``logger``'s lines through this throttle."""
        return ThrottledLogger(self, logger)

    def log(
        self,
        logger: logging.Logger,
        level: int,
        kind: str,
        msg: str,
        *args: object,
        exc_info: bool = False,
    ) -> None:
        """Log ``msg % args`` on ``logger`` at ``level``, unless a line of ``kind`` was logged
        less than ``interval`` ago (then it is counted for the summary)."""
        now = time.monotonic()
        with self._lock:
            entry = self._kinds.get(kind)
            if entry is not None and now - entry.since < self.interval:
                entry.held += 1
                self.held += 1
                return
            held, span = 0, 0.0
            if entry is None:
                self._kinds[kind] = _Kind(logger, level, now)
            else:
                held, span = entry.held, now - entry.since
                entry.held, entry.since = 0, now
        if held:
            _summary(logger, level, kind, held, span)
        logger.log(level, msg, *args, exc_info=exc_info)

    def flush(self, now: float | None = None, *, everything: bool = False) -> None:
        """Log the summary of each kind whose interval is over (``everything``: of every kind)
        with lines held back; its next interval starts now (holding back from its first line:
        a flood that goes on gives one summary line per interval). ``now``:
        ``time.monotonic()`` by default."""
        now = time.monotonic() if now is None else now
        due = []
        with self._lock:
            for kind, entry in self._kinds.items():
                if entry.held and (everything or now - entry.since >= self.interval):
                    due.append((entry.logger, entry.level, kind, entry.held, now - entry.since))
                    entry.held, entry.since = 0, now
        for logger, level, kind, held, span in due:
            _summary(logger, level, kind, held, span)


class ThrottledLogger:
    """A logger whose every line goes through a :class:`LogThrottle`; each method takes the
    line's ``kind`` first (see :meth:`LogThrottle.log`)."""

    __slots__ = ("_logger", "_throttle")

    def __init__(self, throttle: LogThrottle, logger: logging.Logger) -> None:
        self._throttle, self._logger = throttle, logger

    def debug(self, kind: str, msg: str, *args: object) -> None:
        self._throttle.log(self._logger, logging.DEBUG, kind, msg, *args)

    def info(self, kind: str, msg: str, *args: object) -> None:
        self._throttle.log(self._logger, logging.INFO, kind, msg, *args)

    def warning(self, kind: str, msg: str, *args: object) -> None:
        self._throttle.log(self._logger, logging.WARNING, kind, msg, *args)

    def exception(self, kind: str, msg: str, *args: object) -> None:
        """At ERROR, with the exception being handled."""
        self._throttle.log(self._logger, logging.ERROR, kind, msg, *args, exc_info=True)


def _summary(logger: logging.Logger, level: int, kind: str, held: int, span: float) -> None:
    logger.log(level, "%d more %s in the last %.1f s (not logged one by one)", held, kind, span)
