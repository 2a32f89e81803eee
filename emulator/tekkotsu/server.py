"""The handle that runs Tekkotsu's servers: :class:`TekkotsuEmulator`.

Two ways to run:

* on its own: a background thread with its own asyncio loop, its own seeded World and clock
  (real time, or lockstep moved by :meth:`TekkotsuEmulator.advance` or the emulator-only
  ``!set emulator.advance=MS`` on the ControllerGUI port);
* beside a started URBI emulator (``urbi=``, ``aibo emulator --firmware both``): on that
  emulator's loop and World, so both firmwares serve one robot. The URBI side steps the World
  (in real time, or in lockstep on URBI's ``emulator.advance``); the servers follow each step
  as a listener of :meth:`World.on_step <emulator.world.simulation.World.on_step>`.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket
import threading
from collections.abc import Callable, Iterable
from typing import Any, Protocol, TypeVar

from emulator.clock import CYCLE_MS, LockstepClock, RealTimeClock, check_advance, check_speed
from emulator.errors import ConfigError
from emulator.options import MAX_PORT_OFFSET
from emulator.tekkotsu.robot import BEHAVIOURS, TekkotsuRobot
from emulator.tekkotsu.servers import Hub, default_ports
from emulator.world.simulation import World, check_light, check_seed
from protocols.errors import WrongState
from protocols.tekkotsu.worldstate import LAYOUT_4, layout_for_version

__all__ = ["MAX_PORT_OFFSET", "TekkotsuEmulator", "WorldHost"]

log = logging.getLogger(__name__)

T = TypeVar("T")
_SLICE = 0.01  # wall s lockstep runs cycles between visits to the event loop (as URBI's)


class WorldHost(Protocol):
    """What the servers need of a URBI emulator to share its World: ``with_world(fn)`` runs
    ``fn(world)`` in the thread of the loop that steps it (``emulator.urbi.server.Emulator``)."""

    def with_world(self, fn: Callable[[Any], T]) -> T: ...


def _is_loopback(host: str) -> bool:
    try:
        infos = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except socket.gaierror:
        return False
    return bool(infos) and all(ipaddress.ip_address(i[4][0]).is_loopback for i in infos)


class TekkotsuEmulator:
    """Tekkotsu's servers for one emulated ERS-7 (see the module docstring).

    ``port_offset`` shifts every port of the robot's table (10011 RawCam, 10020 ControllerGUI,
    10031 WorldState, 10050 walk, 10052 head, 10053 e-stop, 10070 microphone, 10071 speaker) so
    that several emulators share a machine; ``free_ports=True`` instead takes any free port for
    each (tests; :attr:`ports` says which). ``layout`` is the WorldState layout (``"4.0"``, or
    ``"2005"`` as Pyro reads it). ``autostart`` starts every server's behaviour at boot
    (otherwise only the ControllerGUI listens until ``!select``; ``running`` names some).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a bad seed, light, speed,
    offset, layout or host before anything starts.
    """

    def __init__(
        self,
        seed: int = 0,
        light: str = "bright",
        host: str = "127.0.0.1",
        speed: float = 1.0,
        lockstep: bool = False,
        *,
        port_offset: int = 0,
        free_ports: bool = False,
        layout: str = LAYOUT_4,
        autostart: bool = False,
        running: Iterable[str] = (),
        urbi: WorldHost | None = None,
        allow_remote: bool = False,
    ) -> None:
        check_seed(seed)
        check_light(light)
        check_speed(speed)
        if isinstance(port_offset, bool) or not isinstance(port_offset, int):
            raise ConfigError(f"port_offset must be an integer, got {port_offset!r}")
        if not -10010 <= port_offset <= MAX_PORT_OFFSET:
            raise ConfigError(f"port_offset must be -10010..{MAX_PORT_OFFSET}, got {port_offset}")
        try:
            self.layout = layout_for_version(layout)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if not isinstance(host, str):
            raise ConfigError(f"host must be a string, got {host!r}")
        if not allow_remote and not _is_loopback(host):
            raise ConfigError(f"{host!r} is not a loopback address; pass allow_remote=True")
        self.running = tuple(BEHAVIOURS) if autostart else tuple(running)
        unknown = [name for name in self.running if name not in BEHAVIOURS]
        if unknown:
            raise ConfigError(f"unknown Tekkotsu behaviours {unknown}; see {list(BEHAVIOURS)}")
        self.seed, self.light, self.host = seed, light, host
        self.speed, self.lockstep, self.urbi = speed, lockstep, urbi
        self._ports = (
            dict.fromkeys(default_ports(), 0) if free_ports else default_ports(port_offset)
        )
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._hub: Hub | None = None
        self._world: World | None = None
        self._stopping: asyncio.Event | None = None
        self._clock: LockstepClock | None = None
        self._unhook: Callable[[], None] | None = None

    # -- life cycle -------------------------------------------------------------------------

    def start(self) -> TekkotsuEmulator:
        """Listen and (on its own) start the clock; returns once clients can connect.

        Raises :class:`~protocols.errors.WrongState` if already started and ``OSError`` if a
        port cannot be bound.
        """
        if self._loop is not None:
            raise WrongState("Tekkotsu emulator already started; stop() it first")
        if self.urbi is not None:
            self._attach(self.urbi)
        else:
            self._run_thread()
        log.info("Tekkotsu emulator on %s: %s", self.host, self.ports)
        return self

    def _attach(self, urbi: WorldHost) -> None:
        def setup(world: World) -> tuple[asyncio.AbstractEventLoop, Hub, Callable[[], None]]:
            loop = asyncio.get_running_loop()  # with_world runs fn inside the loop's thread
            hub = self._make_hub(world)
            hub.start()
            return loop, hub, world.on_step(hub.after_step)

        self._loop, self._hub, self._unhook = urbi.with_world(setup)

    def _make_hub(self, world: World) -> Hub:
        self._world = world
        robot = TekkotsuRobot(world, layout=self.layout, running=self.running)
        on_advance = self._advance_in_loop if self.lockstep and self.urbi is None else None
        return Hub(robot, self._ports, self.host, on_advance=on_advance)

    def _run_thread(self) -> None:
        ready = threading.Event()
        failure: list[BaseException] = []

        def main() -> None:
            try:
                asyncio.run(self._main(ready))
            except BaseException as exc:  # reported to start() below
                failure.append(exc)
            finally:
                ready.set()

        self._thread = threading.Thread(target=main, name="aibo-tekkotsu", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            self._thread.join()
            self._thread, self._loop = None, None
            raise failure[0]

    async def _main(self, ready: threading.Event) -> None:
        world = World(seed=self.seed, light=self.light)
        hub = self._make_hub(world)
        hub.start()
        self._stopping = asyncio.Event()
        self._loop, self._hub = asyncio.get_running_loop(), hub
        if self.lockstep:
            self._clock = LockstepClock()
            self._advances: asyncio.Queue[tuple[float, asyncio.Future | None]] = asyncio.Queue()
            driver = asyncio.get_running_loop().create_task(self._lockstep())
        else:
            driver = asyncio.get_running_loop().create_task(self._realtime())
        ready.set()
        try:
            await self._stopping.wait()
        finally:
            driver.cancel()
            hub.stop()
            await asyncio.sleep(0)

    def _cycle(self) -> None:
        assert self._world is not None and self._hub is not None
        self._world.step(CYCLE_MS)
        self._hub.after_step()

    async def _realtime(self) -> None:
        clock = RealTimeClock(self.speed)
        while True:
            for _ in range(clock.due()):
                self._cycle()
                clock.ran()
            await asyncio.sleep(clock.delay())

    async def _lockstep(self) -> None:
        clock, hub = self._clock, self._hub
        assert clock is not None and hub is not None
        now = asyncio.get_running_loop().time
        while True:
            ms, done = await self._advances.get()
            slice_end = now() + _SLICE
            for _ in range(clock.advance(ms)):
                await hub.drain()
                self._cycle()
                clock.ran()
                if now() >= slice_end:
                    await asyncio.sleep(0)  # let the sockets move
                    slice_end = now() + _SLICE
            if done is not None and not done.done():
                done.set_result(hub.robot.world.time_ms)

    def _advance_in_loop(self, ms: float) -> None:
        """``!set emulator.advance=MS`` (in the loop): queue an advance. The client knows it is
        done when the packets stamped at the new time arrive, as over URBI."""
        self._advances.put_nowait((check_advance(ms), None))

    def stop(self) -> None:
        """Close every connection and listening socket (and end the thread, on its own)."""
        loop, hub = self._loop, self._hub
        if loop is None:
            return
        if self.urbi is not None and hub is not None:
            with contextlib.suppress(RuntimeError, WrongState):  # URBI may have stopped first
                self._call(lambda: self._detach(hub))
        elif self._stopping is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            self._thread.join(timeout=10)
        self._thread = self._loop = self._hub = self._world = self._stopping = None
        log.info("Tekkotsu emulator stopped")

    def _detach(self, hub: Hub) -> None:
        """Beside URBI (in its loop): stop following the World's steps, close the servers."""
        if self._unhook is not None:
            self._unhook()
            self._unhook = None
        hub.stop()

    def __enter__(self) -> TekkotsuEmulator:
        return self.start() if self._loop is None else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- properties and controls --------------------------------------------------------------

    @property
    def ports(self) -> dict[str, int]:
        """Port-table name -> the port served (``"world_state"``, ``"rawcam"``...)."""
        return self._hub.ports if self._hub is not None else dict(self._ports)

    def port(self, name: str) -> int:
        """The port of one server. Raises ``KeyError`` for a name it does not serve."""
        return self.ports[name]

    def _call(self, fn: Callable[[], T], timeout: float | None = 30.0) -> T:
        if self._loop is None:
            raise WrongState("Tekkotsu emulator not started")

        async def run() -> T:
            result = fn()
            if asyncio.isfuture(result):
                return await result
            return result

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result(timeout)

    def advance(self, ms: float, timeout: float | None = 600.0) -> int:
        """Lockstep, on its own: run robot time ``ms`` further; returns the robot time after it.

        Raises :class:`~protocols.errors.WrongState` unless started on its own in lockstep
        (beside URBI, URBI's ``advance`` moves the World) and
        :class:`~protocols.errors.BadArgument` for a bad ``ms``.
        """
        if not self.lockstep or self.urbi is not None:
            raise WrongState("advance() needs TekkotsuEmulator(lockstep=True) on its own")
        check_advance(ms)

        def queue() -> asyncio.Future:
            future = asyncio.get_running_loop().create_future()
            self._advances.put_nowait((ms, future))
            return future

        return self._call(queue, timeout)

    def with_world(self, fn: Callable[[World], T], timeout: float | None = 30.0) -> T:
        """Run ``fn(world)`` in the servers' thread (tests and tools). Raises ``TimeoutError``
        if it has not run within ``timeout`` s."""
        return self._call(lambda: fn(self._world), timeout)  # type: ignore[arg-type]

    def with_robot(self, fn: Callable[[TekkotsuRobot], T]) -> T:
        """Run ``fn(robot)`` (the Tekkotsu state) in the servers' thread (tests and tools)."""
        return self._call(lambda: fn(self._hub.robot))  # type: ignore[union-attr]

    @property
    def time_ms(self) -> int:
        return self.with_world(lambda world: world.time_ms)
