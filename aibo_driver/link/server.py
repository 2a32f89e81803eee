"""``aibo serve``: put any robot (urbi://, emulator://, replay://, even link://) on the Aibo Link.

Sockets (the wire format is protocols/LINK.md):

* ``ROUTER`` on the bound port: hello, heartbeats and requests from any number of clients.
* ``PUB`` on port + 1: sensors, audio (never conflated) and observation vectors.
* ``PUB`` on port + 2: camera frames only (clients keep the newest: latest wins).

Threads: the I/O thread owns the ROUTER. It answers hellos, heartbeats, pings, lease changes
and the e-stop at once, and runs every other request on the robot itself when nothing is
queued (no thread hand-off on the way to the robot and back). While it
is inside such a call, a stand-in thread watches: if the call lasts longer than
``STAND_IN_AFTER`` (a robot whose send path is stuck, a long ``advance``), the stand-in takes
the ROUTER over, keeps answering heartbeats and e-stops, and queues the commands that arrive
meanwhile for the worker thread, which runs them after the stuck call, in arrival order. The
e-stop itself is pressed on the robot from a thread of its own, so a robot whose link is
wedged cannot hold up the answer either. The streams are published by
:mod:`aibo_driver.link.publisher` (pump threads in real time; after each ``advance`` in
lockstep, whose reply tells the commander which messages to wait for).

Modules: this one (sockets, threads, the order of requests), ``sessions`` (the clients, the
lease and the welcome), ``ops`` (what each operation does on the robot), ``publisher`` (the PUB
side), ``stats`` (the counters they keep, and the throttle of their per-frame log lines),
``keys`` (bind checks and CURVE keys; re-exported here).

Bounded: whatever a peer sends, the server knows at most ``max_clients`` clients (forgetting
those quiet for ``client_timeout``; a new one past that is refused), every per-request check is
a lookup, and every log line a frame can cause goes through one
:class:`~aibo_driver.link.stats.LogThrottle` (at most one line of each kind per second, and a
summary of the rest).

Safety: the served robot clamps and expires commands as it does for a local brain. On top of
that, one client at a time holds the command lease (taken implicitly when free, or explicitly
with ``take_lease``); a commander whose heartbeats stop for ``lease_timeout`` s loses it and the
robot stops walking. Any client may press the e-stop.
"""

from __future__ import annotations

import contextlib
import logging
import math
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zmq
from zmq.auth.thread import ThreadAuthenticator

from aibo_driver.api import RobotAPI
from aibo_driver.errors import AiboError, BadArgument, Timeout
from aibo_driver.link.keys import ALLOWED_DIR, SERVER_KEY, ServerKeys, check_bind, is_loopback
from aibo_driver.link.ops import HANDLERS, error_info
from aibo_driver.link.publisher import StreamPublisher
from aibo_driver.link.sessions import MAX_CLIENTS, ClientTable, robot_url, welcome
from aibo_driver.link.stats import LogThrottle, ServerStats
from protocols.link import (
    MAJOR,
    MAX_FRAME,
    MINOR,
    OPS,
    Bye,
    ErrorInfo,
    Heartbeat,
    Hello,
    ProtocolError,
    Refused,
    Reply,
    Request,
    Status,
    VersionMismatch,
    Welcome,
    pack,
    unpack,
)
from protocols.link.control import encode_control
from protocols.link.envelope import Envelope, MessageType, decode, encode

__all__ = [
    "ALLOWED_DIR",
    "SERVER_KEY",
    "LinkServer",
    "ServerKeys",
    "ServerStats",
    "check_bind",
    "is_loopback",
]

log = logging.getLogger(__name__)

_FAST_OPS = {"ping", "estop", "take_lease", "release_lease", "snapshot"}
assert not set(HANDLERS) & _FAST_OPS and set(HANDLERS) | _FAST_OPS == set(OPS), (
    "every op has exactly one handler")
#: A robot call on the I/O thread that lasts longer than this (s) has the stand-in serve the
#: ROUTER until it returns; the stand-in looks twice per period.
STAND_IN_AFTER = 0.02
_ESTOP_WAIT = 0.1  # s the I/O thread waits for the robot's estop() before answering anyway
_EVENTS, _POLLIN = int(zmq.EVENTS), int(zmq.POLLIN)  # plain ints: enum flag arithmetic is slow


@dataclass(frozen=True, slots=True)
class _Job:
    rid: bytes
    seq: int
    request: Request
    received: float


class LinkServer:
    """Serves one robot on the Aibo Link. ``start()`` binds and runs; ``stop()`` (or leaving
    the ``with`` block) stops it. The robot stays open: whoever opened it closes it.

    ``bind`` is ``tcp://HOST:PORT`` (PORT 0: ephemeral ports for all three sockets, for tests).
    A non-loopback HOST needs ``keys`` (CURVE: encrypted, and only clients whose public key is
    in ``keys.allowed`` get in); keys on loopback turn CURVE on there too.

    ``max_clients``: how many clients it knows at once; a client quiet for ``client_timeout`` s
    is forgotten, and a new one past the limit is refused (REFUSED ``full``) until there is
    room again.

    Raises :class:`~aibo_driver.errors.BadArgument` if ``bind`` is malformed, or not loopback
    without ``keys`` (:func:`~aibo_driver.link.keys.check_bind`), or ``max_clients`` < 1.
    """

    def __init__(
        self,
        robot: RobotAPI,
        bind: str = "tcp://127.0.0.1:5555",
        *,
        keys: ServerKeys | None = None,
        heartbeat: float = 0.25,
        lease_timeout: float = 2.0,
        client_timeout: float = 30.0,
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        host, port = check_bind(bind, keys)
        self.robot = robot
        self.host = host
        self.keys = keys
        self.heartbeat = heartbeat
        self.lease_timeout = lease_timeout
        self.client_timeout = client_timeout
        self.session = secrets.token_hex(8)
        self.lockstep = bool(getattr(robot, "lockstep", False))
        self.stats = ServerStats()
        self._logs = LogThrottle()  # every line a peer can cause once per frame goes through it
        self._log = self._logs.bind(log)
        self._clients = ClientTable(
            lease_timeout, client_timeout, self.stats, max_clients=max_clients, logs=self._logs
        )
        self._requested_port = port
        self.port = self.stream_port = self.camera_port = 0
        self._ctx: zmq.Context | None = None
        self._auth: ThreadAuthenticator | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._jobs: queue.SimpleQueue[_Job | Callable[[], None] | None] = queue.SimpleQueue()
        self._backlog = 0  # jobs queued or running on the worker (only it decrements)
        self._backlog_lock = threading.Lock()
        self._router_lock = threading.Lock()  # held by whichever thread serves the ROUTER
        self._robot_lock = threading.Lock()  # one command at a time on the robot, in order
        self._inline_since: float | None = None  # when the I/O thread's robot call began
        self._next_check = 0.0  # when to look for quiet clients next
        self._estop_thread: threading.Thread | None = None
        self._streams: StreamPublisher | None = None

    # ------------------------------------------------------------------------ lifecycle

    @property
    def url(self) -> str:
        """The ``link://`` URL clients connect to."""
        return f"link://{self.host}:{self.port}"

    def start(self) -> LinkServer:
        """Bind the three sockets and start serving; returns self. Raises
        :class:`~aibo_driver.errors.BadArgument` if a port is taken or HOST is not an address of
        this machine (nothing is left bound)."""
        self._ctx = ctx = zmq.Context()
        try:
            if self.keys is not None:
                self._auth = ThreadAuthenticator(ctx, log=logging.getLogger(f"{__name__}.auth"))
                self._auth.start()
                self._auth.configure_curve(domain="*", location=str(self.keys.allowed))
            self._router = self._socket(zmq.ROUTER)
            self._router.maxmsgsize = MAX_FRAME
            self._pub = self._socket(zmq.PUB)
            self._pub.sndhwm = 2000  # ~20 s of sensors, audio and observations per subscriber
            self._cam = self._socket(zmq.PUB)
            # Bounded (64 frames, 6.4 MB of raw frames) per subscriber; clients drain to the
            # newest frame. (A tiny HWM would cap the rate: ZeroMQ wakes its I/O thread per
            # HWM/2 messages, about 2000 messages/s at HWM 2 on a 2-core machine.)
            self._cam.sndhwm = 64
            self.port = self._bind(self._router, self._requested_port)
            base = self._requested_port
            self.stream_port = self._bind(self._pub, base + 1 if base else 0)
            self.camera_port = self._bind(self._cam, base + 2 if base else 0)
            self._replies_in = ctx.socket(zmq.PAIR)
            self._replies_in.bind(f"inproc://link-replies-{self.session}")
            self._replies_out = ctx.socket(zmq.PAIR)
            self._replies_out.connect(f"inproc://link-replies-{self.session}")
            self._streams = StreamPublisher(
                self.robot, self._pub, self._cam, self.stats, self._stop, logs=self._logs
            )
            self._poller = zmq.Poller()  # of the ROUTER's owner (the I/O thread or the stand-in)
            self._poller.register(self._router, zmq.POLLIN)
            self._poller.register(self._replies_in, zmq.POLLIN)
        except BaseException:
            self._close_sockets()
            raise
        if self.lockstep:
            self._streams.flush()  # what the robot has now, before a client asks for a snapshot
        self._spawn("aibo-link-io", self._serve_io)
        self._spawn("aibo-link-stand-in", self._stand_in)
        self._spawn("aibo-link-worker", self._work)
        if not self.lockstep:
            for name, pump in self._streams.pumps().items():
                self._spawn(name, pump)
        log.info(
            "serving %s on %s (streams :%d, camera :%d, %s)",
            robot_url(self.robot) or "a robot",
            self.url,
            self.stream_port,
            self.camera_port,
            "CURVE" if self.keys else "no encryption: loopback only",
        )
        return self

    def stop(self) -> None:
        """Stop serving (idempotent): no request is taken from here on, what is queued runs,
        and then a commander's walk is stopped."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._clients.release_holder():
            self._enqueue(self._stop_walk)
        self._jobs.put(None)
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._close_sockets()
        self._logs.flush(everything=True)  # what was held back, before the last line
        log.info("stopped serving on %s", self.url)

    def __enter__(self) -> LinkServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def commander(self) -> str | None:
        """The client id holding the command lease, or None."""
        return self._clients.holder

    @property
    def clients(self) -> int:
        """How many clients are connected."""
        return len(self._clients)

    def _socket(self, kind: int) -> zmq.Socket:
        assert self._ctx is not None
        sock = self._ctx.socket(kind)
        sock.linger = 0
        if self.keys is not None:
            sock.curve_secretkey = self.keys.secret
            sock.curve_publickey = self.keys.public
            sock.curve_server = True
        if ":" in self.host:
            sock.ipv6 = True
        return sock

    def _bind(self, sock: zmq.Socket, port: int) -> int:
        host = f"[{self.host}]" if ":" in self.host else self.host
        try:
            if port:
                sock.bind(f"tcp://{host}:{port}")
                return port
            return sock.bind_to_random_port(f"tcp://{host}")
        except zmq.ZMQError as err:  # the port is taken, or the address is not this machine's
            raise BadArgument(
                f"cannot listen on {host}:{port or 'any port'} ({err.strerror}); check that no "
                "other server uses it (the Link takes PORT, PORT+1 and PORT+2) and that HOST is "
                "an address of this machine"
            ) from None

    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _close_sockets(self) -> None:
        if self._auth is not None:
            self._auth.stop()
            self._auth = None
        if self._ctx is not None:
            self._ctx.destroy(linger=0)
            self._ctx = None

    # ------------------------------------------------------------------------ I/O thread

    def _serve_io(self) -> None:
        """The I/O thread: serve the ROUTER; run a command on the robot here when nothing is
        queued, without the ROUTER (the stand-in serves it if the call takes long)."""
        while not self._stop.is_set():
            try:
                with self._router_lock:
                    job = self._serve(stand_in=False)
                    # Take the robot before letting the ROUTER go, so that a command the
                    # stand-in queues next cannot overtake this one. Nothing runs on the worker
                    # (``_serve`` saw no backlog), so the lock is free; if not, queue it.
                    if job is not None and not self._robot_lock.acquire(blocking=False):
                        self._inline_since = None
                        self._enqueue(job)
                        job = None
                if job is None:
                    continue
                try:
                    reply = self._execute(job)
                finally:
                    self._robot_lock.release()
                    self._inline_since = None
                frame = _frame(reply, job.seq, self._robot_time())
                with self._router_lock:  # the stand-in hands it back within a poll period
                    self._router.send_multipart([job.rid, frame])
            except zmq.ZMQError:
                if self._stop.is_set():
                    return
                self._error("I/O")
            except Exception:  # never let the I/O thread die: it carries the e-stop
                self._error("I/O")

    def _stand_in(self) -> None:
        """Serve the ROUTER while the I/O thread is stuck in a robot call (a wedged URBI send,
        a long advance), so heartbeats and e-stops are answered and commands queue in order."""
        while not self._stop.wait(STAND_IN_AFTER / 2):
            since = self._inline_since
            if since is None or time.monotonic() - since < STAND_IN_AFTER:
                continue
            try:
                with self._router_lock:
                    if self._inline_since is None:  # it returned meanwhile
                        continue
                    self._log.debug(
                        "stand-in turns",
                        "robot call busy for %.3f s: the stand-in serves",
                        time.monotonic() - since,
                    )
                    self._serve(stand_in=True)
            except zmq.ZMQError:
                if self._stop.is_set():
                    return
                self._error("stand-in")
            except Exception:
                self._error("stand-in")

    def _serve(self, stand_in: bool) -> _Job | None:
        """Serve the ROUTER (holding ``_router_lock``) until a request should run on the robot
        from this thread (the I/O thread: returns it, with ``_inline_since`` set) or the I/O
        thread's robot call is over (the stand-in: returns None), or the server stops."""
        poller = self._poller
        wait_ms = max(1, int(STAND_IN_AFTER * 250)) if stand_in else 50
        while not self._stop.is_set():
            if stand_in and self._inline_since is None:
                return None
            poller.poll(wait_ms)
            # Drain both sockets; EVENTS says whether a message waits (no exception per poll).
            while self._replies_in.getsockopt(_EVENTS) & _POLLIN:
                self._router.send_multipart(self._replies_in.recv_multipart())
            while self._router.getsockopt(_EVENTS) & _POLLIN:
                parts = self._router.recv_multipart()
                if len(parts) != 2:
                    self.stats.malformed += 1
                    continue
                job = self._on_frame(parts[0], parts[1])
                if job is None:
                    continue
                if stand_in or self._backlog:  # behind what is queued or running: in order
                    self._enqueue(job)
                    continue
                self._inline_since = job.received
                return job
            now = time.monotonic()
            if now >= self._next_check:  # at most once per period, however many frames came
                if self._clients.expire(now):
                    self._enqueue(self._stop_walk)
                self._logs.flush(now)
                self._next_check = now + 0.05
        return None

    def _send(self, rid: bytes, body, *, ref: int = 0, robot_time: float | None = None) -> None:
        """Send one control message to one client (holding ``_router_lock``: the I/O thread or
        the stand-in)."""
        t = self._robot_time() if robot_time is None else robot_time
        self._router.send_multipart([rid, _frame(body, ref, t)])

    def _robot_time(self) -> float:
        try:
            t = float(self.robot.time())
        except Exception:
            return math.nan
        return t if math.isfinite(t) and t >= 0 else math.nan

    def _on_frame(self, rid: bytes, data: bytes) -> _Job | None:
        """Answer what needs no robot call; a request that does is returned, to be run."""
        try:
            envelope, body = unpack(data)
        except VersionMismatch as err:
            self.stats.refused += 1
            self._log.warning(
                "version refusals", "refused a client that speaks Aibo Link %d.x", err.peer_major
            )
            self._send(
                rid,
                Refused(
                    "version",
                    f"this server speaks Aibo Link {MAJOR}.{MINOR}; the client speaks "
                    f"{err.peer_major}.x. Use a client and server of the same major version.",
                ),
            )
            return None
        except ProtocolError as err:
            self._malformed(rid, data, err)
            return None
        if isinstance(body, Hello):
            self._hello(rid, body)
        elif isinstance(body, Heartbeat):
            if self._known(rid, body.client, body.session, envelope.seq):
                self._send(rid, self._status(body.client), ref=envelope.seq)
        elif isinstance(body, Request):
            self.stats.requests += 1
            if self._known(rid, body.client, body.session, envelope.seq):
                return self._request(rid, envelope.seq, body)
        elif isinstance(body, Bye):
            if body.session == self.session and self._clients.forget(body.client):
                self._enqueue(self._stop_walk)
        else:
            self.stats.malformed += 1
            self._log.debug(
                "ignored messages", "ignored a %s message from a client", envelope.type.name
            )
        return None

    def _malformed(self, rid: bytes, data: bytes, err: ProtocolError) -> None:
        self.stats.malformed += 1
        self._log.warning("malformed messages", "malformed Link message from a client: %s", err)
        try:  # answer a request whose envelope is fine, so its caller does not wait in vain
            envelope = decode(data).envelope
        except ProtocolError:
            return
        if envelope.type == MessageType.REQUEST:
            info = ErrorInfo("InvalidCommand", f"malformed request: {err}")
            self._send(rid, Reply(False, error=info), ref=envelope.seq)
        elif envelope.type == MessageType.HELLO:
            self._send(rid, Refused("malformed", f"malformed hello: {err}"))

    def _hello(self, rid: bytes, hello: Hello) -> None:
        if self._clients.hello(hello.client, hello.name, time.monotonic()):
            self._send(rid, self._welcome())
        else:
            self._send(rid, self._clients.refusal(hello.client))

    def _welcome(self) -> Welcome:
        """The answer to a hello (a method of its own, so a subclass may change it)."""
        return welcome(
            self.robot,
            session=self.session,
            stream_port=self.stream_port,
            camera_port=self.camera_port,
            lockstep=self.lockstep,
            heartbeat=self.heartbeat,
            lease_timeout=self.lease_timeout,
        )

    def _known(self, rid: bytes, client: str, session: str, seq: int) -> bool:
        """Check the session (a restarted server refuses its predecessor's clients) and note
        that the client is alive (refusing an unknown one when the server is full)."""
        if session != self.session:
            self._send(
                rid,
                Refused("session", "this server restarted: say hello again"),
                ref=seq,
            )
            return False
        if not self._clients.seen(client, time.monotonic()):
            self._send(rid, self._clients.refusal(client), ref=seq)
            return False
        return True

    def _status(self, client: str) -> Status:
        lease, holder = self._clients.lease_of(client)
        r = self.robot
        return Status(
            self.session,
            bool(r.connected),
            bool(r.estop_active),
            lease,
            holder,
            float(r.command_expiry),
        )

    def _request(self, rid: bytes, seq: int, req: Request) -> _Job | None:
        """Answer a fast op at once; any other request is returned as a job to run."""
        if req.op not in _FAST_OPS:
            return _Job(rid, seq, req, time.monotonic())
        now = self._robot_time()
        try:
            result = self._fast(req, now)
        except AiboError as err:
            self._send(rid, Reply(False, error=error_info(err)), ref=seq, robot_time=now)
        else:
            self._send(rid, Reply(True, result), ref=seq, robot_time=now)
        return None

    def _fast(self, req: Request, now: float) -> dict[str, Any]:
        """I/O thread: the requests that must never wait behind a queued command."""
        if req.op == "ping":
            return {}  # the answer's envelope carries the robot time
        if req.op == "estop":
            self._log.warning(
                "e-stop presses", "e-stop pressed by client %s", self._clients.name(req.client)
            )
            return {"estop": self._press_estop()}
        if req.op == "snapshot":
            return {"marks": self._streams.republish()}
        if req.op == "take_lease":
            lease, lost = self._clients.take(req.client)
        else:
            lease, lost = self._clients.release(req.client)
        if lost:  # the old commander's motion never carries over
            self._enqueue(self._stop_walk)
        return {"lease": lease}

    def _press_estop(self) -> bool:
        """Press the robot's e-stop from a thread of its own and wait for it at most
        ``_ESTOP_WAIT`` s: a robot latches its e-stop before it sends anything, so even one
        whose link is wedged is latched (refusing motion) by then. Whether it is latched."""
        thread = self._estop_thread
        if thread is None or not thread.is_alive():
            thread = threading.Thread(target=self._estop_robot, name="aibo-link-estop", daemon=True)
            self._estop_thread = thread
            thread.start()
            thread.join(_ESTOP_WAIT)
        # else a press still being sent covers this one: answer at once, without waiting on it
        # again on the thread that serves the ROUTER
        if thread.is_alive():
            self._log.warning(
                "e-stops still sending",
                "the served robot's link is busy: its e-stop is latched, still sending",
            )
        return bool(self.robot.estop_active)

    def _estop_robot(self) -> None:
        try:
            self.robot.estop()
        except AiboError as err:
            self._log.warning("failed e-stops", "e-stop on the served robot: %s", err)

    # ------------------------------------------------------------------------ worker

    def _enqueue(self, job: _Job | Callable[[], None]) -> None:
        """Hand a job to the worker: it runs after every command before it, in order."""
        with self._backlog_lock:
            self._backlog += 1
        self._jobs.put(job)

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                with self._robot_lock:  # after a command still running on the I/O thread
                    reply = self._execute(job) if isinstance(job, _Job) else job()
                if isinstance(job, _Job):
                    frame = _frame(reply, job.seq, self._robot_time())
                    self._replies_out.send_multipart([job.rid, frame])
            except zmq.ZMQError:
                if self._stop.is_set():
                    return
                self._error("worker")
            except Exception:
                self._error("worker")
            finally:
                with self._backlog_lock:
                    self._backlog -= 1

    def _error(self, thread: str) -> None:
        """Log the exception being handled on ``thread`` (it carries on: the next frame may
        cause the same one)."""
        self._log.exception(f"{thread} errors", "Link server %s error", thread)

    def _stop_walk(self) -> None:
        with contextlib.suppress(AiboError):
            self.robot.stop()

    def _execute(self, job: _Job) -> Reply:
        """Run one request on the robot (holding ``_robot_lock``), unless it waited past its
        timeout: a command is never run late."""
        req = job.request
        if time.monotonic() - job.received > req.timeout:
            self.stats.dropped_late += 1
            err: AiboError = Timeout(f"{req.op} (queued on the server)", req.timeout, self.url)
            return Reply(False, error=error_info(err))
        try:
            if OPS[req.op].lease:
                self._clients.admit(req.op, req.client, job.received, self.url)
            result = HANDLERS[req.op](self.robot, req.args, req.blob)
            if req.op == "advance":  # what the commander waits for before it returns
                result["marks"] = self._streams.flush()
        except AiboError as err:
            return Reply(False, error=error_info(err))
        except (TypeError, ValueError) as err:  # a peer that is not our client sent odd args
            return Reply(False, error=ErrorInfo("InvalidCommand", f"{req.op}: {err}"))
        except Exception as err:
            self._log.exception("robot failures", "%s failed on the served robot", req.op)
            return Reply(False, error=ErrorInfo("AiboError", f"the server failed: {err!r}"))
        return Reply(True, result)


# ---------------------------------------------------------------------------- helpers


_OK = encode_control(Reply(True, {}))  # the most common answer, encoded once


def _frame(body, ref: int, robot_time: float) -> bytes:
    """One control message to a client, stamped now."""
    if isinstance(body, Reply) and body.ok and not body.result:
        envelope = Envelope(
            MessageType.REPLY, ref=ref, robot_time=robot_time, send_time=time.time_ns()
        )
        return encode(envelope, _OK)
    return pack(body, ref=ref, robot_time=robot_time, send_time=time.time_ns())
