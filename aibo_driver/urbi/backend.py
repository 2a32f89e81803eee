"""The URBI backend's I/O: one TCP socket, one reader thread, request/reply matching.

All protocol logic lives in :mod:`aibo_driver.urbi.session` (sans-I/O); this module only moves
bytes: connect, send under a lock, receive in a thread, resolve pending requests by tag and hand
every other event to the Robot. A connection is used once: after the link drops the Robot builds a
new one (see :class:`aibo_driver.robot.Robot`).
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Callable

from aibo_driver.errors import (
    AiboError,
    CommandRejected,
    CorruptFrame,
    LinkLost,
    ProtocolVersionError,
    Timeout,
    Unsupported,
)
from aibo_driver.safety import MotionAction
from aibo_driver.types import CameraFrame
from aibo_driver.urbi import session as us
from aibo_driver.urbi.session import BannerDone, Event, Reply, UrbiSession
from aibo_driver.url import RobotUrl
from protocols.urbi import ErrorMessage, ListMessage, Message, NumberMessage, parse_pong

__all__ = ["Pending", "UrbiBackend", "UrbiConnection"]

log = logging.getLogger(__name__)
_RECV_BYTES = 1 << 18


class _Done:
    """What :class:`threading.Event` does for one request (``set`` once, ``is_set``, ``wait``)
    on one bare lock: an Event builds a Condition, and a fresh lock each time it waits, for
    every advance (31 a second).

    ``set`` is called at most once: by the thread that took the request out of the pending
    table (the reader with its reply, or whoever fails the pending requests).
    """

    __slots__ = ("_flag", "_lock")

    def __init__(self) -> None:
        self._flag = False
        self._lock = threading.Lock()
        self._lock.acquire()  # held until set

    def set(self) -> None:
        self._flag = True
        self._lock.release()

    def is_set(self) -> bool:
        return self._flag

    def wait(self, timeout: float | None = None) -> bool:
        """True once set, False after ``timeout`` s (None: no limit) without it."""
        if self._flag:
            return True
        if not self._lock.acquire(timeout=-1 if timeout is None else max(timeout, 0.0)):
            return self._flag
        self._lock.release()  # left open: any later wait returns at once
        return True


class Pending:
    """A request waiting for the reply that carries its tag."""

    __slots__ = ("command", "done", "events", "message", "ms", "received", "sent", "tag")

    def __init__(self, tag: str, command: str) -> None:
        self.tag = tag
        self.command = command
        self.sent = 0.0
        self.received = 0.0
        self.message: Message | None = None
        self.done = _Done()
        self.ms = 0  # a pipelined advance: its robot ms, and the stream events its cycles sent
        self.events: list[Event] | None = None


class UrbiConnection:
    """One TCP connection to an URBI server.

    ``on_event(event)`` is called in the reader thread for every stream event (sensor frames,
    camera frames, audio, battery, faults, robot errors, unsolicited messages);
    ``on_down(reason)`` once when the link drops without :meth:`close` being called.

    ``pipeline`` (lockstep only, see :meth:`advance`): once the first advance is sent, stream
    events are held back and handed to ``on_event`` by :meth:`advance`, in the caller's thread,
    so that the data of a cycle computed ahead stays unseen until it is asked for.
    """

    def __init__(
        self,
        url: str,
        host: str,
        port: int,
        on_event: Callable[[Event], None],
        on_down: Callable[[str], None],
    ) -> None:
        self.url = url
        self.host = host
        self.port = port
        self.session = UrbiSession()
        self._on_event = on_event
        self._on_down = on_down
        self._sock: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._outbox: list[bytes] = []  # deferred motion commands (pipeline), under _send_lock
        self._pending: dict[str, Pending] = {}
        self._pending_lock = threading.Lock()
        self._reader: threading.Thread | None = None
        self._banner = threading.Event()
        self._closing = False
        self.alive = False
        self.camera_running = False
        self.bytes_received = 0
        self.messages = 0
        self.last_rx = 0.0
        self.pipeline = False
        # Pipeline: events received since the last advance reply (None: deliver them at once).
        # Only the reader thread replaces the list once set, so no lock is needed.
        self._held: list[Event] | None = None
        self._ahead: Pending | None = None  # the advance computed ahead of the caller

    # ---- lifecycle

    def open(self, timeout: float = 5.0) -> None:
        """Connect, skip the banner (keeping the ``U...`` id) and check the kernel version."""
        try:
            sock = socket.create_connection((self.host, self.port), timeout=timeout)
        except OSError as err:
            raise LinkLost(self.url, f"cannot connect: {err}", reconnecting=False) from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # RTT: no Nagle on our side
        sock.settimeout(5.0)  # bounds sendall on a wedged link; the reader just loops on it
        self._sock = sock
        self.alive = True
        self.last_rx = time.monotonic()
        self._reader = threading.Thread(
            target=self._read_loop, name="aibo-urbi-reader", daemon=True
        )
        self._reader.start()
        deadline = time.monotonic() + timeout
        while not self._banner.wait(0.05) and self.alive and time.monotonic() < deadline:
            pass
        if not self._banner.is_set():
            closed_by_peer = not self.alive
            self.close()
            if closed_by_peer and self.bytes_received == 0:
                raise LinkLost(self.url, "closed before sending a banner", reconnecting=False)
            raise ProtocolVersionError(self.url, f"no `ident` banner line within {timeout:.1f} s")
        self.session.check_version(self.url)

    def close(self) -> None:
        """Close the socket (idempotent); pending requests fail with :class:`LinkLost`."""
        self._closing = True
        sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError), self._send_lock:  # what was deferred goes first
                if self._outbox and self.alive:
                    sock.sendall(b"".join(self._outbox))
                self._outbox.clear()
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=2.0)
        self._fail_pending()
        self.alive = False

    # ---- output

    def send(self, data: bytes) -> None:
        """Send bytes (whole statements), behind any deferred motion commands;
        :class:`LinkLost` if the link is down."""
        self._send(data, defer=False)

    def _send_motion(self, data: bytes) -> None:
        """A walk or joint command. Pipelined, it goes out with the next send (the next
        advance, at the latest): the same bytes in the same order, one send a cycle instead of
        two, and the same effect, as it reaches the kernel behind the advance computed ahead
        either way (see :meth:`advance`). Else at once."""
        self._send(data, defer=self._held is not None)

    def _send(self, data: bytes, defer: bool) -> None:
        sock = self._sock
        if sock is None or not self.alive:
            raise LinkLost(self.url, "not connected")
        try:
            with self._send_lock:
                if defer:
                    self._outbox.append(data)
                    return
                if self._outbox:
                    data = b"".join((*self._outbox, data))
                    self._outbox.clear()
                sock.sendall(data)
        except OSError as err:
            self._down(f"send failed: {err}")
            raise LinkLost(self.url, f"send failed: {err}") from None

    def submit(self, expr: str) -> Pending:
        """Send ``tag: expr;`` and return the :class:`Pending` its reply will complete."""
        tag, data = self.session.request(expr)
        return self._submit(tag, data, expr)

    def submit_ping(self) -> Pending:
        tag, data = self.session.ping()
        return self._submit(tag, data, "ping")

    def _submit(
        self, tag: str, data: bytes, command: str, advance_ms: int | None = None
    ) -> Pending:
        pending = Pending(tag, command)
        if advance_ms is not None:  # a pipelined advance collects its cycles' events
            pending.ms, pending.events = advance_ms, []
        with self._pending_lock:
            self._pending[tag] = pending
        pending.sent = time.monotonic()
        try:
            self.send(data)
        except LinkLost:
            with self._pending_lock:
                self._pending.pop(tag, None)
            raise
        return pending

    def wait(self, pending: Pending, timeout: float) -> Message:
        """The reply of ``pending``; raises Timeout, LinkLost or CommandRejected (``!!!``)."""
        if not pending.done.wait(timeout):
            with self._pending_lock:
                self._pending.pop(pending.tag, None)
            raise Timeout(pending.command, timeout, self.url)
        if pending.message is None:
            raise LinkLost(self.url, f"link dropped while waiting for {pending.command}")
        if isinstance(pending.message, ErrorMessage):
            raise CommandRejected(pending.command, pending.message.text)
        return pending.message

    def request(self, expr: str, timeout: float = 2.0) -> Message:
        """Send ``tag: expr;`` and wait for its reply."""
        return self.wait(self.submit(expr), timeout)

    def ping(self, timeout: float = 2.0) -> tuple[float, float, float]:
        """One ping: (PC send time, robot time in s, PC receive time)."""
        pending = self.submit_ping()
        msg = self.wait(pending, timeout)
        return pending.sent, pong_time(msg), pending.received

    @staticmethod
    def pong_time(msg: Message) -> float:
        """Robot time (s) of a done ping's reply (:func:`pong_time`)."""
        return pong_time(msg)

    # ---- input

    def _read_loop(self) -> None:
        sock = self._sock
        reason = "closed by the robot"
        try:
            while sock is not None and not self._closing:
                try:
                    data = sock.recv(_RECV_BYTES)
                except TimeoutError:
                    continue
                if not data:
                    break
                now = time.monotonic()
                self.last_rx = now
                self.bytes_received += len(data)
                for event in self.session.feed(data, now):
                    self._handle(event, now)
        except OSError as err:
            reason = f"receive failed: {err}"
        except Exception:  # a bug must not leave the Robot believing the link is fine
            log.exception("URBI reader thread crashed")
            reason = "reader thread crashed (see the log)"
        self._down(reason)

    def _handle(self, event: Event, now: float) -> None:
        self.messages += 1
        if isinstance(event, Reply):
            with self._pending_lock:
                pending = self._pending.pop(event.tag, None)
            if pending is None:
                log.debug("late or repeated reply for %s: %r", event.tag, event.message)
                return
            pending.message = event.message
            pending.received = now
            if pending.events is not None:  # a pipelined advance: its cycles' events are in
                pending.events, self._held = self._held or [], []
            pending.done.set()
            return
        held = self._held
        if held is not None:
            held.append(event)
            return
        if isinstance(event, BannerDone):
            log.info("connected to %s: kernel id %s", self.url, event.kernel_id or "?")
            self._banner.set()
        try:
            self._on_event(event)
        except Exception:
            log.exception("stream event handler failed for %r", type(event).__name__)

    def _down(self, reason: str) -> None:
        was_alive, self.alive = self.alive, False
        self._fail_pending()
        if was_alive and not self._closing:
            log.warning("link to %s down: %s", self.url, reason)
            self._on_down(reason)

    def _fail_pending(self) -> None:
        with self._pending_lock:
            waiting, self._pending = list(self._pending.values()), {}
        for pending in waiting:
            pending.done.set()  # message stays None: the waiter raises LinkLost

    # ---- commands (bytes built by the session; SI values already clamped by safety)

    def set_joints(self, targets: dict[str, float], duration: float | None) -> None:
        self._send_motion(self.session.joint_commands(targets, duration))

    @staticmethod
    def quantize_walk(forward: float, turn: float) -> tuple[float, float]:
        """The (forward, turn) the speed model can realise for a request."""
        plan = us.walk_plan(forward, turn)
        return plan.forward, plan.turn

    def walk(self, action: MotionAction) -> None:
        if action.kind in ("start", "renew"):
            plan = us.walk_plan(action.forward, action.turn)
            self._send_motion(self.session.walk_commands(plan, action.duration))
        elif action.kind == "stop":
            self._send_motion(self.session.stop_walk_commands())

    def stop_motion(self) -> None:
        """Stop walking, turning and every joint motion the driver started."""
        self.send(self.session.stop_motion_commands())

    def stop_streams(self) -> None:
        """Stop the driver's loops (a kernel may keep them after the link closes)."""
        self.send(self.session.stop_streams())
        self.camera_running = False

    def estop(self) -> None:
        self.send(self.session.estop_commands())

    def motors(self, on: bool) -> None:
        self.send(self.session.motor_commands(on))

    def set_led(self, name: str, value: float) -> None:
        self.send(self.session.led_commands(name, value))

    def play(self, stereo) -> None:
        for chunk in self.session.speaker_commands(stereo):
            self.send(chunk)

    def configure_camera(self, fmt: str, resolution: int, fps: float | None) -> None:
        """New camera settings; the running loop picks them up (a fresh loop if there is none)."""
        self.send(self.session.camera_settings(fmt, resolution))
        if not self.camera_running:
            self.send(self.session.start_camera_loop(fps))
            self.camera_running = True

    def advance(self, ms: int, timeout: float) -> float:
        """Lockstep only: advance the emulator ``ms`` and wait until all its output is in.

        With :attr:`pipeline` the robot stays one advance ahead: each call first asks for the
        *next* advance, then waits for the one the previous call asked for (the first call sends
        that one too) and hands its cycles' events to ``on_event``. The robot thus computes the
        next cycle while the caller works on this one, and it never waits for this call to see
        a reply. Whatever the caller sends between two calls reaches the kernel behind the
        advance asked for by the first of them, so it takes effect one advance later, at a
        boundary the byte stream fixes (the kernel holds statements behind an advance until its
        cycles have run), never the wall clock. An advance longer than the one computed ahead
        runs the difference first; a shorter one returns the longer one's time and data.
        """
        if not self.pipeline:
            return self._advanced(self.submit(f"emulator.advance({ms})"), timeout)
        ahead, self._ahead = self._ahead, None
        steps = [ahead if ahead is not None else self._submit_advance(ms)]
        if steps[0].ms < ms:
            steps.append(self._submit_advance(ms - steps[0].ms))
        self._ahead = self._submit_advance(ms)
        for step in steps:
            robot_time = self._advanced(step, timeout)
        for step in steps:
            for event in step.events or ():
                try:
                    self._on_event(event)
                except Exception:
                    log.exception("stream event handler failed for %r", type(event).__name__)
        return robot_time

    def fetch_frame(self, robot_time: float, timeout: float) -> CameraFrame:
        """``frames=fetch``: the camera frame the robot took at ``robot_time`` (s), byte for byte
        the one its camera loop would have sent then (``timeout``: a pipelined fetch waits
        behind the advance computed ahead). Raises :class:`~aibo_driver.errors.CorruptFrame` if
        the robot no longer holds it (the kernel keeps the last 8 frames and the one at the
        end of each of the last 4 advances), the link fails or the reply is not an image."""
        try:
            pending = self.submit(self.session.frame_request(robot_time))
            msg = self.wait(pending, timeout)
        except AiboError as err:
            raise CorruptFrame(f"camera frame at {robot_time:.3f} s not fetched: {err}") from None
        return self.session.fetched_frame(msg, robot_time, pending.received)

    def _submit_advance(self, ms: int) -> Pending:
        """Send ``emulator.advance(ms)`` as a pipelined advance (its events are held back)."""
        if self._held is None:
            self._held = []  # from now on the reader holds every stream event back
        expr = f"emulator.advance({ms})"
        tag, data = self.session.request(expr)
        return self._submit(tag, data, expr, advance_ms=ms)

    def _advanced(self, pending: Pending, timeout: float) -> float:
        """Wait for an advance's reply; the robot time (s) it reports."""
        try:
            msg = self.wait(pending, timeout)
        except CommandRejected:
            raise Unsupported(
                f"{self.url} is not a lockstep emulator: advance() needs emulator://?lockstep=1"
            ) from None
        text = getattr(msg, "text", "")
        if not text.startswith("advanced"):
            raise Unsupported(f"unexpected reply to emulator.advance: {msg!r}")
        return float(text.split()[1]) / 1000.0

    # ---- start-up probes and streams (sans-I/O bytes from the session)

    def probe(self, expr: str, timeout: float = 2.0) -> Message | None:
        """Evaluate ``expr``; None if the kernel rejects it (an ``!!!`` or no reply)."""
        try:
            return self.request(expr, timeout)
        except (CommandRejected, Timeout):
            return None

    def start_streams(
        self, camera: str, resolution: int, fps: float | None = None
    ) -> dict[str, bool]:
        """Start the sensor, camera, microphone (and battery) loops; say what the kernel has."""
        lists = isinstance(self.probe("[1, 2]"), ListMessage)
        battery = isinstance(self.probe("power()"), NumberMessage)
        if self.session.fetch_frames and camera != "off":
            self._check_held_frames()
        out = [self.session.start_sensors(lists), self.session.start_audio()]
        if camera != "off":
            out.append(self.session.camera_settings(camera, resolution))
            out.append(self.session.start_camera_loop(fps))
            self.camera_running = True
        if battery:
            out.append(self.session.start_battery())
        self.send(b"".join(out))
        log.info(
            "streams started (sensor lists: %s, battery: %s, camera: %s)", lists, battery, camera
        )
        return {"lists": lists, "battery": battery}

    def _check_held_frames(self, timeout: float = 2.0) -> None:
        """``frames=fetch`` needs a kernel that holds frames (this project's emulator): ask it
        for one that cannot exist and read the refusal. Raises
        :class:`~aibo_driver.errors.Unsupported` if it knows no ``emulator.frame``."""
        try:
            self.request(self.session.frame_request(-0.001), timeout)
        except CommandRejected as err:
            if "no frame taken" in str(err):
                return
        except Timeout:
            pass
        raise Unsupported(
            f"{self.url} holds no camera frames (no emulator.frame): frames=fetch needs the "
            "project's emulator in lockstep"
        )


def pong_time(msg: Message) -> float:
    """Robot time (s) of a pong: its ``time=`` (ms) when consistent with the prefix, else the
    prefix (both are the kernel clock; the prefix is what every stream is stamped with)."""
    value = parse_pong(msg)
    prefix = msg.time_ms / 1000.0
    if value is None:
        raise Unsupported(f"expected a pong, got {msg!r}")
    return value / 1000.0 if abs(value / 1000.0 - prefix) < 1.0 else prefix


class UrbiBackend:
    """Makes connections to one URBI server: ``urbi://host[:port]``."""

    def __init__(self, url: RobotUrl) -> None:
        self.url = url
        self.rate = 1.0  # robot seconds per PC second (1 on a real robot)

    @property
    def address(self) -> tuple[str, int]:
        return self.url.host, self.url.port

    def connect(
        self, on_event: Callable[[Event], None], on_down: Callable[[str], None], timeout: float
    ) -> UrbiConnection:
        host, port = self.address
        conn = UrbiConnection(self.url.text, host, port, on_event, on_down)
        conn.pipeline = self.url.pipeline
        conn.session.fetch_frames = self.url.frames == "fetch"
        try:
            conn.open(timeout)
        except AiboError:
            conn.close()
            raise
        return conn

    def close(self) -> None:
        """Nothing to release for a remote robot."""
