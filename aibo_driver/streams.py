"""Thread-safe hand-over of stream data from the reader thread to consumers.

* :class:`LatestSlot`: latest wins (camera, sensors). A slow consumer gets the newest item, never
  a backlog; replaced items that nobody read are counted, not hidden.
* :class:`AudioStream`: fan-out of audio chunks to any number of subscribers, each with its own
  bounded queue. Nothing is dropped silently: the producer numbers chunks from robot time and
  marks robot-side gaps, and a subscriber that falls so far behind that its queue overflows
  loses its oldest chunks *as a gap* on the next chunk it receives (and in a counter).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Iterator
from typing import Generic, TypeVar

from aibo_driver.types import AudioChunk, cycle_seq
from protocols import ers7

__all__ = ["AudioStream", "AudioSubscription", "LatestSlot"]

log = logging.getLogger(__name__)
T = TypeVar("T")


class LatestSlot(Generic[T]):
    """Holds the newest item; readers can wait for one newer than what they have."""

    def __init__(self) -> None:
        # The lock is taken bare (C-level) where nobody waits; the condition wakes waiters,
        # and only when there are some: a put or get 31 times a second costs one lock.
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._waiting = 0  # threads in wait_newer
        self._item: T | None = None
        self._version = 0  # bumps on every put
        self._read_version = 0
        self.unread_replaced = 0  # items replaced before anybody read them

    def put(self, item: T) -> None:
        with self._lock:
            if self._version != self._read_version and self._item is not None:
                self.unread_replaced += 1
            self._item = item
            self._version += 1
            if self._waiting:
                self._cond.notify_all()

    def get(self) -> T | None:
        """The newest item, or None if nothing arrived yet."""
        with self._lock:
            self._read_version = self._version
            return self._item

    @property
    def version(self) -> int:
        """How many items were ever put (pass it to :meth:`wait_newer`)."""
        with self._lock:
            return self._version

    def wait_newer(self, version: int, timeout: float | None) -> T | None:
        """Block until an item newer than ``version`` arrives; None on timeout."""
        with self._lock:
            self._waiting += 1
            try:
                if not self._cond.wait_for(lambda: self._version > version, timeout):
                    return None
            finally:
                self._waiting -= 1
            self._read_version = self._version
            return self._item


class AudioSubscription:
    """One consumer's bounded queue of :class:`AudioChunk`."""

    def __init__(self, stream: AudioStream, maxlen: int, warn: bool = True) -> None:
        self._stream = stream
        self._warn = warn
        self._lock = threading.Lock()  # as in LatestSlot: bare, the condition only to wake
        self._cond = threading.Condition(self._lock)
        self._waiting = 0  # threads in get()
        self._queue: deque[AudioChunk] = deque()
        self._maxlen = maxlen
        self._carry = 0  # chunks dropped with the queue empty, charged to the next one
        self.overflowed = 0
        self.closed = False

    def _push(self, chunk: AudioChunk) -> None:
        with self._lock:
            if self._carry:
                chunk = dataclasses.replace(chunk, gap=chunk.gap + self._carry)
                self._carry = 0
            self._queue.append(chunk)
            if len(self._queue) > self._maxlen:
                lost = self._queue.popleft()
                self.overflowed += 1
                if self._warn:
                    self._stream._count_overflow()
                head = self._queue[0]
                self._queue[0] = dataclasses.replace(head, gap=head.gap + 1 + lost.gap)
            if self._waiting:
                self._cond.notify_all()

    def get(self, timeout: float | None = None) -> AudioChunk | None:
        """The oldest queued chunk; waits up to ``timeout`` s (None = forever); None on timeout."""
        with self._lock:
            if self._queue:  # the common case: no waiting, no predicate
                return self._queue.popleft()
            if self.closed or timeout == 0:
                return None
            self._waiting += 1
            try:
                if not self._cond.wait_for(lambda: self._queue or self.closed, timeout):
                    return None
            finally:
                self._waiting -= 1
            return self._queue.popleft() if self._queue else None

    def drain(self) -> list[AudioChunk]:
        """Every queued chunk, oldest first, without waiting."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
            return out

    def __len__(self) -> int:
        with self._lock:
            return len(self._queue)

    def iterate(self, timeout: float) -> Iterator[AudioChunk]:
        """Yield chunks until none arrives within ``timeout`` seconds (0: drain and stop)."""
        while True:
            chunk = self.get(timeout)
            if chunk is None:
                return
            yield chunk

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self._cond.notify_all()
        self._stream._unsubscribe(self)


class AudioStream:
    """Numbers microphone buffers from robot time, detects gaps and fans them out."""

    def __init__(self, default_maxlen: int = 1000) -> None:
        # 1000 chunks = 32 s of sound, 2 MB: room for a consumer that pauses for a while.
        self._lock = threading.Lock()
        self._subs: list[AudioSubscription] = []
        self._default_maxlen = default_maxlen
        self._last_seq: int | None = None
        self._last_received = 0.0
        self.gaps = 0  # chunks the robot never delivered (or lost on the link)
        self.duplicates = 0  # a buffer seen twice in one cycle (not forwarded)
        self.overflows = 0
        self.chunks = 0

    def subscribe(self, maxlen: int | None = None, warn: bool = True) -> AudioSubscription:
        """A new queue that receives every chunk from now on. ``warn=False``: its overflows are
        neither logged nor counted in :attr:`overflows` (a tap that only wants recent sound)."""
        sub = AudioSubscription(self, maxlen or self._default_maxlen, warn)
        with self._lock:
            self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: AudioSubscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def _count_overflow(self) -> None:
        self.overflows += 1
        if self.overflows == 1 or self.overflows % 1000 == 0:
            log.warning("an audio consumer is too slow: %d chunks overflowed", self.overflows)

    def publish(self, robot_time: float, samples, rate: int, received: float | None = None) -> None:
        """Number one buffer, work out the gap before it and hand it to every subscriber."""
        received = time.monotonic() if received is None else received
        seq = cycle_seq(robot_time)
        with self._lock:
            last = self._last_seq
            if last is None:
                gap = 0
            elif seq > last:
                gap = seq - last - 1
            elif seq == last:
                self.duplicates += 1
                log.debug("audio buffer of cycle %d seen twice; kept the first", seq)
                return
            else:  # robot time went backwards: the robot restarted; estimate from PC time
                elapsed = received - self._last_received
                gap = max(0, round(elapsed / ers7.TIMING.cycle) - 1)
                log.warning("robot time went back (%d -> %d); audio gap ~%d chunks", last, seq, gap)
            self._last_seq = seq
            self._last_received = received
            self.chunks += 1
            if gap:
                self.gaps += gap
                log.info("audio gap: %d chunk(s) missing before seq %d", gap, seq)
            subs = list(self._subs)
        chunk = AudioChunk(robot_time, seq, rate, samples, gap, received)
        for sub in subs:
            sub._push(chunk)
