"""The emulator's URBI server: a socket-level ERS-7 that speaks URBI for Aibo 1.0 rev 153 on TCP.

Two layers over the sans-I/O interpreter (:class:`emulator.urbi.kernel.Kernel`):

* :class:`Emulator`: the public handle. It runs everything in one background thread with its
  own asyncio loop (one thread, so the kernel needs no locks and a seed replays exactly), and
  drives the kernel's work cycle from a real-time or lockstep clock.
* :class:`_Connection`: asyncio glue from a TCP connection to the kernel, through a
  :class:`~emulator.impairments.Link` (send queue and impairments).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from emulator.clock import CYCLE_MS, LockstepClock, RealTimeClock, check_advance, check_speed
from emulator.errors import ConfigError
from emulator.impairments import (
    SEND_QUEUE_MAX,
    Link,
    Radio,
    check_bandwidth,
    check_delay,
    check_loss,
    check_small_write_delay,
)
from emulator.options import JOB_STEPS, MAX_JOBS, MAX_JOBS_TOTAL
from emulator.urbi.kernel import Kernel, Session
from emulator.world.simulation import World, check_light, check_seed
from protocols.errors import WrongState

__all__ = ["DEFAULT_PORT", "Emulator"]

log = logging.getLogger(__name__)

DEFAULT_PORT = 54000  # UServer::TCP_PORT
OS_SEND_BUFFER = 65536  # bytes of SO_SNDBUF per connection (Linux doubles it)
MAX_PENDING = 1024  # statements waiting behind a blocking one before we stop reading the socket
INBOUND_MAX = 1 << 20  # bytes from a client held by a link delay before we stop reading it
DRAIN_TIMEOUT = 10.0  # s a lockstep cycle waits for a slow reader before it goes on regardless
# Lockstep runs cycles back to back for up to this long (wall s) between visits to the event
# loop: the sockets then move in a few large writes, not a small one per cycle (each wakes the
# client), and input arriving during an advance waits at most this long. _drain still runs
# before every cycle, so no queue overflows.
LOCKSTEP_SLICE = 0.01

T = TypeVar("T")


# --------------------------------------------------------------------------- asyncio glue


class _Connection(asyncio.Protocol):
    """One TCP client, glued to the kernel."""

    def __init__(self, core: _Core) -> None:
        self.core = core
        self.session: Session | None = None
        self.link: Link | None = None  # the kernel sees it only as the session's Outbox
        self.transport: asyncio.Transport | None = None
        self.reading_paused = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:
            # Like the robot's IPStack, keep little below the kernel's send queue; otherwise the
            # host OS would absorb megabytes and the queue limit would never bite.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, OS_SEND_BUFFER)
        core = self.core
        core.accepted += 1
        link = core.radio.link(
            transport, queue_limit=core.send_queue, seed=f"{core.seed}-{core.accepted}"
        )
        self.session = self.core.kernel.connect(link)
        self.link = link
        self.core.connections.add(self)
        log.info(
            "client %s connected from %s", self.session.ident, transport.get_extra_info("peername")
        )

    def data_received(self, data: bytes) -> None:
        link = self.link
        if link is not None and link.delays_input:  # the kernel gets it once it crossed the link
            link.receive(data, self._deliver)
            self.update_reading()
            return
        self._deliver(data)

    def _deliver(self, data: bytes) -> None:
        session = self.session
        if session is None or session.closed:
            return
        try:
            self.core.kernel.receive(session, data)
        except Exception:  # bad input must never take the server down
            log.exception("error while handling client input")
        self.core.kernel_changed()
        self.update_reading()

    def update_reading(self) -> None:
        """Backpressure: stop reading while too many statements wait, as the kernel does."""
        if self.session is None or self.transport is None:
            return
        waiting = len(self.session.pending)
        held = 0 if self.link is None else self.link.inbound_pending
        if not self.reading_paused and (waiting > MAX_PENDING or held > INBOUND_MAX):
            self.reading_paused = True
            self.transport.pause_reading()
        elif self.reading_paused and waiting < MAX_PENDING // 2 and held < INBOUND_MAX // 2:
            self.reading_paused = False
            self.transport.resume_reading()

    def pause_writing(self) -> None:
        if self.link is not None:
            self.link.pause()

    def resume_writing(self) -> None:
        if self.link is not None:
            self.link.resume()

    def connection_lost(self, exc: Exception | None) -> None:
        self.core.connections.discard(self)
        if self.link is not None and self.link.inbound_pending:
            self.link.after_inbound(self._lost)  # what was sent before the end comes first
            return
        self._lost()

    def _lost(self) -> None:
        if self.session is not None:
            log.info("client %s disconnected", self.session.ident)
            self.core.kernel.disconnect(self.session)

    def drop(self) -> None:
        if self.link is not None:
            self.link.drop()
        elif self.transport is not None:
            self.transport.abort()


class _Core:
    """Everything that lives inside the emulator thread's event loop."""

    def __init__(self, emulator: Emulator) -> None:
        self.send_queue = emulator.send_queue
        # The robot's one radio: every connection's impairments and shared air time.
        self.radio = Radio(
            bandwidth=emulator.bandwidth,
            small_write_delay=emulator.small_write_delay,
            latency=emulator.link_latency[0],
            latency_in=emulator.link_latency[1],
            jitter=emulator.jitter,
            loss=emulator.loss,
        )
        self.seed = emulator.seed
        self.accepted = 0  # connections so far (each link draws its own jitter and loss)
        self.world = World(seed=emulator.seed, light=emulator.light)
        self.kernel = Kernel(
            self.world,
            seed=emulator.seed,
            lockstep=emulator.lockstep,
            battery_monitor=emulator.battery_monitor,
            max_jobs=emulator.max_jobs,
            max_jobs_total=emulator.max_jobs_total,
            job_steps=emulator.job_steps,
            keep_orphans=emulator.orphans == "keep",
        )
        self.clock: RealTimeClock | LockstepClock = (
            LockstepClock() if emulator.lockstep else RealTimeClock(emulator.speed)
        )
        self.connections: set[_Connection] = set()
        self.stopping = asyncio.Event()
        self.advance_wanted = asyncio.Event()
        self.kernel.on_advance = self.advance_wanted.set
        self.server: asyncio.Server | None = None

    def kernel_changed(self) -> None:
        """Input may have changed what the pumps must do: resume paused reads."""
        for conn in list(self.connections):
            conn.update_reading()

    async def serve(self, host: str, port: int, ready: Callable[[int], None]) -> None:
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(lambda: _Connection(self), host, port)
        ready(self.server.sockets[0].getsockname()[1])
        driver = loop.create_task(
            self._lockstep() if isinstance(self.clock, LockstepClock) else self._realtime()
        )
        try:
            await self.stopping.wait()
        finally:
            driver.cancel()
            self.server.close()
            for conn in list(self.connections):
                conn.drop()
            await self.server.wait_closed()
            await asyncio.sleep(0)

    async def _realtime(self) -> None:
        clock = self.clock
        assert isinstance(clock, RealTimeClock)
        while True:
            for _ in range(clock.due()):
                self._cycle()
                clock.ran()
            self.kernel_changed()
            await asyncio.sleep(clock.delay())

    async def _lockstep(self) -> None:
        clock = self.clock
        assert isinstance(clock, LockstepClock)
        now = asyncio.get_running_loop().time
        while True:
            await self.advance_wanted.wait()
            self.advance_wanted.clear()
            while self.kernel.advances:
                ms, done = self.kernel.advances.popleft()
                slice_end = now() + LOCKSTEP_SLICE
                for _ in range(clock.advance(ms)):
                    await self._drain()
                    self._cycle()
                    clock.ran()
                    if now() >= slice_end:
                        await asyncio.sleep(0)  # let the sockets move
                        slice_end = now() + LOCKSTEP_SLICE
                done()
                self.kernel_changed()

    def _cycle(self) -> None:
        try:
            self.kernel.cycle()
        except Exception:
            log.exception("work cycle failed")

    async def _drain(self) -> None:
        """Lockstep only: wait for slow readers so that no cycle's output overflows a queue."""
        for conn in list(self.connections):
            link, session = conn.link, conn.session
            if link is None or session is None:
                continue
            half = link.queue_limit // 2
            if link.pending > half and not await link.wait_below(half, DRAIN_TIMEOUT):
                log.warning("client %s reads too slowly; output may be dropped", session.ident)

    def drop_connections(self) -> int:
        conns = list(self.connections)
        for conn in conns:
            conn.drop()
        return len(conns)

    def advance(self, ms: float) -> asyncio.Future[int]:
        future: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        def done() -> None:
            if not future.done():
                future.set_result(self.kernel.time_ms)

        self.kernel.request_advance(ms, done)
        return future


# --------------------------------------------------------------------------- public handle


def _is_loopback(host: str) -> bool:
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except socket.gaierror:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


class Emulator:
    """A socket-level ERS-7 speaking URBI 1.0 on TCP, run in a background thread.

    Example::

        with Emulator(seed=1, lockstep=True) as emu:
            sock = socket.create_connection(emu.address)
            ...
            emu.advance(320)   # ten work cycles of robot time

    ``lockstep=True`` freezes robot time until :meth:`advance` (or the URBI call
    ``emulator.advance(ms);``) moves it; otherwise robot time runs at ``speed`` x real time.
    ``bandwidth`` (bits/s), ``small_write_delay`` (s, for writes under 1024 bytes),
    ``latency`` (one-way s, each direction, unless ``latency_to_client`` or
    ``latency_from_client`` says otherwise), ``jitter`` (s) and ``loss`` (a TCP segment's
    probability of a resend) impair the link (:mod:`emulator.impairments`). ``max_jobs``,
    ``max_jobs_total`` and ``job_steps`` bound the kernel's jobs and their share of a work
    cycle; ``orphans="keep"`` keeps a closed connection's jobs running (emulator/URBI.md).
    Binding anything but a loopback address needs ``allow_remote=True``.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a bad seed, light, speed,
    port, host, impairment, job limit or ``orphans``, before any thread starts.
    """

    def __init__(
        self,
        seed: int = 0,
        light: str = "bright",
        port: int = 0,
        host: str = "127.0.0.1",
        speed: float = 1.0,
        lockstep: bool = False,
        bandwidth: float | None = None,
        small_write_delay: float = 0.0,
        *,
        allow_remote: bool = False,
        battery_monitor: bool = True,
        send_queue: int = SEND_QUEUE_MAX,
        max_jobs: int = MAX_JOBS,
        max_jobs_total: int = MAX_JOBS_TOTAL,
        job_steps: int = JOB_STEPS,
        orphans: str = "end",
        latency: float = 0.0,
        latency_to_client: float | None = None,
        latency_from_client: float | None = None,
        jitter: float = 0.0,
        loss: float = 0.0,
    ) -> None:
        # The clock and the links check these again; checking here fails before the thread starts.
        check_seed(seed)
        check_light(light)
        check_speed(speed)
        check_bandwidth(bandwidth)
        check_small_write_delay(small_write_delay)
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError(f"port must be an integer 0..65535, got {port!r}")
        if not isinstance(host, str):
            raise ConfigError(f"host must be a string (an address or a host name), got {host!r}")
        if not allow_remote and not _is_loopback(host):
            raise ConfigError(f"{host!r} is not a loopback address; pass allow_remote=True")
        for name, limit in (
            ("max_jobs", max_jobs),
            ("max_jobs_total", max_jobs_total),
            ("job_steps", job_steps),
        ):
            if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {limit!r}")
        if orphans not in ("end", "keep"):
            raise ConfigError(f"orphans must be end or keep, got {orphans!r}")
        check_delay("latency", latency)
        self.link_latency = (
            check_delay(
                "latency_to_client", latency if latency_to_client is None else latency_to_client
            ),
            check_delay(
                "latency_from_client",
                latency if latency_from_client is None else latency_from_client,
            ),
        )
        self.jitter, self.loss = check_delay("jitter", jitter), check_loss(loss)
        self.max_jobs, self.max_jobs_total, self.job_steps = max_jobs, max_jobs_total, job_steps
        self.orphans = orphans
        self.seed, self.light, self.host = seed, light, host
        self.speed, self.lockstep = speed, lockstep
        self.bandwidth, self.small_write_delay = bandwidth, small_write_delay
        self.battery_monitor, self.send_queue = battery_monitor, send_queue
        self._requested_port = port
        self._port: int | None = None
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._core: _Core | None = None

    # -- life cycle -------------------------------------------------------------------

    def start(self) -> Emulator:
        """Listen and start the clock; returns once clients can connect.

        Raises :class:`~protocols.errors.WrongState` (a ``RuntimeError``) if it is already
        started, and ``OSError`` if the port cannot be bound.
        """
        if self._thread is not None:
            raise WrongState("emulator already started; stop() it first, or use restart()")
        ready = threading.Event()
        failure: list[BaseException] = []

        def on_ready(port: int) -> None:
            self._port = port
            ready.set()

        def main() -> None:
            try:
                asyncio.run(self._main(on_ready))
            except BaseException as exc:  # reported to start() below
                failure.append(exc)
                ready.set()

        self._thread = threading.Thread(target=main, name="aibo-emulator", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            self._thread = None
            raise failure[0]
        log.info(
            "URBI emulator listening on %s:%d (%s, seed %d)",
            self.host,
            self._port,
            "lockstep" if self.lockstep else f"{self.speed:g}x real time",
            self.seed,
        )
        return self

    async def _main(self, on_ready: Callable[[int], None]) -> None:
        self._loop = asyncio.get_running_loop()
        self._core = _Core(self)
        await self._core.serve(
            self.host, self._requested_port if self._port is None else self._port, on_ready
        )

    def stop(self) -> None:
        """Close every connection and the listening socket, and end the thread."""
        if self._thread is None:
            return
        core, loop = self._core, self._loop
        if core is not None and loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # the loop may have ended on its own
                loop.call_soon_threadsafe(core.stopping.set)
        self._thread.join(timeout=10)
        self._thread, self._core, self._loop = None, None, None
        log.info("URBI emulator stopped")

    def restart(self) -> None:
        """Stop and start again on the same port with a fresh world, like a robot reboot."""
        port = self._port
        self.stop()
        self._port = port
        self.start()

    def __enter__(self) -> Emulator:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- properties and controls ------------------------------------------------------

    @property
    def port(self) -> int:
        """The port clients connect to. Raises :class:`~protocols.errors.WrongState` (a
        ``RuntimeError``) before :meth:`start`."""
        if self._port is None:
            raise WrongState("emulator not started: call start() or use it as a context manager")
        return self._port

    @property
    def address(self) -> tuple[str, int]:
        return (self.host, self.port)

    def _call(self, fn: Callable[[_Core], T], timeout: float | None = 30.0) -> T:
        """Run ``fn(core)`` in the emulator thread and return its result."""
        if self._loop is None or self._core is None:
            raise WrongState("emulator not started: call start() or use it as a context manager")
        core = self._core

        async def run() -> T:
            result = fn(core)
            if asyncio.isfuture(result):
                return await result
            return result

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(timeout)

    def advance(self, ms: float, timeout: float | None = 600.0) -> int:
        """Lockstep: run robot time ``ms`` further; returns the robot time (ms) after it.

        Raises :class:`~protocols.errors.WrongState` (a ``RuntimeError``) unless the emulator is
        started in lockstep, :class:`~protocols.errors.BadArgument` (a ``ValueError``) if ``ms``
        is not a finite number >= 0.
        """
        if not self.lockstep:
            raise WrongState("advance() needs Emulator(lockstep=True)")
        check_advance(ms)
        return self._call(lambda core: core.advance(ms), timeout)

    def drop_connections(self) -> int:
        """Cut every client connection at once (a lost Wi-Fi link); returns how many."""
        return self._call(lambda core: core.drop_connections())

    def with_world(self, fn: Callable[[Any], T], timeout: float | None = 30.0) -> T:
        """Run ``fn(world)`` in the emulator thread (for tests and tools; drivers never do).
        Raises ``TimeoutError`` if it has not run within ``timeout`` s."""
        return self._call(lambda core: fn(core.world), timeout)

    @property
    def time_ms(self) -> int:
        """Current robot time."""
        return self._call(lambda core: core.kernel.time_ms)

    def clock_reading(self) -> tuple[float, float]:
        """``(PC monotonic s, robot s)`` read together in the emulator's thread: the robot time
        the clock stands at (in real time: between the 32 ms steps the work cycles stamp with;
        in lockstep: the last cycle's). For clock-sync tests. Raises
        :class:`~protocols.errors.WrongState` (a ``RuntimeError``) before :meth:`start`."""

        def read(core: _Core) -> tuple[float, float]:
            now = time.monotonic()
            clock = core.clock
            if isinstance(clock, LockstepClock):
                return now, core.kernel.time_ms / 1000.0
            # The next cycle is due at robot time (cycles + 1) x 32 ms, delay() wall s from now.
            next_ms = (clock.cycles + 1) * CYCLE_MS
            return now, (next_ms - clock.delay() * clock.speed * 1000.0) / 1000.0

        return self._call(read)
