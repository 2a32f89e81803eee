"""Tekkotsu's network servers on asyncio: one class per port, all over one :class:`Hub`.

Every server serves one client at a time. While it has one it does not listen (a second
client's connect is refused, as on the robot, whose socket is the connection), and it listens
again once the client has left (2.8b); the walk server instead stops its behaviour when a client
that sent a command leaves, so its port stays closed until ``!select`` starts it again. A
server listens only while its behaviour runs; the ControllerGUI always does.

All bytes are :mod:`protocols.tekkotsu`'s encoders' and decoders'; what the bytes do to the
robot is :class:`~emulator.tekkotsu.robot.TekkotsuRobot`'s. Everything runs in the loop's one
thread; :meth:`Hub.after_step` is called after each 32 ms step of the World.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Callable

from emulator.tekkotsu.robot import (
    BEHAVIOURS,
    ESTOP,
    HEAD,
    MICROPHONE,
    RAWCAM,
    SPEAKER,
    WALK,
    WORLD_STATE,
    TekkotsuRobot,
)
from protocols.errors import AiboError, ProtocolError
from protocols.tekkotsu import ports as tek_ports
from protocols.tekkotsu.commands import (
    EStopRequestDecoder,
    EStopState,
    HeadDecoder,
    WalkDecoder,
    encode_estop,
)
from protocols.tekkotsu.gui import (
    GuiCommand,
    GuiCommandDecoder,
    Hello,
    MenuItem,
    Refresh,
    StackDump,
    encode_gui,
    parse_set,
)
from protocols.tekkotsu.image import CONNECTION_REQUEST, MAX_UDP_PACKET, encode_image
from protocols.tekkotsu.sound import SpeakerDecoder, encode_sound
from protocols.tekkotsu.worldstate import encode_world_state

__all__ = ["GUI_TITLE", "STREAM_BUFFER_MAX", "Hub", "default_ports"]

log = logging.getLogger(__name__)

#: Bytes a stream may have waiting in its socket's user-space buffer before a real-time
#: packet is dropped (a slow client gets fresh packets, not a growing delay).
STREAM_BUFFER_MAX = 256 * 1024
GUI_TITLE = "TekkotsuMon"
_DRAIN_TIMEOUT = 10.0  # s a lockstep cycle waits for a slow reader before it drops packets
_READ = 1 << 16
_DESCRIPTIONS = {
    WALK: "walk: 5-byte commands, 3 s watchdog",
    HEAD: "head: 5-byte commands",
    ESTOP: "e-stop: start, stop, refresh lines",
    WORLD_STATE: "joints, sensors, buttons every 32 ms",
    RAWCAM: "camera images, TCP or UDP",
    MICROPHONE: "16 kHz stereo PCM every 32 ms",
    SPEAKER: "PCM frames to the loudspeaker",
}


class _TcpServer:
    """One TCP port that serves one client at a time (see the module docstring)."""

    name = ""  # the port-table name

    def __init__(self, hub: Hub, port: int) -> None:
        self.hub, self.robot = hub, hub.robot
        self.port = port  # 0: any free port, fixed at the first bind and kept for re-listening
        self.writer: asyncio.StreamWriter | None = None
        self.dropped = 0
        self._task: asyncio.Task | None = None
        self._listener: socket.socket | None = None

    @property
    def running(self) -> bool:
        return self._task is not None

    def start(self) -> None:
        """Listen (now: an ``OSError`` if the port cannot be bound) and serve in a task."""
        if self._task is None:
            self._listener = self._listen()
            self._task = asyncio.get_running_loop().create_task(self._run())

    def stop(self) -> None:
        """Close the client's connection and the listening socket."""
        task, self._task = self._task, None
        if task is not None and task is not asyncio.current_task():
            task.cancel()
        if self._listener is not None:  # a task cancelled before it ran has not closed it
            self._listener.close()
            self._listener = None

    def _listen(self) -> socket.socket:
        family = socket.getaddrinfo(self.hub.host, self.port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((self.hub.host, self.port))
            sock.listen(1)
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self.port = sock.getsockname()[1]
        return sock

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            while self._listener is not None:
                try:
                    conn, peer = await loop.sock_accept(self._listener)
                finally:
                    if self._listener is not None:
                        self._listener.close()
                        self._listener = None
                log.info("tekkotsu %s: client %s connected", self.name, peer)
                if not await self._session(conn):
                    break
                log.info("tekkotsu %s: client left; listening again", self.name)
                self._listener = self._listen()
        except asyncio.CancelledError:
            raise
        except Exception:  # a server that fails must not take the others down
            log.exception("tekkotsu %s server failed", self.name)
        finally:
            if self._task is asyncio.current_task():
                self._task = None

    async def _session(self, conn: socket.socket) -> bool:
        """Serve one client; returns whether to listen again."""
        # asyncio turns Nagle off only on sockets made with proto=IPPROTO_TCP, which these
        # (socket(family, SOCK_STREAM)) are not. With Nagle on, a camera packet could wait for
        # the client's delayed ACK (~40 ms of wall time, a dozen lockstep cycles, at random): a
        # lockstep run was not reproducible. Link delays are the emulator's to model, not the
        # host TCP stack's.
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        reader, writer = await asyncio.open_connection(sock=conn)
        self.writer = writer
        try:
            self.connected()
            while data := await reader.read(_READ):
                self.received(data)
        except ConnectionError:
            pass
        finally:
            self.writer = None
            writer.close()
        return self.disconnected()

    # hooks
    def connected(self) -> None:
        """A client has connected."""

    def received(self, data: bytes) -> None:
        """Bytes from the client (by default ignored, as the robot's output-only servers)."""

    def disconnected(self) -> bool:
        """The client has left; returns whether to listen again."""
        return True

    def cycle(self) -> None:
        """After each step of the World."""

    def send(self, data: bytes, *, realtime: bool = True) -> bool:
        """Write to the client; a real-time packet is dropped when the client is too slow."""
        writer = self.writer
        if writer is None or writer.is_closing():
            return False
        if realtime and writer.transport.get_write_buffer_size() > self.hub.buffer_max:
            self.dropped += 1
            if self.dropped == 1:
                log.warning("tekkotsu %s: client reads too slowly; dropping packets", self.name)
            return False
        writer.write(data)
        return True

    def _decode(self, decoder, data: bytes, handle: Callable) -> None:
        decoder.feed(data)
        while True:
            try:
                message = decoder.next_message()
            except ProtocolError as exc:
                log.warning("tekkotsu %s: bad input skipped: %s", self.name, exc)
                continue
            if message is None:
                return
            try:
                handle(message)
            except (AiboError, ValueError) as exc:  # a bad value: the robot ignores the line
                log.warning("tekkotsu %s: %s", self.name, exc)


class _WorldStateServer(_TcpServer):
    name = "world_state"

    def __init__(self, hub: Hub, port: int) -> None:
        super().__init__(hub, port)
        self.interval = 0  # main.worldState_interval (ms; 0: every sensor update)
        self._last_ms: int | None = None

    def cycle(self) -> None:
        if self.writer is None:
            return
        now = self.robot.world.time_ms
        if self.interval and self._last_ms is not None and now - self._last_ms < self.interval:
            return
        self._last_ms = now
        self.send(encode_world_state(self.robot.world_state()))


class _MicServer(_TcpServer):
    name = "microphone"

    def cycle(self) -> None:
        if self.writer is not None:
            self.send(encode_sound(self.robot.mic_frame()))


class _SpeakerServer(_TcpServer):
    name = "speaker"

    def connected(self) -> None:
        self.decoder = SpeakerDecoder()

    def received(self, data: bytes) -> None:
        self._decode(self.decoder, data, lambda f: self.robot.play(f.data, f.rate, f.bits))


class _HeadServer(_TcpServer):
    name = "head"

    def connected(self) -> None:
        self.decoder = HeadDecoder()

    def received(self, data: bytes) -> None:
        self._decode(self.decoder, data, self.robot.head)


class _WalkServer(_TcpServer):
    name = "walk"

    def connected(self) -> None:
        self.decoder = WalkDecoder()
        self.commanded = False

    def received(self, data: bytes) -> None:
        self._decode(self.decoder, data, self._command)

    def _command(self, command) -> None:
        self.commanded = True
        self.robot.walk(command)

    def disconnected(self) -> bool:
        if not self.commanded:
            return True
        log.info("tekkotsu walk: its client has gone; the walk stops until selected again")
        self.hub.set_running(WALK, False)
        return False


class _EStopServer(_TcpServer):
    name = "estop"

    def connected(self) -> None:
        self.decoder = EStopRequestDecoder()

    def received(self, data: bytes) -> None:
        self._decode(self.decoder, data, self._request)

    def _request(self, request) -> None:
        if request.request == "refresh":
            self.announce()
        else:
            self.hub.set_estop(request.request == "stop")

    def announce(self) -> None:
        self.send(encode_estop(EStopState(self.robot.estopped)), realtime=False)


class _CameraDatagrams(asyncio.DatagramProtocol):
    """RawCam's UDP side: ``connection request`` names the peer, and the first datagram it
    gets back is already an image. UDP cannot tell that a peer has gone, so the latest request
    takes the stream over [INF]."""

    def __init__(self, server: _RawCamServer) -> None:
        self.server = server
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]  # asyncio's is not a subclass

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        if CONNECTION_REQUEST not in data:
            return
        if addr != self.peer:
            log.info("tekkotsu rawcam: UDP client %s", addr)
        self.peer = addr
        try:
            self.send(self.server.packet())
        except Exception:
            log.exception("tekkotsu rawcam: cannot answer a connection request")

    def send(self, data: bytes) -> None:
        if self.transport is None or self.peer is None:
            return
        if len(data) > MAX_UDP_PACKET:
            self.server.dropped += 1
            log.warning("tekkotsu rawcam: a %d-byte image does not fit a datagram", len(data))
            return
        self.transport.sendto(data, self.peer)

    def error_received(self, exc: Exception) -> None:
        log.info("tekkotsu rawcam: UDP peer gone (%s)", exc)
        self.peer = None


class _RawCamServer(_TcpServer):
    name = "rawcam"

    def __init__(self, hub: Hub, port: int) -> None:
        super().__init__(hub, port)
        self.udp: _CameraDatagrams | None = None

    def start(self) -> None:
        if self._task is not None:
            return
        super().start()
        loop = asyncio.get_running_loop()
        family = socket.getaddrinfo(self.hub.host, self.port, type=socket.SOCK_DGRAM)[0][0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((self.hub.host, self.port))  # the TCP port's number
        except OSError:
            sock.close()
            super().stop()
            raise
        udp = self.udp = _CameraDatagrams(self)
        self._udp_sock = sock
        self._udp_task = loop.create_task(loop.create_datagram_endpoint(lambda: udp, sock=sock))

    def stop(self) -> None:
        super().stop()
        udp, self.udp = self.udp, None
        if udp is None:
            return
        if udp.transport is not None:
            udp.transport.close()
        else:  # the endpoint is not made yet
            self._udp_task.cancel()
            self._udp_sock.close()

    def packet(self) -> bytes:
        return encode_image(self.robot.image())

    def cycle(self) -> None:
        udp = self.udp if self.udp is not None and self.udp.peer is not None else None
        if (self.writer is None and udp is None) or not self.robot.camera_due():
            return
        data = self.packet()
        self.send(data)
        if udp is not None:
            udp.send(data)


class _GuiServer(_TcpServer):
    """The ControllerGUI: a one-level menu of the servers' behaviours, and ``!set``."""

    name = "controller_gui"

    def connected(self) -> None:
        self.decoder = GuiCommandDecoder()

    def received(self, data: bytes) -> None:
        self._decode(self.decoder, data, self._command)

    def menu(self) -> Refresh:
        return Refresh(
            GUI_TITLE,
            tuple(
                MenuItem(
                    name,
                    description=(
                        f"{_DESCRIPTIONS[name]} (port {self.hub.ports[BEHAVIOURS[name]]}); "
                        + ("running" if name in self.robot.running else "stopped"),
                    ),
                )
                for name in BEHAVIOURS
            ),
        )

    def _reply(self, message) -> None:
        self.send(encode_gui(message), realtime=False)

    def _command(self, command: GuiCommand) -> None:
        verb, argument = command.verb, command.argument
        if verb in ("refresh", "reset"):
            self._reply(self.menu())
        elif verb == "select":
            self._select(argument or "")
            self._reply(self.menu())
        elif verb == "set":
            self.hub.set(*parse_set(command))
        elif verb == "hello":
            self._reply(Hello(1))  # [INF] the count of the reference's "hello\n<count>\n"
        elif verb == "dump_stack":
            self._reply(StackDump((GUI_TITLE,)))
        elif verb == "msg":
            log.info("tekkotsu gui: !msg %s", argument)
        else:
            log.debug("tekkotsu gui: !%s ignored (one flat menu)", verb)

    def _select(self, argument: str) -> None:
        """``"name"`` toggles a behaviour, ``"-name"`` starts it, ``"#name"`` stops it."""
        name = argument.strip().strip('"')
        want: bool | None = None
        if name[:1] in ("-", "#"):
            want, name = name[0] == "-", name[1:]
        if name not in BEHAVIOURS:
            log.warning("tekkotsu gui: no menu item %r", name)
            return
        self.hub.set_running(name, (name not in self.robot.running) if want is None else want)


class Hub:
    """The servers of one emulated robot, over its :class:`TekkotsuRobot`, in one event loop.

    ``ports`` maps every port-table name the emulator serves to its number (0: any free port;
    :attr:`ports` holds the numbers in use once started). ``on_advance(ms)`` runs the
    emulator-only ``!set emulator.advance=MS`` (lockstep; None: not offered).
    """

    SERVERS = (
        _GuiServer,
        _WorldStateServer,
        _RawCamServer,
        _WalkServer,
        _HeadServer,
        _EStopServer,
        _MicServer,
        _SpeakerServer,
    )

    def __init__(
        self,
        robot: TekkotsuRobot,
        ports: dict[str, int],
        host: str = "127.0.0.1",
        *,
        on_advance: Callable[[float], None] | None = None,
        buffer_max: int = STREAM_BUFFER_MAX,
    ) -> None:
        self.robot, self.host, self.on_advance = robot, host, on_advance
        self.buffer_max = buffer_max
        self.servers = {cls.name: cls(self, ports[cls.name]) for cls in self.SERVERS}
        self._by_behaviour = {b: self.servers[p] for b, p in BEHAVIOURS.items()}

    @property
    def ports(self) -> dict[str, int]:
        return {name: server.port for name, server in self.servers.items()}

    def start(self) -> None:
        """Listen on the GUI port and the ports of the running behaviours (in the loop).

        Raises ``OSError`` if a port cannot be bound (then nothing listens)."""
        try:
            self.servers["controller_gui"].start()
            for name in sorted(self.robot.running):
                self._by_behaviour[name].start()
        except OSError:
            self.stop()
            raise
        # Every port number now fixed, so the ones still closed keep theirs (0 = any free one).
        for server in self.servers.values():
            if not server.port:
                probe = server._listen()
                probe.close()
        log.info("tekkotsu servers on %s: %s", self.host, self.ports)

    def stop(self) -> None:
        for server in self.servers.values():
            server.stop()

    def after_step(self) -> None:
        """After each step of the World: the robot's timers, then every stream's packet."""
        try:
            self.robot.after_step()
            for server in self.servers.values():
                if server.writer is not None or isinstance(server, _RawCamServer):
                    server.cycle()
        except Exception:  # the World's stepper (maybe the URBI kernel) must go on
            log.exception("tekkotsu servers failed after a step")

    async def drain(self) -> None:
        """Lockstep: wait until every client has read what it was sent (then no packet of the
        next cycle is dropped), at most _DRAIN_TIMEOUT s each."""
        for server in self.servers.values():
            writer = server.writer
            if writer is None or writer.transport.get_write_buffer_size() <= self.buffer_max // 2:
                continue
            with contextlib.suppress(ConnectionError, asyncio.TimeoutError):
                await asyncio.wait_for(writer.drain(), _DRAIN_TIMEOUT)

    # -- what the GUI and the e-stop port change -----------------------------------------------

    def set_running(self, behaviour: str, on: bool) -> None:
        """Start or stop a behaviour and its server. Raises ``OSError`` if its port cannot be
        bound."""
        server = self._by_behaviour[behaviour]
        if on:
            self.robot.start(behaviour)
            server.start()
        else:
            self.robot.stop(behaviour)
            server.stop()

    def set_estop(self, stopped: bool) -> None:
        if self.robot.set_estop(stopped):
            estop = self.servers["estop"]
            assert isinstance(estop, _EStopServer)
            estop.announce()

    def set(self, key: str, value: str) -> None:
        """A ``!set section.key=value``. Raises the robot's errors for a bad value."""
        cam = self.robot.cam
        if key == "vision.rawcam_interval":  # the key of older versions, as PYRO sends it
            cam.set("interval", value)
        elif key.startswith("vision.rawcam."):
            cam.set(key.removeprefix("vision.rawcam."), value)
        elif key == "main.worldState_interval":
            server = self.servers["world_state"]
            assert isinstance(server, _WorldStateServer)
            server.interval = int(value)
        elif key == "emulator.advance" and self.on_advance is not None:
            self.on_advance(float(value))
        else:
            log.info("tekkotsu gui: setting %s ignored", key)


def default_ports(offset: int = 0) -> dict[str, int]:
    """The robot's port numbers (``protocols.tekkotsu.ports``) shifted by ``offset``."""
    return {cls.name: tek_ports.port(cls.name).number + offset for cls in Hub.SERVERS}
