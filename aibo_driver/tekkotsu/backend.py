"""The Tekkotsu backend's I/O: one TCP socket per Tekkotsu server, one reader thread for all.

All protocol logic lives in :mod:`aibo_driver.tekkotsu.session` (sans-I/O) and every unit
conversion in :mod:`aibo_driver.tekkotsu.units`; this module moves bytes. A
:class:`TekkotsuConnection` offers what :class:`~aibo_driver.robot.Robot` asks of a connection
(the URBI one's methods), so ``tekkotsu://`` robots get the Robot's safety rules, stale-link
checks, clock and reconnects unchanged.

Connecting: the ControllerGUI (10020) first; its menu refresh is the banner. Each behaviour is
then started with ``!select "-name"`` (its server listens once the reply comes) and its port
connected: WorldState 10031, RawCam 10011 (TCP), microphone 10070, walk 10050, head 10052,
e-stop 10053 and speaker 10071. A Tekkotsu server takes one client at a time, so a second
driver on the same robot is refused (:class:`~aibo_driver.errors.LinkLost`).

What Tekkotsu does not do as URBI does, and how the connection makes up for it:

* A walk command has no duration: the robot walks until told otherwise, or 3 s after the last
  command (its watchdog). The connection keeps the Robot's bounded walk: it re-sends the walk
  every :data:`HEARTBEAT` s of robot time while the bound lasts (the watchdog's heartbeat) and
  stops the robot when the bound runs out. In lockstep it does both between advances, cutting a
  long advance into pieces of at most :data:`HEARTBEAT` s.
* There is no ping: :meth:`TekkotsuConnection.ping` is a ControllerGUI ``!hello`` round trip;
  its robot time is the newest WorldState stamp (a little early, which the clock's causal bound
  from the streams corrects).
* Lockstep (an emulator's ``!set emulator.advance=MS``) has no reply: an advance is done once the
  WorldState packets and microphone frames of its cycles are in, and what the other sockets hold
  by then is read too.
* Only the head joints move (the head server), no LED can be set, and the e-stop is the motors'
  switch: ``motors_on`` sends ``start``, ``motors_off`` and ``estop`` send ``stop``.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import selectors
import socket
import threading
import time
from collections.abc import Callable

import numpy as np

from aibo_driver.errors import (
    AiboError,
    InvalidCommand,
    LinkLost,
    ProtocolVersionError,
    Timeout,
    Unsupported,
)
from aibo_driver.safety import MotionAction
from aibo_driver.tekkotsu import units
from aibo_driver.tekkotsu.session import (
    CAMERA,
    ESTOP,
    GUI,
    MICROPHONE,
    WORLD_STATE,
    GuiReply,
    RobotEStop,
    TekkotsuSession,
)
from aibo_driver.url import TEKKOTSU_PORT, RobotUrl
from protocols import ers7
from protocols.tekkotsu import ports as tek_ports
from protocols.tekkotsu.gui import Hello, Refresh

__all__ = [
    "BEHAVIOURS",
    "HEARTBEAT",
    "SERVERS",
    "TekkotsuBackend",
    "TekkotsuConnection",
    "default_ports",
]

log = logging.getLogger(__name__)

#: Robot seconds between two sends of a running walk: well inside the robot's 3 s watchdog.
HEARTBEAT = 0.5
WALK, HEAD, SPEAKER = "walk", "head", "speaker"
#: Port-table name -> the ControllerGUI behaviour that runs its server (Tekkotsu's menu names).
BEHAVIOURS: dict[str, str] = {
    WORLD_STATE: "World State Serializer",
    MICROPHONE: "Microphone Server",
    WALK: "Walk Remote Control",
    HEAD: "Head Remote Control",
    ESTOP: "EStop Remote Control",
    SPEAKER: "Speaker Server",
    CAMERA: "Raw Cam Server",
}
#: Every server the driver connects to (the ControllerGUI and the behaviours' ports).
SERVERS = (GUI, *BEHAVIOURS)
_RECV_BYTES = 1 << 18
_CYCLE_MS = ers7.TIMING.cycle_ms
_RELISTEN = 1.0  # s a refused server is tried again for (it may be about to listen again)
_DRAIN_ROUNDS = 64  # at most this many non-blocking reads end a lockstep advance


def default_ports(gui_port: int = TEKKOTSU_PORT) -> dict[str, int]:
    """The ports of :data:`SERVERS`, shifted as the ControllerGUI's is from its default."""
    offset = gui_port - tek_ports.CONTROLLER_GUI
    return {name: tek_ports.port(name).number + offset for name in SERVERS}


class _Ping:
    """A ``!hello`` waiting for its ``hello``: ``message`` becomes the robot time (s) then."""

    __slots__ = ("done", "message", "received", "sent")

    def __init__(self) -> None:
        self.done = threading.Event()
        self.sent = time.monotonic()
        self.received = 0.0
        self.message: float | None = None


class _Advance:
    """A lockstep advance waiting for its cycles' WorldState packets and microphone frames."""

    __slots__ = ("done", "failed", "mic", "sensors")

    def __init__(self, sensors: int, mic: int | None) -> None:
        self.sensors, self.mic = sensors, mic
        self.done = threading.Event()
        self.failed = False


class TekkotsuConnection:
    """The sockets to one Tekkotsu robot (see the module docstring).

    ``on_event(event)`` is called in the reader thread for every stream event (sensor and
    camera frames, audio, battery, faults, the banner); ``on_down(reason)`` once when a socket
    drops without :meth:`close` being called. ``ports`` maps :data:`SERVERS` to port numbers.
    """

    def __init__(
        self,
        url: RobotUrl,
        host: str,
        ports: dict[str, int],
        on_event: Callable[[object], None],
        on_down: Callable[[str], None],
        rate: float = 1.0,
    ) -> None:
        self.url = url.text
        self.host, self.ports, self.rate = host, dict(ports), rate
        self.lockstep = url.lockstep
        self.camera = url.camera
        self.session = TekkotsuSession(url.layout, url.lockstep)
        self._settings = (url.camera, url.resolution, url.fps)
        self._on_event, self._on_down = on_event, on_down
        self._socks: dict[str, socket.socket] = {}
        self._selector = selectors.DefaultSelector()
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()  # pings, the advance, the walk state
        self._pings: collections.deque[_Ping] = collections.deque()
        self._first_packet = threading.Event()
        self._advance: _Advance | None = None
        self._reader: threading.Thread | None = None
        self._closing = False
        self.alive = False
        self.bytes_received = 0
        self.messages = 0
        self.last_rx = 0.0
        # The walk the Robot asked for: fractions, its bound and the last send (robot time in
        # lockstep, PC time otherwise); _walking False once stopped.
        self._walking = False
        self._walk = (0.0, 0.0)
        self._walk_until = 0.0
        self._walk_sent = 0.0
        self._carry_ms = 0.0  # lockstep: ms asked for but short of a whole cycle

    # ---- lifecycle

    def open(self, timeout: float = 5.0) -> None:
        """Connect the ControllerGUI, start each behaviour and connect its port, then start the
        reader. Raises :class:`~aibo_driver.errors.LinkLost` if a server cannot be reached and
        :class:`~aibo_driver.errors.ProtocolVersionError` if the ControllerGUI does not answer
        as Tekkotsu's does within ``timeout`` s."""
        deadline = time.monotonic() + timeout
        try:
            gui = self._connect(GUI, timeout)
            self._send_on(GUI, self.session.gui("refresh"))
            self._await_refresh(gui, deadline)
            names = [n for n in BEHAVIOURS if n != CAMERA or self.camera != "off"]
            if self.camera != "off":
                self._send_on(GUI, self.session.camera_settings(*self._settings))
            for name in names:
                self._send_on(GUI, self.session.start_behaviour(BEHAVIOURS[name]))
                self._await_refresh(gui, deadline)
                self._connect(name, max(0.1, deadline - time.monotonic()))
            self._send_on(ESTOP, self.session.estop_request("refresh"))
        except BaseException:
            self._close_sockets()
            raise
        self.alive = True
        self.last_rx = time.monotonic()
        self._reader = threading.Thread(
            target=self._read_loop, name="aibo-tekkotsu-reader", daemon=True
        )
        self._reader.start()
        log.info("connected to %s (Tekkotsu: %s)", self.url, self.ports)

    def _connect(self, name: str, timeout: float) -> socket.socket:
        """Connect one server. A refused connection is tried again for up to
        :data:`_RELISTEN` s: a Tekkotsu server listens again only once its last client has
        gone, which may be a moment after that client (this driver's last connection) closed."""
        port = self.ports[name]
        until = time.monotonic() + min(timeout, _RELISTEN)
        while True:
            try:
                sock = socket.create_connection((self.host, port), timeout=timeout)
                break
            except ConnectionRefusedError as err:
                if time.monotonic() < until:
                    time.sleep(0.02)
                    continue
                error: OSError = err
            except OSError as err:
                error = err
            raise LinkLost(
                self.url, f"cannot connect to {name} on port {port}: {error}", reconnecting=False
            )
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(5.0)  # bounds sendall on a wedged link
        self._socks[name] = sock
        return sock

    def _await_refresh(self, gui: socket.socket, deadline: float) -> None:
        """Before the reader runs: read the ControllerGUI until its next menu refresh."""
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ProtocolVersionError(self.url, "no ControllerGUI menu (is it Tekkotsu?)")
            gui.settimeout(left)
            try:
                data = gui.recv(_RECV_BYTES)
            except TimeoutError:
                continue
            except OSError as err:
                raise LinkLost(self.url, f"ControllerGUI: {err}", reconnecting=False) from None
            finally:
                gui.settimeout(5.0)
            if not data:
                raise LinkLost(self.url, "the ControllerGUI closed", reconnecting=False)
            self.bytes_received += len(data)
            found = False
            for event in self.session.feed(GUI, data, time.monotonic()):
                if isinstance(event, GuiReply):
                    found = found or isinstance(event.message, Refresh)
                else:
                    self._deliver(event)
            if found:
                return

    def close(self) -> None:
        """Close every socket (idempotent); pending pings and an advance fail."""
        self._closing = True
        for sock in list(self._socks.values()):  # wakes the reader: its sockets read EOF
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self._close_sockets()
        self._fail_pending()
        self.alive = False

    def _close_sockets(self) -> None:
        socks, self._socks = self._socks, {}
        for sock in socks.values():
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()

    # ---- output

    def _send_on(self, name: str, data: bytes) -> None:
        sock = self._socks.get(name)
        if sock is None:
            raise LinkLost(self.url, f"not connected to {name}")
        try:
            with self._send_lock:
                sock.sendall(data)
        except OSError as err:
            self._down(f"send to {name} failed: {err}")
            raise LinkLost(self.url, f"send to {name} failed: {err}") from None

    def send(self, name: str, data: bytes) -> None:
        """Send bytes to one server; :class:`LinkLost` if the link is down."""
        if not self.alive:
            raise LinkLost(self.url, "not connected")
        self._send_on(name, data)

    # ---- the reader

    def _read_loop(self) -> None:
        sel = self._selector
        for name, sock in self._socks.items():
            sel.register(sock, selectors.EVENT_READ, name)
        reason = "closed by the robot"
        try:
            while not self._closing:
                ready = sel.select(self._wait())
                if self._closing:
                    break
                for key, _ in ready:
                    if not self._read(key.data, key.fileobj):  # type: ignore[arg-type]
                        raise _Closed(f"{key.data} closed by the robot")
                self._check_advance()
                if not self.lockstep:
                    self._heartbeat()
        except _Closed as closed:
            reason = str(closed)
        except OSError as err:
            reason = f"receive failed: {err}"
        except Exception:  # a bug must not leave the Robot believing the link is fine
            log.exception("Tekkotsu reader thread crashed")
            reason = "reader thread crashed (see the log)"
        finally:
            sel.close()
        self._down(reason)

    def _read(self, name: str, sock: socket.socket) -> bool:
        """Read what one socket holds; False once it has closed."""
        try:
            data = sock.recv(_RECV_BYTES)
        except (BlockingIOError, TimeoutError):
            return True
        if not data:
            return False
        now = time.monotonic()
        self.last_rx = now
        self.bytes_received += len(data)
        if name not in (WORLD_STATE, CAMERA, MICROPHONE, GUI, ESTOP):
            return True  # a command server says nothing; only its closing matters
        for event in self.session.feed(name, data, now):
            self.messages += 1
            if name == WORLD_STATE and not self._first_packet.is_set():
                self._first_packet.set()
            if isinstance(event, GuiReply):
                self._gui_reply(event.message, now)
            elif isinstance(event, RobotEStop):
                log.info("robot e-stop %s", "engaged" if event.stopped else "released")
            else:
                self._deliver(event)
        return True

    def _deliver(self, event: object) -> None:
        try:
            self._on_event(event)
        except Exception:
            log.exception("stream event handler failed for %r", type(event).__name__)

    def _gui_reply(self, message: object, now: float) -> None:
        if isinstance(message, Hello):
            with self._lock:
                ping = self._pings.popleft() if self._pings else None
            if ping is not None:
                ping.received = now
                ping.message = self.session.latest_time if self.session.sensor_packets else math.nan
                ping.done.set()

    def _down(self, reason: str) -> None:
        was_alive, self.alive = self.alive, False
        self._fail_pending()
        if was_alive and not self._closing:
            log.warning("link to %s down: %s", self.url, reason)
            self._on_down(reason)

    def _fail_pending(self) -> None:
        with self._lock:
            pings, self._pings = list(self._pings), collections.deque()
            advance, self._advance = self._advance, None
        for ping in pings:
            ping.done.set()  # message stays None: the waiter raises LinkLost
        if advance is not None:
            advance.failed = True
            advance.done.set()

    # ---- ping

    def submit_ping(self) -> _Ping:
        """Send ``!hello``; the returned ping is done when ``hello`` comes back."""
        ping = _Ping()
        with self._lock:
            self._pings.append(ping)
        try:
            self.send(GUI, self.session.gui("hello"))
        except LinkLost:
            with self._lock:
                if ping in self._pings:
                    self._pings.remove(ping)
            raise
        return ping

    def ping(self, timeout: float = 2.0) -> tuple[float, float, float]:
        """One ``!hello`` round trip: (PC send time, robot time or NaN, PC receive time).
        Raises :class:`Timeout` or :class:`LinkLost`."""
        ping = self.submit_ping()
        if not ping.done.wait(timeout):
            with self._lock:
                if ping in self._pings:
                    self._pings.remove(ping)
            raise Timeout("ping (!hello)", timeout, self.url)
        if ping.message is None:
            raise LinkLost(self.url, "link dropped while waiting for a ping")
        return ping.sent, ping.message, ping.received

    @staticmethod
    def pong_time(message: float | None) -> float:
        """The robot time (s) of a done ping. Raises :class:`Unsupported` before the first
        WorldState packet (then there is no robot time yet)."""
        if message is None or not math.isfinite(message):
            raise Unsupported("no robot time yet: no WorldState packet has arrived")
        return message

    def read(self, device: str, timeout: float = 2.0) -> float:
        """``device`` in SI from the newest WorldState packet (Tekkotsu's state of the robot:
        at most a cycle old in real time, the current cycle's in lockstep), waiting up to
        ``timeout`` s for the first one.

        Raises :class:`~aibo_driver.errors.InvalidCommand` for a device the ERS-7 lacks,
        :class:`Unsupported` for one the packet does not carry and :class:`Timeout` if no
        packet came.
        """
        if not self._first_packet.wait(timeout) or self.session.packet is None:
            raise Timeout("the first WorldState packet", timeout, self.url)
        packet = self.session.packet
        try:
            return units.device_value(packet, device)
        except KeyError as err:
            raise InvalidCommand(err.args[0]) from None
        except LookupError as err:
            raise Unsupported(str(err)) from None

    def request(self, expr: str, timeout: float = 2.0) -> object:
        """Raw URBI: raises :class:`Unsupported` (a Tekkotsu robot speaks no URBI)."""
        raise Unsupported(f"{self.url} runs Tekkotsu: raw URBI expressions need an URBI robot")

    # ---- commands (SI values already clamped by safety; units makes the -1..1 values)

    @staticmethod
    def quantize_walk(forward: float, turn: float) -> tuple[float, float]:
        """The (forward, turn) Tekkotsu's walk realises for a request."""
        return units.walk_fractions(forward, turn)[2:]

    def _clock(self) -> float:
        """The walk's clock: robot time in lockstep, PC time scaled by the rate otherwise."""
        return self.session.latest_time if self.lockstep else time.monotonic() * self.rate

    def walk(self, action: MotionAction) -> None:
        """Start, renew or stop the Robot's bounded walk (see the module docstring)."""
        if action.kind in ("start", "renew"):
            f, r, _, _ = units.walk_fractions(action.forward, action.turn)
            with self._lock:
                now = self._clock()
                self._walking, self._walk = True, (f, r)
                self._walk_until, self._walk_sent = now + action.duration, now
            self.send(WALK, self.session.walk(f, r))
        elif action.kind == "stop":
            self._stop_walk()

    def _stop_walk(self) -> None:
        with self._lock:
            self._walking = False
        self.send(WALK, self.session.walk(0.0, 0.0))

    def _heartbeat(self) -> None:
        """Reader thread, real time: re-send the walk, or stop it at its bound."""
        with self._lock:
            if not self._walking:
                return
            now = self._clock()
            if now >= self._walk_until:
                self._walking = False
                data = self.session.walk(0.0, 0.0)
            elif now - self._walk_sent >= HEARTBEAT:
                self._walk_sent = now
                data = self.session.walk(*self._walk)
            else:
                return
        with contextlib.suppress(LinkLost):
            self.send(WALK, data)

    def _wait(self) -> float:
        """Seconds the reader may sleep: until the next heartbeat or bound (real time)."""
        with self._lock:
            if self.lockstep or not self._walking:
                return 0.5
            due = min(self._walk_until, self._walk_sent + HEARTBEAT)
            return max(0.0, (due - self._clock()) / self.rate)

    def stop_motion(self) -> None:
        """Stop walking (the head holds where it is)."""
        self._stop_walk()

    def stop_streams(self) -> None:
        """Nothing to stop: each server listens again once the driver's socket closes."""

    def estop(self) -> None:
        """Stop walking and engage the robot's e-stop."""
        self._stop_walk()
        self.send(ESTOP, self.session.estop_request("stop"))

    def motors(self, on: bool) -> None:
        """The e-stop is Tekkotsu's motor switch: ``start`` powers them, ``stop`` holds them."""
        self.send(ESTOP, self.session.estop_request("start" if on else "stop"))

    def set_joints(self, targets: dict[str, float], duration: float | None) -> None:
        """Head joints only, at the head's own speed (Tekkotsu takes no duration). Raises
        :class:`Unsupported` for any other joint, before anything is sent."""
        others = sorted(set(targets) - set(units.HEAD_CODES))
        if others:
            raise Unsupported(
                f"Tekkotsu's remote control moves only the head ({sorted(units.HEAD_CODES)}), "
                f"not {others}"
            )
        self.send(HEAD, self.session.head(targets))

    def set_led(self, name: str, value: float) -> None:
        raise Unsupported(f"{self.url}: Tekkotsu's servers offer no way to set an LED")

    def play(self, stereo: np.ndarray) -> None:
        """Play (n, 2) int16 16 kHz samples: the speaker is mono, so the left channel."""
        self.send(SPEAKER, self.session.speaker(stereo[:, 0], ers7.SPEAKER.rate))

    def configure_camera(self, fmt: str, resolution: int, fps: float | None) -> None:
        """New RawCam settings. Raises :class:`Unsupported` if the camera was off at connect."""
        if CAMERA not in self._socks:
            raise Unsupported(f"{self.url} was connected with camera=off")
        self._settings = (fmt, resolution, fps)
        self.send(GUI, self.session.camera_settings(fmt, resolution, fps))

    def start_streams(self, camera: str, resolution: int, fps: float | None = None) -> dict:
        """The streams run since :meth:`open`; says which."""
        return {"camera": CAMERA in self._socks, "microphone": MICROPHONE in self._socks}

    # ---- lockstep

    def advance(self, ms: int, timeout: float) -> float:
        """Lockstep only: run the emulator ``ms`` further and wait until its cycles' data is in;
        the robot time after it (s). The walk is renewed or stopped between pieces of at most
        :data:`HEARTBEAT` s (see the module docstring). Raises :class:`Timeout` or
        :class:`LinkLost`."""
        beat_ms = (round(HEARTBEAT * 1000) // _CYCLE_MS) * _CYCLE_MS
        deadline = time.monotonic() + timeout
        left = ms
        while left > 0:
            piece = min(left, beat_ms)
            with self._lock:
                data, piece = self._walk_before(piece)
            if data:
                self.send(WALK, data)
            self._advance_once(piece, max(0.1, deadline - time.monotonic()))
            left -= piece
        return self.session.latest_time

    def _walk_before(self, piece: int) -> tuple[bytes, int]:
        """(walk bytes to send first, the piece shortened to end at the walk's bound)."""
        if not self._walking:
            return b"", piece
        now = self.session.latest_time
        if now >= self._walk_until - 1e-9:
            self._walking = False
            return self.session.walk(0.0, 0.0), piece
        to_bound = math.ceil(round((self._walk_until - now) * 1000, 6) / _CYCLE_MS) * _CYCLE_MS
        piece = min(piece, max(to_bound, _CYCLE_MS))
        if now + piece / 1000.0 - self._walk_sent > HEARTBEAT:
            self._walk_sent = now
            return self.session.walk(*self._walk), piece
        return b"", piece

    def _advance_once(self, ms: int, timeout: float) -> None:
        """Ask for the whole cycles in ``ms`` plus what was carried over, and wait for their
        data. Only whole cycles are sent: then the robot runs exactly that many, whatever
        part of a cycle an earlier client left in its clock."""
        with self._lock:
            self._carry_ms += ms
            cycles = int(self._carry_ms // _CYCLE_MS)
            if not cycles:
                return
            self._carry_ms -= cycles * _CYCLE_MS
            mic = self.session.mic_frames + cycles if MICROPHONE in self._socks else None
            pending = self._advance = _Advance(self.session.sensor_packets + cycles, mic)
        self.send(GUI, self.session.advance(cycles * _CYCLE_MS))
        if not pending.done.wait(timeout):
            with self._lock:
                self._advance = None
            raise Timeout(
                f"advance of {ms} ms (is the robot a lockstep emulator?)", timeout, self.url
            )
        if pending.failed:
            raise LinkLost(self.url, "link dropped during an advance")

    def _check_advance(self) -> None:
        """Reader thread: finish the advance whose data is in, after reading what the other
        sockets hold by then (a cycle's camera bytes precede its microphone frame)."""
        with self._lock:
            pending = self._advance
        if pending is None or self.session.sensor_packets < pending.sensors:
            return
        if pending.mic is not None and self.session.mic_frames < pending.mic:
            return
        for _ in range(_DRAIN_ROUNDS):
            ready = self._selector.select(0)
            if not ready:
                break
            for key, _ in ready:
                if not self._read(key.data, key.fileobj):  # type: ignore[arg-type]
                    raise _Closed(f"{key.data} closed by the robot")
        with self._lock:
            if self._advance is pending:
                self._advance = None
        pending.done.set()


class _Closed(Exception):
    pass


class TekkotsuBackend:
    """Makes connections to one Tekkotsu robot: ``tekkotsu://host[:gui_port]``."""

    emulator = None

    def __init__(self, url: RobotUrl) -> None:
        self.url = url
        self.rate = 1.0  # robot seconds per PC second (1 on a real robot)

    @property
    def address(self) -> tuple[str, dict[str, int]]:
        """The host and the port of each of :data:`SERVERS`."""
        return self.url.host, default_ports(self.url.port)

    def connect(
        self, on_event: Callable[[object], None], on_down: Callable[[str], None], timeout: float
    ) -> TekkotsuConnection:
        host, ports = self.address
        conn = TekkotsuConnection(self.url, host, ports, on_event, on_down, self.rate)
        try:
            conn.open(timeout)
        except AiboError:
            conn.close()
            raise
        return conn

    def close(self) -> None:
        """Nothing to release for a remote robot."""
