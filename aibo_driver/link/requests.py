"""Requests of a ``link://`` robot: on a small pool of DEALER sockets, one call per socket.

The first request of a connection is the hello (:meth:`RequestPool.hello`), on a socket of
its own that then carries the heartbeats.

A call takes a socket from the pool (so an e-stop never queues behind a long ``advance`` on
another thread), sends one REQUEST and waits for the answer whose ``ref`` is its ``seq``. A
socket whose call timed out is closed, not reused, so a late request can never be delivered
after its caller gave up, and late answers are recognised by their ``ref`` (Lazy Pirate).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import zmq
from zmq.utils.monitor import recv_monitor_message

from aibo_driver import errors
from aibo_driver.errors import (
    AiboError,
    LinkRefused,
    LinkServerLost,
    LinkVersionError,
    Timeout,
)
from aibo_driver.link.keys import ClientKeys
from aibo_driver.url import LinkUrl
from protocols.link import (
    MAJOR,
    MAX_FRAME,
    MINOR,
    SENSOR_FIELDS,
    Envelope,
    ErrorInfo,
    MessageType,
    ProtocolError,
    Refused,
    Request,
    VersionMismatch,
    Welcome,
    digest,
    pack,
    unpack,
)
from protocols.link.control import encode_control
from protocols.link.envelope import encode

__all__ = ["RequestPool", "check_welcome", "remote_error", "request_frame"]

log = logging.getLogger(__name__)

_POOL_SIZE = 8
_HANDSHAKE_FAILED = (
    zmq.EVENT_HANDSHAKE_FAILED_AUTH
    | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
    | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
)


class RequestPool:
    """DEALER sockets to one server. ``decode(data)`` is ``(envelope, body)``, or
    ``(None, None)`` for a malformed answer (which it counts)."""

    def __init__(
        self,
        ctx: zmq.Context,
        url: LinkUrl,
        keys: ClientKeys | None,
        decode: Callable[[Any], tuple[Any, Any]],
    ) -> None:
        self._ctx = ctx
        self._url = url
        self._keys = keys
        self._decode = decode
        self._pool: list[zmq.Socket] = []
        self._lock = threading.Lock()
        self.closing = False

    def exchange(self, frame: bytes, seq: int, op: str, timeout: float) -> tuple[Envelope, Any]:
        """Send ``frame`` (request number ``seq``) and return the answer to it; :class:`Timeout`
        after ``timeout`` s, :class:`LinkServerLost` if no server is connected."""
        sock = self._get()
        healthy = False
        try:
            deadline = time.monotonic() + timeout
            ms = max(1, int(1000 * timeout))
            sock.setsockopt(zmq.SNDTIMEO, ms)  # (not sock.sndtimeo = ...: 10x slower)
            sock.setsockopt(zmq.RCVTIMEO, ms)
            try:
                sock.send(frame)
            except zmq.Again:
                raise LinkServerLost(self._url.text, "no connection to the server") from None
            while True:
                try:
                    data = sock.recv()
                except zmq.Again:
                    raise Timeout(op, timeout, self._url.text) from None
                envelope, body = self._decode(data)
                if body is not None and envelope.ref == seq:
                    healthy = True
                    return envelope, body
                # damaged, or the late answer to a call that timed out: wait on, not longer
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise Timeout(op, timeout, self._url.text)
                sock.setsockopt(zmq.RCVTIMEO, max(1, int(1000 * remaining)))
        finally:
            self._put(sock, healthy)

    def hello(
        self, hello: bytes, timeout: float, on_malformed: Callable[[ProtocolError], None]
    ) -> tuple[zmq.Socket, Welcome, float]:
        """Send the ``hello`` frame on a fresh socket and return the socket, the server's
        welcome and its robot time. ``on_malformed(err)`` hears of an answer that does not
        decode. Raises :class:`~aibo_driver.errors.LinkVersionError` for a server of another
        version, :class:`~aibo_driver.errors.LinkRefused` if it refuses this client (its
        CURVE key, say) and :class:`~aibo_driver.errors.LinkServerLost` if nobody answers
        within ``timeout`` s."""
        url = self._url.text
        sock = self.dealer(immediate=False, connect=False)
        monitor = sock.get_monitor_socket(_HANDSHAKE_FAILED)  # before connecting: no event lost
        try:
            sock.connect(self._url.endpoint)
            poller = zmq.Poller()
            poller.register(sock, zmq.POLLIN)
            poller.register(monitor, zmq.POLLIN)
            deadline = time.monotonic() + timeout
            pending: bytes | None = hello
            while (remaining := deadline - time.monotonic()) > 0:
                if pending is not None:  # a failed handshake leaves no pipe to queue it on
                    with contextlib.suppress(zmq.Again):
                        sock.send(pending, zmq.NOBLOCK)
                        pending = None
                events = dict(poller.poll(min(100, int(1000 * remaining) + 1)))
                if monitor in events:
                    _handshake_failed(url, recv_monitor_message(monitor))
                if sock in events:
                    welcome, robot_time = _answer_to_hello(url, sock.recv(), on_malformed)
                    if welcome is not None:
                        return sock, welcome, robot_time
            raise LinkServerLost(url, f"no answer to hello within {timeout:.1f} s")
        except BaseException:
            monitor.close(linger=0)
            sock.close(linger=0)
            raise
        finally:
            if not sock.closed:
                sock.disable_monitor()
                monitor.close(linger=0)

    def drain(self) -> None:
        """Close every pooled socket (a reconnect, or closing)."""
        with self._lock:
            for sock in self._pool:
                sock.close(linger=0)
            self._pool.clear()

    def dealer(self, immediate: bool, connect: bool = True) -> zmq.Socket:
        """A new DEALER to the server (``immediate``: it queues nothing while disconnected)."""
        sock = self._ctx.socket(zmq.DEALER)
        sock.linger = 0
        sock.immediate = immediate
        sock.reconnect_ivl = 100
        sock.reconnect_ivl_max = 2000
        sock.maxmsgsize = MAX_FRAME
        self.secure(sock)
        if connect:
            sock.connect(self._url.endpoint)
        return sock

    def secure(self, sock: zmq.Socket) -> None:
        """Set a new socket's address family and CURVE keys for this server."""
        if ":" in self._url.host:
            sock.ipv6 = True
        if self._keys is not None:
            sock.curve_secretkey = self._keys.secret
            sock.curve_publickey = self._keys.public
            sock.curve_serverkey = self._keys.server

    def _get(self) -> zmq.Socket:
        with self._lock:
            if self._pool:
                return self._pool.pop()
        return self.dealer(immediate=True)

    def _put(self, sock: zmq.Socket, healthy: bool) -> None:
        if healthy and not self.closing:
            with self._lock:
                if len(self._pool) < _POOL_SIZE:
                    self._pool.append(sock)
                    return
        sock.close(linger=0)


def request_frame(
    client: str,
    session: str,
    seq: int,
    op: str,
    args: dict[str, Any] | None,
    blob: bytes,
    timeout: float,
) -> bytes:
    """The REQUEST frame of one call, stamped now."""
    if args or blob:
        request = Request(client, session, op, args or {}, timeout, blob)
        return pack(request, seq=seq, send_time=time.time_ns())
    body = _plain_request(client, session, op, timeout)  # pings, stops...: the same every time
    return encode(Envelope(MessageType.REQUEST, seq=seq, send_time=time.time_ns()), body)


@functools.lru_cache(maxsize=64)
def _plain_request(client: str, session: str, op: str, timeout: float) -> bytes:
    """The body of a request without arguments (made once per session, op and timeout)."""
    return encode_control(Request(client, session, op, {}, timeout))


def remote_error(info: ErrorInfo) -> AiboError:
    """The error the served robot raised, rebuilt here with its message and attributes."""
    cls = getattr(errors, info.type, None) if info.type in errors.__all__ else None
    if not (isinstance(cls, type) and issubclass(cls, AiboError)):
        cls = errors.PersistentError
    err = cls.__new__(cls)
    Exception.__init__(err, info.message)
    for key, value in info.attrs.items():
        if key.isidentifier() and not key.startswith("_"):
            setattr(err, key, value)
    return err


def check_welcome(url: str, welcome: Welcome) -> bool:
    """Whether this client can use the observation vectors of the server that sent
    ``welcome`` (else it computes them from the streams; both cases are logged). Raises
    :class:`~aibo_driver.errors.LinkVersionError` for a server of another major version or
    another sensor layout."""
    if not welcome.version.startswith(f"{MAJOR}."):
        raise LinkVersionError(url, f"the server speaks Aibo Link {welcome.version}")
    streams = {s.name: s for s in welcome.streams}
    sensors = streams.get("sensors")
    if sensors is None or sensors.fields != SENSOR_FIELDS:
        raise LinkVersionError(
            url,
            f"the server's sensor layout differs from this client's body model "
            f"(server {welcome.body.get('digest')}, here {digest()})",
        )
    if welcome.body.get("digest") != digest():
        log.warning(
            "%s has another ERS-7 body model (%s, here %s): limits may differ",
            url,
            welcome.body.get("digest"),
            digest(),
        )
    from aibo_driver.perception.perceiver import Observation

    observation = streams.get("observation")
    usable = observation is not None and observation.fields == Observation.FIELDS
    if not usable:
        log.warning(
            "%s sends no observation vectors of this client's layout (v%d): computing "
            "them here from the streams",
            url,
            Observation.VERSION,
        )
    return usable


def _answer_to_hello(
    url: str, data: bytes, on_malformed: Callable[[ProtocolError], None]
) -> tuple[Welcome | None, float]:
    try:
        envelope, body = unpack(data)
    except VersionMismatch as err:
        raise LinkVersionError(
            url, f"the server speaks Aibo Link {err.peer_major}.x, this client {MAJOR}.{MINOR}"
        ) from None
    except ProtocolError as err:
        on_malformed(err)
        return None, math.nan
    if isinstance(body, Refused):
        if body.code == "version":
            raise LinkVersionError(url, body.reason)
        raise LinkRefused(url, body.reason)
    if isinstance(body, Welcome):
        return body, envelope.robot_time
    return None, math.nan  # a stale answer from before


def _handshake_failed(url: str, event: dict[str, Any]) -> None:
    if event["event"] == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
        raise LinkRefused(
            url,
            f"it does not allow this client's CURVE key (status {event['value']}). Copy the "
            "client's public key file (DIR/client.key) into the server's allow-list "
            "directory (DIR/allowed/) and restart `aibo serve`.",
        )
    raise LinkRefused(
        url,
        "the security handshake failed: either the server uses CURVE and this URL names no "
        "keys (add ?keys=DIR), or this URL names keys and the server runs without them, or "
        "DIR/server.key is not this server's key",
    )
