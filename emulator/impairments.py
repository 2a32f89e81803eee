"""One connection's send queue and the Wi-Fi link impairments between the kernel and the socket.

All connections of one emulated robot share its :class:`Radio`, as they share the ERS-7's one
802.11b radio: one set of impairments and one ``bandwidth`` of air time, which the connections
with something to send take in turns (about 10 ms each), so two clients streaming the camera get
about half each. Each connection keeps its own send queue (and its own TCP: a lost segment holds
back that connection only).

The queue is the kernel's (at most 1,048,576 bytes, ``aiboconnection.h``): a message that does
not fit is dropped whole, silently, as kernel 1.0 drops a binary ("Send queue full for binary...
Drop command."). What counts as queued is everything not yet handed to the operating system:
our own queue plus the asyncio transport's buffer.

Impairments (reference §6), all off by default:

* ``bandwidth``: a cap in bits per second (an 802.11b Aibo manages about 2 Mbps);
* ``small_write_delay``: writes under 1024 bytes wait that many seconds before leaving, as the
  OPEN-R IPStack's Nagle path holds small sends for up to 200 ms; what follows them waits too,
  because TCP keeps order;
* ``latency`` (to the client) and ``latency_in`` (from it): a one-way delay in seconds;
* ``jitter``: each write (each received chunk, the other way) waits a further 0..jitter s,
  drawn uniformly; nothing overtakes, because TCP keeps order, so a late write holds back what
  follows it;
* ``loss``: TCP cannot lose bytes, it resends them. ``loss`` is the probability that a TCP
  segment (1448 bytes of payload) is lost; a write with a lost segment arrives one
  retransmission timeout late (Linux's minimum, 200 ms, plus the round trip), and what follows
  waits behind it (head-of-line blocking);
* dropping the connection on demand (:meth:`Link.drop`).

Bytes held by a delay count as queued (a sender's TCP keeps unacknowledged bytes in its
buffer); bytes from the client held by a delay are counted in :attr:`Link.inbound_pending`, so
that the server can stop reading a client that floods a slow link.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
from collections import deque
from collections.abc import Callable
from numbers import Real

from emulator.errors import ConfigError
from emulator.options import MAX_DELAY, MAX_LOSS, MAX_SMALL_WRITE_DELAY

__all__ = [
    "RTO_MIN",
    "SEGMENT",
    "SEND_QUEUE_MAX",
    "SMALL_WRITE",
    "Link",
    "Radio",
    "check_bandwidth",
    "check_delay",
    "check_loss",
    "check_small_write_delay",
]

log = logging.getLogger(__name__)

SEND_QUEUE_MAX = 1_048_576
SMALL_WRITE = 1024  # bytes; smaller writes take the Nagle-like delay
SEGMENT = 1448  # bytes of payload in one TCP segment (Ethernet MTU 1500, timestamps on)
RTO_MIN = 0.2  # s; Linux's minimum retransmission timeout (TCP_RTO_MIN)


def check_bandwidth(bandwidth: float | None) -> float | None:
    """``bandwidth`` if it is a link cap (> 0 bits/s) or None (no cap).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it is neither.
    """
    if bandwidth is not None and (not isinstance(bandwidth, Real) or not bandwidth > 0):
        raise ConfigError(f"bandwidth must be > 0 bits/s, got {bandwidth!r}")
    return bandwidth


def check_small_write_delay(delay: float) -> float:
    """``delay`` if it is a small-write delay of 0..10 s.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it is not.
    """
    if not isinstance(delay, Real) or not 0.0 <= delay <= MAX_SMALL_WRITE_DELAY:
        raise ConfigError(f"small_write_delay must be 0..10 s, got {delay!r}")
    return delay


def check_delay(name: str, delay: float) -> float:
    """``delay`` if it is a latency or jitter of 0..10 s.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) naming ``name`` if it is not.
    """
    if isinstance(delay, bool) or not isinstance(delay, Real) or not 0.0 <= delay <= MAX_DELAY:
        raise ConfigError(f"{name} must be 0..{MAX_DELAY:g} s, got {delay!r}")
    return float(delay)


def check_loss(loss: float) -> float:
    """``loss`` if it is a segment loss probability of 0..0.5.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it is not.
    """
    if isinstance(loss, bool) or not isinstance(loss, Real) or not 0.0 <= loss <= MAX_LOSS:
        raise ConfigError(f"loss must be a probability 0..{MAX_LOSS:g}, got {loss!r}")
    return float(loss)


class Radio:
    """One robot's Wi-Fi radio: the impairments of every connection (see the module's text) and
    the air time they share when ``bandwidth`` caps it.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a setting out of range.
    """

    def __init__(
        self,
        *,
        bandwidth: float | None = None,
        small_write_delay: float = 0.0,
        latency: float = 0.0,
        latency_in: float = 0.0,
        jitter: float = 0.0,
        loss: float = 0.0,
    ) -> None:
        self.bandwidth = check_bandwidth(bandwidth)
        self.small_write_delay = check_small_write_delay(small_write_delay)
        self.latency = check_delay("latency", latency)
        self.latency_in = check_delay("latency_in", latency_in)
        self.jitter = check_delay("jitter", jitter)
        self.loss = check_loss(loss)
        self.free_at = 0.0  # bandwidth: when the air is free again (loop time)
        # One sender on the air at a time; asyncio's lock wakes its waiters first come, first
        # served, so the connections with data take turns.
        self.air = asyncio.Lock()

    def link(
        self,
        transport: asyncio.WriteTransport,
        *,
        queue_limit: int = SEND_QUEUE_MAX,
        seed: int | str = 0,
    ) -> Link:
        """A connection's :class:`Link` over this radio."""
        return Link(transport, queue_limit=queue_limit, radio=self, seed=seed)


class Link:
    """Sends a connection's bytes in order, subject to the queue limit and the impairments of
    its :class:`Radio` (a radio of its own, made from the keyword settings, if none is given).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a setting out of range.
    """

    def __init__(
        self,
        transport: asyncio.WriteTransport,
        *,
        queue_limit: int = SEND_QUEUE_MAX,
        radio: Radio | None = None,
        bandwidth: float | None = None,
        small_write_delay: float = 0.0,
        latency: float = 0.0,
        latency_in: float = 0.0,
        jitter: float = 0.0,
        loss: float = 0.0,
        seed: int | str = 0,
    ) -> None:
        self.transport = transport
        self.queue_limit = queue_limit
        if radio is None:
            radio = Radio(
                bandwidth=bandwidth,
                small_write_delay=small_write_delay,
                latency=latency,
                latency_in=latency_in,
                jitter=jitter,
                loss=loss,
            )
        self.radio = radio
        self.bandwidth = radio.bandwidth
        self.small_write_delay = radio.small_write_delay
        self.latency, self.latency_in = radio.latency, radio.latency_in
        self.jitter, self.loss = radio.jitter, radio.loss
        self._random = random.Random(f"link-{seed}")  # jitter and loss draws
        # From the client: (bytes, when they reach the kernel), the timer of the first, and
        # where they go.
        self._inbound: deque[tuple[bytes, float]] = deque()
        self._inbound_timer: asyncio.TimerHandle | None = None
        self._deliver: Callable[[bytes], None] | None = None
        self._then: Callable[[], None] | None = None  # once what is on its way in has arrived
        self.inbound_pending = 0
        self._queue: deque[tuple[memoryview, float]] = deque()  # (bytes, when they may leave)
        self._queued = 0
        self._paused = False
        self._closed = False
        self._wake = asyncio.Event()
        self._progress = asyncio.Event()
        self._pump: asyncio.Task[None] | None = None
        # Messages of one burst (a cycle, a received chunk) leave in one write, not one each.
        self._batch: list[bytes] = []
        self._batched = 0
        self.dropped = 0  # messages dropped because the queue was full

    @property
    def pending(self) -> int:
        """Bytes accepted but not yet handed to the OS."""
        return self._batched + self._queued + self.transport.get_write_buffer_size()

    @property
    def impaired(self) -> bool:
        """Whether what is sent takes the queue (an impairment applies to it)."""
        return (
            self.bandwidth is not None
            or self.small_write_delay > 0
            or self.latency > 0
            or self.jitter > 0
            or self.loss > 0
        )

    @property
    def delays_input(self) -> bool:
        """Whether what the client sends is delayed on its way in (:meth:`receive`)."""
        return self.latency_in > 0 or self.jitter > 0 or self.loss > 0

    def _wire_delay(self, size: int, latency: float) -> float:
        """The delay of one write of ``size`` bytes: latency, jitter, a retransmission."""
        delay = latency
        if self.jitter:
            delay += self._random.uniform(0.0, self.jitter)
        if self.loss:
            arrived = (1.0 - self.loss) ** max(1, math.ceil(size / SEGMENT))
            if self._random.random() >= arrived:
                delay += RTO_MIN + self.latency + self.latency_in
        return delay

    def receive(self, data: bytes, deliver: Callable[[bytes], None]) -> None:
        """Bytes from the client: ``deliver(data)`` once they have crossed the link, in order
        (at once unless :attr:`delays_input`)."""
        if self._closed:
            return
        if not self.delays_input:
            deliver(data)
            return
        loop = asyncio.get_running_loop()
        at = loop.time() + self._wire_delay(len(data), self.latency_in)
        if self._inbound:
            at = max(at, self._inbound[-1][1])  # nothing overtakes
        self._deliver = deliver
        self._inbound.append((data, at))
        self.inbound_pending += len(data)
        if self._inbound_timer is None:
            self._inbound_timer = loop.call_at(at, self._arrive)

    def _arrive(self) -> None:
        self._inbound_timer = None
        loop = asyncio.get_running_loop()
        now = loop.time()
        while self._inbound and self._inbound[0][1] <= now and not self._closed:
            data, _ = self._inbound.popleft()
            self.inbound_pending -= len(data)
            if self._deliver is not None:
                self._deliver(data)
        if self._inbound and not self._closed:
            self._inbound_timer = loop.call_at(self._inbound[0][1], self._arrive)
        elif self._then is not None:
            then, self._then = self._then, None
            then()

    def after_inbound(self, then: Callable[[], None]) -> None:
        """The client closed its side: nothing more goes out, and ``then()`` runs once what it
        sent before has crossed the link (at once if nothing is on its way), as TCP delivers
        the bytes before the end of the stream."""
        self._batch.clear()
        self._batched = 0
        self._queue.clear()
        self._queued = 0
        self.queue_limit = 0  # every later send is dropped
        if self._inbound and not self._closed:
            self._then = then
        else:
            then()

    def send(self, data: bytes) -> bool:
        """Queue one whole message; False (and nothing queued) if it does not fit."""
        if self._closed:
            return False
        if self.pending + len(data) > self.queue_limit:
            self.dropped += 1
            log.debug("send queue full (%d bytes): dropped %d bytes", self.pending, len(data))
            return False
        if not self._queue and not self._paused and not self.impaired:
            if not self._batch:  # the fast path: write the burst once the loop is free
                asyncio.get_running_loop().call_soon(self._flush)
            self._batch.append(data)
            self._batched += len(data)
            return True
        self._enqueue(data)
        return True

    def _flush(self) -> None:
        data = b"".join(self._batch)
        self._batch.clear()
        self._batched = 0
        if self._closed or not data:
            return
        if self._queue or self._paused:
            self._enqueue(data)
        else:
            self.transport.write(data)

    def _enqueue(self, data: bytes) -> None:
        loop = asyncio.get_running_loop()
        delay = self.small_write_delay if len(data) < SMALL_WRITE else 0.0
        if self.latency or self.jitter or self.loss:
            delay += self._wire_delay(len(data), self.latency)
        self._queue.append((memoryview(data), loop.time() + delay))
        self._queued += len(data)
        if self._pump is None:
            self._pump = loop.create_task(self._run())
        self._wake.set()

    def pause(self) -> None:
        """The transport's buffer is above its high-water mark (asyncio pause_writing)."""
        self._paused = True

    def resume(self) -> None:
        self._paused = False
        self._wake.set()
        self._progress.set()

    async def wait_below(self, limit: int, timeout: float) -> bool:
        """Wait until at most ``limit`` bytes are pending; False if ``timeout`` s passed first."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while self.pending > limit and not self._closed:
            left = deadline - loop.time()
            if left <= 0:
                return False
            self._progress.clear()
            # The transport's own buffer drains without telling us: poll as well.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._progress.wait(), min(left, 0.01))
        return True

    def drop(self) -> None:
        """Cut the connection now, as a lost Wi-Fi link does (the peer sees a reset)."""
        self.close()
        self.transport.abort()

    def close(self) -> None:
        self._closed = True
        self._queue.clear()
        self._queued = 0
        self._batch.clear()
        self._batched = 0
        if self._pump is not None:
            self._pump.cancel()
            self._pump = None
        self._inbound.clear()
        self.inbound_pending = 0
        if self._inbound_timer is not None:
            self._inbound_timer.cancel()
            self._inbound_timer = None

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            while not self._closed:
                if not self._queue or self._paused:
                    self._wake.clear()
                    await self._wake.wait()
                    continue
                wait = self._queue[0][1] - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                    continue
                if self.bandwidth:
                    async with self.radio.air:  # our turn on the shared air
                        await self._send_on_air(loop)
                    continue
                now = loop.time()
                pieces = [self._queue.popleft()[0]]
                while self._queue and self._queue[0][1] <= now:  # what else is due, in one write
                    pieces.append(self._queue.popleft()[0])
                piece = memoryview(b"".join(pieces)) if len(pieces) > 1 else pieces[0]
                self._queued -= len(piece)
                self.transport.write(bytes(piece))
                self._progress.set()
        except asyncio.CancelledError:
            pass
        except Exception:  # a transport error must not kill the server
            log.exception("link writer failed")

    async def _send_on_air(self, loop: asyncio.AbstractEventLoop) -> None:
        """One turn on the radio: wait until the air is free, then write one chunk of the ready
        head of the queue and hold the air for its transmission time."""
        radio, bandwidth = self.radio, float(self.bandwidth or 0.0)
        wait = radio.free_at - loop.time()
        if wait > 0:
            await asyncio.sleep(wait)
        # The queue may have changed while we waited (closed, cleared or paused).
        if self._closed or self._paused or not self._queue:
            return
        data, ready_at = self._queue[0]
        # About 10 ms of air time per write keeps the cap smooth without tiny writes.
        chunk = max(512, int(bandwidth / 8 / 100))
        piece = data[:chunk]
        if len(piece) == len(data):
            self._queue.popleft()
        else:
            self._queue[0] = (data[chunk:], ready_at)
        self._queued -= len(piece)
        self.transport.write(bytes(piece))
        radio.free_at = max(radio.free_at, loop.time()) + len(piece) * 8 / bandwidth
        self._progress.set()
