"""``link://host:port``: a robot shared by ``aibo serve``, behind the same Robot API.

    >>> with aibo_driver.connect("link://127.0.0.1:5555") as robot:   # doctest: +SKIP
    ...     robot.sensors().joints["headPan"]

URL options: ``keys=DIR`` (CURVE: ``DIR/client.key_secret`` and the server's ``DIR/server.key``,
as made by ``aibo keys DIR``), ``client=NAME`` (use ``DIR/NAME.key_secret`` instead) and
``name=LABEL`` (how the server's log and other clients see this client).

Threads: a receiver thread (:mod:`aibo_driver.link.subscriber`) reads the PUB streams into the
same latest-wins slots and audio fan-out as :class:`~aibo_driver.robot.Robot` (of the camera
frames queued on its socket it decodes only the newest); a supervisor thread sends
heartbeats (whose answers also feed the robot clock), declares the link down when they go
unanswered and reconnects with backoff.
Commands are sent by the caller's thread on a small pool of DEALER sockets, so an e-stop never
queues behind a long ``advance``; a socket whose call timed out is closed, not reused, so a
late request can never be delivered after its caller gave up (Lazy Pirate).

Commands need the command lease, taken implicitly when nobody holds it;
:meth:`LinkRobot.take_lease` takes it over explicitly. ``estop``, ``stop``, ``motors_off`` and
reads need no lease.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import os
import secrets
import socket
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import zmq
import zmq.auth

from aibo_driver.base import StreamingRobot
from aibo_driver.clock import RobotClock
from aibo_driver.errors import (
    AiboError,
    BadUrl,
    EStopActive,
    InvalidCommand,
    LeaseHeld,
    LinkLost,
    LinkServerLost,
    Timeout,
)
from aibo_driver.link.keys import CLIENT_KEY, ClientKeys
from aibo_driver.link.requests import RequestPool, check_welcome, remote_error, request_frame
from aibo_driver.link.subscriber import StreamReceiver
from aibo_driver.types import LinkStats
from aibo_driver.url import LINK_PORT as DEFAULT_PORT
from aibo_driver.url import LinkUrl, parse_link_url
from protocols.link import (
    MAJOR,
    MAX_BODY,
    MINOR,
    OPS,
    Bye,
    Heartbeat,
    Hello,
    ProtocolError,
    Refused,
    Reply,
    Status,
    Welcome,
    pack,
    unpack,
)
from protocols.link.session import Liveness

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = [
    "CLIENT_KEY",
    "DEFAULT_PORT",
    "ClientKeys",
    "LinkRobot",
    "LinkUrl",
    "connect",
    "parse_link_url",
]

log = logging.getLogger(__name__)

_SOFTWARE = f"aibo-imrl link client (Aibo Link {MAJOR}.{MINOR})"
_CLOCK_SEED_PINGS = 5
_EVENTS, _POLLIN = int(zmq.EVENTS), int(zmq.POLLIN)  # plain ints: enum flag arithmetic is slow


def connect(
    url: str,
    *,
    expiry: float | None = None,
    on_reconnect: Callable[[int], None] | None = None,
    timeout: float = 5.0,
) -> LinkRobot:
    """Connect to an ``aibo serve`` server and return a ready :class:`LinkRobot`.

    ``expiry`` sets the served robot's command expiry (this takes the command lease if it is
    free); ``on_reconnect(count)`` is called after every automatic reconnect.
    """
    parsed = parse_link_url(url)
    try:
        keys = ClientKeys.load(parsed.keys, parsed.client) if parsed.keys else None
    except (OSError, ValueError) as err:
        raise BadUrl(url, f"cannot read the CURVE keys: {err}") from None
    robot = LinkRobot(parsed, keys=keys, timeout=timeout)
    if on_reconnect is not None:
        robot.on_reconnect.append(on_reconnect)
    try:
        robot.open()
        if expiry is not None:
            robot.command_expiry = expiry
    except BaseException:
        robot.close()
        raise
    return robot


# ---------------------------------------------------------------------------- the robot


class LinkRobot(StreamingRobot):
    """A robot served by ``aibo serve``. Use :func:`connect`; a LinkRobot is a context manager.

    Beyond :class:`~aibo_driver.api.RobotAPI` it offers :meth:`read`, :meth:`configure_camera`,
    the lease (:meth:`take_lease`, :meth:`release_lease`, :attr:`has_lease`), :attr:`info` (the
    server's welcome) and :attr:`stream_gaps` (Link messages each stream lost or skipped).
    The safety rules (clamping aside) are the served Robot's: this client only refuses motion
    while its own e-stop press is not yet confirmed by the server.
    """

    _ADVANCE_NEEDS = "advance() needs a lockstep robot; {url} serves real time"

    def __init__(
        self,
        url: LinkUrl,
        *,
        keys: ClientKeys | None = None,
        timeout: float = 5.0,
        call_timeout: float = 2.0,
        heartbeat: float = 0.25,
        link_timeout: float = 3.0,
    ) -> None:
        clock = RobotClock()
        self._ctx = zmq.Context()
        self._requests = RequestPool(self._ctx, url, keys, self._decode)
        self._liveness = Liveness(link_timeout)
        self._rx = StreamReceiver(
            self._ctx, self._requests.secure, self._decode, clock, self._liveness
        )
        super().__init__(
            url.text, clock, sensors=self._rx.sensors, camera=self._rx.camera, audio=self._rx.audio
        )
        self.link_url = url
        self.url = url.text
        self.name = url.name or f"{socket.gethostname()}:{os.getpid()}"
        self.keys = keys
        self.call_timeout = call_timeout
        self.heartbeat = heartbeat
        self.link_timeout = link_timeout
        self.lockstep = False
        self._connect_timeout = timeout
        self._id = secrets.token_hex(8)
        self._seq = itertools.count(1)
        self._welcome: Welcome | None = None
        self._session = ""
        self._down_reason: str | None = "not connected"
        # commands
        self._hb: zmq.Socket | None = None
        self._lease = "free"
        self._holder = ""
        self._robot_connected = False
        self._estop_server = False
        self._estop_pending = False  # pressed here, not yet confirmed by the server
        self._expiry = 0.5
        self._observation_ok = True
        self._protocol_errors = 0
        self._last_error = ""
        self._supervising = False

    # ------------------------------------------------------------------------ lifecycle

    def open(self) -> None:
        """Hello, welcome, subscriptions, clock and the latest state. Raises
        :class:`~aibo_driver.errors.LinkServerLost` if the server does not answer,
        :class:`~aibo_driver.errors.LinkRefused` if it refuses this client and
        :class:`~aibo_driver.errors.LinkVersionError` if it speaks another Link version."""
        deadline = time.monotonic() + self._connect_timeout
        self._hb, welcome, robot_time = self._handshake(self._connect_timeout)
        self._adopt(welcome, robot_time)
        self._down_reason = None
        self._spawn("aibo-link-rx", lambda: self._rx.run(lambda: self._closing))
        self._rx.ready.wait(max(0.1, deadline - time.monotonic()))
        for _ in range(_CLOCK_SEED_PINGS):
            self.ping(timeout=max(0.1, deadline - time.monotonic()))
        self._sync(max(0.5, deadline - time.monotonic()))
        self._supervising = True
        self._spawn("aibo-link-supervisor", self._supervise)
        log.info("connected to %s (serving %s)", self.url, welcome.url or "a robot")

    def close(self) -> None:
        """Stop walking if this client commands, leave the server, close every socket
        (idempotent)."""
        if self._closing:
            return
        if self._lease == "you" and self._down_reason is None:
            with contextlib.suppress(AiboError):
                self._call("stop", timeout=1.0)
        self._requests.closing = True
        super().close()

    def _shut_down(self) -> None:
        if self._hb is not None and not self._supervising:  # open() failed before it started
            self._hb.close(linger=0)
        self._requests.drain()
        self._ctx.term()
        if self._supervising:
            log.info("disconnected from %s", self.url)

    @property
    def connected(self) -> bool:
        """The server answers and its robot is connected."""
        return self._down_reason is None and not self._closing and self._robot_connected

    @property
    def info(self) -> Welcome | None:
        """The server's welcome: versions, robot, body model, stream catalogue, clock."""
        return self._welcome

    def _counters(self) -> LinkStats:
        welcome = self._welcome
        return LinkStats(
            bytes_received=self._rx.bytes,
            messages=self._rx.messages,
            protocol_errors=self._protocol_errors,
            last_error=self._last_error,
            kernel_id=welcome.kernel_id if welcome else "",
            banner=list(welcome.banner) if welcome else [],
        )

    # ------------------------------------------------------------------------ streams

    def observe(self) -> Observation:
        """The served robot's latest observation (computed there, from the same streams). Until
        the first one arrives, or from a server whose vectors have another layout, it is
        computed here from the streams received, as a local Robot computes it."""
        from aibo_driver.perception.perceiver import Observation

        values = self._rx.observation.get()
        if values is None or not self._observation_ok:
            return super().observe()
        return Observation.from_vector(values)

    # ------------------------------------------------------------------------ time

    def _round_trip(self, timeout: float) -> tuple[float, float, float]:
        """Stamped with the served robot's time."""
        sent = time.monotonic()
        robot_time, _ = self._exchange("ping", timeout=timeout)
        return sent, robot_time, time.monotonic()

    def _step(self, dt: float) -> float:
        """Wait also until the messages the server published up to then are in."""
        wait = self.call_timeout + 10.0 + 5.0 * dt  # the served robot's own bound
        result = self._command("advance", {"dt": dt}, timeout=wait, motion=False)
        if not self._rx.wait_marks(result.get("marks", {}), timeout=2.0):
            log.warning("advance: some stream messages did not arrive within 2 s")
        return float(result["robot_time"])

    # ------------------------------------------------------------------------ commands

    def _send_motors(self, on: bool) -> None:
        if on:
            self._command("motors_on")
        else:  # with or without the lease
            self._command("motors_off", motion=False)

    def _send_joints(self, targets: dict[str, float], duration: float | None) -> None:
        # the base clamped the targets, so the wire carries clean finite floats
        self._command("set_joints", {"targets": targets, "duration": duration})

    def _send_walk(self, forward: float, turn: float) -> tuple[float, float]:
        result = self._command("walk", {"forward": forward, "turn": turn})
        return float(result["forward"]), float(result["turn"])

    def _send_stop(self) -> None:
        self._command("stop", motion=False)

    def _send_led(self, name: str, value: float) -> None:
        self._command("set_led", {"name": name, "value": value}, motion=False)

    def _send_sound(self, mono: np.ndarray, rate: int) -> float:
        blob = np.ascontiguousarray(mono, dtype="<i2").tobytes()
        if len(blob) > MAX_BODY - 4096:
            seconds = (MAX_BODY - 4096) // 2 / rate
            raise InvalidCommand(f"a Link upload holds at most {seconds:.0f} s at {rate} Hz")
        result = self._command("play_sound", {"rate": rate}, blob=blob, motion=False)
        return float(result["duration"])

    def estop(self) -> None:
        """Latch the e-stop on the served robot (any client may). While the link is down the
        latch holds here and is pressed on the server as soon as it is back. Never raises for
        a lost link or a late answer."""
        self._estop_pending = True
        log.warning("e-stop pressed")
        try:
            self._call("estop", timeout=min(self.call_timeout, 1.0))
        except (LinkLost, Timeout) as err:
            log.warning("e-stop: %s; it will be pressed on reconnect", err)
            return
        self._estop_server = True
        self._estop_pending = False

    def release_estop(self) -> None:
        """Unlatch the e-stop (needs the lease). Motors stay off until :meth:`motors_on`.
        Raises :class:`~aibo_driver.errors.LeaseHeld` while another client commands and
        :class:`~aibo_driver.errors.LinkLost` while the link is down."""
        self._command("release_estop", motion=False)
        self._estop_server = self._estop_pending = False
        log.warning("e-stop released")

    @property
    def estop_active(self) -> bool:
        """The e-stop is latched (on the server, or pressed here and not yet confirmed)."""
        return self._estop_pending or self._estop_server

    @property
    def command_expiry(self) -> float:
        """Seconds a walk command lasts unless renewed (the served robot's setting). Setting
        it raises what the served robot raises (:class:`~aibo_driver.errors.InvalidCommand`
        outside 0.05..10 s) and :class:`~aibo_driver.errors.LeaseHeld`."""
        return self._expiry

    @command_expiry.setter
    def command_expiry(self, seconds: float) -> None:
        result = self._command("set_expiry", {"seconds": seconds}, motion=False)
        self._expiry = float(result["expiry"])

    def read(self, device: str, timeout: float = 2.0) -> float:
        """Read one device of the served robot now, in SI (rad, m, m/s^2, raw). Raises what
        the served robot raises (:class:`~aibo_driver.errors.InvalidCommand` for a device the
        ERS-7 lacks) and :class:`~aibo_driver.errors.LinkLost` while the link is down."""
        return float(self._call("read", {"device": device}, timeout=timeout)["value"])

    def configure_camera(self, fmt: str = "jpeg", resolution: int = 0) -> None:
        """Switch the served camera (for every client) to ``fmt`` at ``resolution``. Raises
        what the served robot raises (:class:`~aibo_driver.errors.InvalidCommand`)."""
        self._command("configure_camera", {"format": fmt, "resolution": resolution}, motion=False)

    def take_lease(self) -> None:
        """Take the command lease over explicitly (the previous commander's walk stops).
        Raises :class:`~aibo_driver.errors.LinkLost` while the link is down."""
        self._call("take_lease")
        self._lease = "you"

    def release_lease(self) -> None:
        """Give the command lease back (the walk stops); this client keeps observing.
        Raises :class:`~aibo_driver.errors.LinkLost` while the link is down."""
        self._call("release_lease")
        self._lease = "free"

    @property
    def stream_gaps(self) -> dict[str, int]:
        """Link messages each stream lost (or, on the camera, skipped to the newest)."""
        return self._rx.gaps()

    @property
    def has_lease(self) -> bool:
        """This client holds the command lease."""
        return self._lease == "you"

    @property
    def lease_holder(self) -> str:
        """The commander's name as the server last reported it ("" when free)."""
        return self._holder

    # ------------------------------------------------------------------------ requests

    def _command(
        self,
        op: str,
        args: dict[str, Any] | None = None,
        *,
        blob: bytes = b"",
        timeout: float | None = None,
        motion: bool = True,
    ) -> dict[str, Any]:
        if motion and self._estop_pending:
            raise EStopActive(op)
        try:
            result = self._call(op, args, blob=blob, timeout=timeout)
        except LeaseHeld as err:
            self._lease, self._holder = "other", err.holder
            raise
        if OPS[op].lease:
            self._lease = "you"
        return result

    def _call(
        self,
        op: str,
        args: dict[str, Any] | None = None,
        *,
        blob: bytes = b"",
        timeout: float | None = None,
    ) -> dict[str, Any]:
        """One request and its reply's result; raises what the served robot raised."""
        return self._exchange(op, args, blob=blob, timeout=timeout)[1]

    def _exchange(
        self,
        op: str,
        args: dict[str, Any] | None = None,
        *,
        blob: bytes = b"",
        timeout: float | None = None,
    ) -> tuple[float, dict[str, Any]]:
        """One request on a pooled socket: the answer's robot time and the reply's result."""
        if self._closing:
            raise LinkServerLost(self.url, "closed", reconnecting=False)
        if self._down_reason is not None:
            raise LinkServerLost(self.url, self._down_reason)
        timeout = self.call_timeout if timeout is None else timeout
        seq = next(self._seq)
        frame = request_frame(self._id, self._session, seq, op, args, blob, timeout)
        try:
            envelope, body = self._requests.exchange(frame, seq, op, timeout)
        except zmq.ContextTerminated:
            raise LinkServerLost(self.url, "closed", reconnecting=False) from None
        if isinstance(body, Refused):  # the server restarted under us
            self._link_down(f"the server refused the request: {body.reason}")
            raise LinkServerLost(self.url, body.reason)
        if not isinstance(body, Reply):
            raise LinkServerLost(self.url, f"unexpected {envelope.type.name} answer")
        if not body.ok:
            assert body.error is not None
            raise remote_error(body.error)
        return envelope.robot_time, body.result

    def _decode(self, data: bytes):
        try:
            return unpack(data)
        except ProtocolError as err:
            self._protocol_error(err)
            return None, None

    # ------------------------------------------------------------------------ handshake

    def _handshake(self, timeout: float) -> tuple[zmq.Socket, Welcome, float]:
        hello = pack(Hello(self._id, self.name, _SOFTWARE), seq=next(self._seq))
        return self._requests.hello(hello, timeout, self._protocol_error)

    def _adopt(self, welcome: Welcome, robot_time: float) -> None:
        """Take the server's description: version, layouts, clock, stream ports."""
        self._observation_ok = check_welcome(self.url, welcome)
        new_session = welcome.session != self._session
        self._welcome = welcome
        self._session = welcome.session
        self.lockstep = welcome.lockstep
        self._expiry = welcome.expiry
        self._robot_connected = True
        if new_session:  # a restarted server: new numbering, maybe a restarted robot
            self._rx.reset_numbering()
            self.clock.rate = welcome.clock_rate
            self.clock.reset()
            if math.isfinite(robot_time):
                self._robot_now = robot_time
        # Fresh SUB sockets: the ports may have changed, and old sockets may sit in a long
        # reconnect backoff.
        host = self.link_url.endpoint.rsplit(":", 1)[0]
        self._rx.connect(f"{host}:{welcome.stream_port}", f"{host}:{welcome.camera_port}")

    def _sync(self, timeout: float) -> None:
        """Ask the server to publish its newest messages again until they arrive here: a new
        subscriber (PUB drops messages until it has joined) then has the robot's state."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            marks = self._call("snapshot", timeout=max(0.1, deadline - time.monotonic()))
            if self._rx.wait_marks(marks.get("marks", {}), timeout=0.1):
                return
        log.warning("%s: the streams did not start within %.1f s", self.url, timeout)

    # ------------------------------------------------------------------------ supervisor

    def _supervise(self) -> None:
        sock = self._hb
        assert sock is not None
        live = self._liveness
        next_beat = 0.0
        while not self._closing:
            try:
                if self._down_reason is not None:
                    sock = self._reconnect(sock)
                    live.reset()
                    continue
                now = time.monotonic()
                if now >= next_beat:
                    seq = next(self._seq)
                    live.sent(seq, now)
                    beat = Heartbeat(self._id, self._session)
                    with contextlib.suppress(zmq.Again):
                        sock.send(pack(beat, seq=seq, send_time=time.time_ns()), zmq.NOBLOCK)
                    next_beat = now + self.heartbeat
                if sock.poll(max(1, int(1000 * (next_beat - now)))):
                    while sock.getsockopt(_EVENTS) & _POLLIN:
                        self._on_status(sock.recv())
                silence = live.silent_for(time.monotonic())
                if silence is not None:
                    self._link_down(f"no answer to heartbeats for {silence:.1f} s")
            except zmq.ContextTerminated:
                return
            except Exception:  # never let the supervisor die: it reconnects
                log.exception("Link supervisor error")
                time.sleep(0.1)
        self._leave(sock)

    def _on_status(self, data: bytes) -> None:
        envelope, body = self._decode(data)
        if isinstance(body, Refused):
            self._link_down(f"the server refused the heartbeat: {body.reason}")
            return
        if not isinstance(body, Status) or body.session != self._session:
            return
        received = time.monotonic()
        sent = self._liveness.answered(envelope.ref)
        if sent is not None and math.isfinite(envelope.robot_time):
            self.clock.add_sample(sent, envelope.robot_time, received)
        if self.lockstep and math.isfinite(envelope.robot_time):
            self._robot_now = max(self._robot_now, envelope.robot_time)
        self._robot_connected = body.connected
        self._estop_server = body.estop
        self._lease, self._holder = body.lease, body.holder
        self._expiry = body.expiry

    def _leave(self, sock: zmq.Socket) -> None:
        """Closing: tell the server (it drops our lease at once), then close the socket."""
        if self._down_reason is None:
            with contextlib.suppress(zmq.ZMQError):
                sock.send(pack(Bye(self._id, self._session), seq=next(self._seq)), zmq.NOBLOCK)
            sock.close(linger=200)
        else:
            sock.close(linger=0)

    def _link_down(self, reason: str) -> None:
        if self._down_reason is not None or self._closing:
            return
        self._down_reason = reason
        self._robot_connected = False
        log.warning("link to %s down: %s", self.url, reason)
        with self._wake:
            self._wake.notify_all()

    def _reconnect(self, old: zmq.Socket) -> zmq.Socket:
        old.close(linger=0)
        reason = self._down_reason

        def attempt_once(attempt: int) -> zmq.Socket | None:
            sock, welcome, robot_time = self._handshake(self.link_timeout)
            try:
                self._adopt(welcome, robot_time)
            except AiboError as err:  # e.g. a server of another version came up there
                sock.close(linger=0)
                log.warning("reconnect attempt %d to %s refused: %s", attempt, self.url, err)
                return None
            return sock

        done = self._retry(attempt_once)
        if done is None:
            return self._ctx.socket(zmq.DEALER)  # closing: a placeholder the loop closes
        sock, attempt = done
        self._requests.drain()  # its sockets may sit in a long reconnect backoff
        self._down_reason = None
        if self._estop_pending:
            with contextlib.suppress(AiboError):
                self.estop()
        with contextlib.suppress(AiboError):
            self._rx.ready.wait(self.link_timeout)
            self._sync(self.link_timeout)
        self._announce_reconnect(attempt, reason)
        return sock

    def _protocol_error(self, err: ProtocolError) -> None:
        self._protocol_errors += 1
        self._last_error = str(err)
        count = self._protocol_errors
        if count <= 20 or count % 100 == 0:  # a noisy link must not flood the log
            log.warning("malformed Link message from %s: %s (%d so far)", self.url, err, count)
