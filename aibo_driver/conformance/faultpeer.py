"""A fault injector: a loopback TCP proxy that corrupts what a real URBI server sends.

The client connects to the proxy; the proxy connects to the real server (a robot or an
emulator) and passes the client's bytes through untouched. The server's bytes are framed with
the project's URBI codec and re-encoded (byte-exact for URBI 1.0 rev 153). After
``start_after`` stream messages (tags ``drvS...``, ``drvC...``, ``drvA...``), every
``every``-th stream message is damaged by the next fault of ``faults`` that fits it. Replies to
requests are never damaged, nor eaten by a truncated binary (the proxy pads the binary before a
reply), so a client that resynchronises keeps its link.

:meth:`CorruptingProxy.stall` stops passing the client's bytes on (and reading them), so that
the client's sends block once the socket buffers are full: a wedged link, as a robot that
stopped reading leaves it. (``faults=()`` passes the server's bytes untouched.)
"""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Callable

from protocols.errors import ProtocolError
from protocols.urbi import ImageMessage, ListMessage, Message, UrbiDecoder, encode

STREAM_TAGS = ("drvS", "drvC", "drvA")  # prefixes: the driver adds the connection's id


def bad_prefix(msg: Message, data: bytes) -> bytes:
    """The first byte of the prefix replaced: the line no longer starts a message."""
    return b"{" + data[1:]


def garbage_line(msg: Message, data: bytes) -> bytes:
    """Bytes that follow no protocol, then the intact message."""
    return b"\x00\x13 line noise \xff\xfe\n" + data


def truncated_list(msg: Message, data: bytes) -> bytes:
    """A list payload cut before its closing bracket (a partial write)."""
    if isinstance(msg, ListMessage):
        return data.rstrip(b"\n")[:-1] + b"\n"
    return garbage_line(msg, data)


def truncated_binary(msg: Message, data: bytes) -> bytes:
    """A JPEG payload that stops half-way: the header promises more than comes, so whatever
    follows is read as the rest of the image (the proxy pads before the next reply)."""
    return data[: len(data) - len(msg.data) // 2]


def huge_binary(msg: Message, data: bytes) -> bytes:
    """A BIN header with an absurd size (a flipped digit)."""
    return b"[%08d:%s] BIN 99999999999 jpeg 208 160\n" % (msg.time_ms, msg.tag.encode())


ALL_FAULTS: tuple[Callable[[Message, bytes], bytes], ...] = (
    bad_prefix,
    garbage_line,
    truncated_list,
    truncated_binary,
    huge_binary,
)


class CorruptingProxy:
    """One-connection-at-a-time proxy to ``upstream`` that damages stream messages."""

    def __init__(
        self,
        upstream: tuple[str, int],
        faults: tuple[Callable[[Message, bytes], bytes], ...] = ALL_FAULTS,
        start_after: int = 20,
        every: int = 7,
        recv_buffer: int | None = None,
    ) -> None:
        self.upstream = upstream
        self.faults = list(faults)
        self.start_after = start_after
        self.every = every
        self.injected: list[str] = []
        self.last_fault_time_ms = 0
        self._listener = socket.create_server(("127.0.0.1", 0))
        if recv_buffer is not None:  # small: a stalled client's sends block sooner
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, recv_buffer)
        self._flowing = threading.Event()
        self._flowing.set()
        self.port = self._listener.getsockname()[1]
        self._sockets: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._stopping = False
        self._stream_count = 0
        self._swallow = 0  # bytes a truncated binary still expects

    def start(self) -> CorruptingProxy:
        self._spawn(self._accept_loop)
        return self

    def stop(self) -> None:
        self._stopping = True
        self._flowing.set()
        with contextlib.suppress(OSError):
            self._listener.close()
        for sock in self._sockets:
            with contextlib.suppress(OSError):
                sock.shutdown(socket.SHUT_RDWR)
            sock.close()
        for thread in self._threads:
            thread.join(timeout=2.0)

    def __enter__(self) -> CorruptingProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stall(self) -> None:
        """Stop reading what the client sends (its sends block when the buffers fill)."""
        self._flowing.clear()

    def resume(self) -> None:
        self._flowing.set()

    @property
    def done(self) -> bool:
        """True once every fault was injected."""
        return not self.faults

    def _spawn(self, target, *args) -> None:
        thread = threading.Thread(target=target, args=args, daemon=True)
        self._threads.append(thread)
        thread.start()

    def _accept_loop(self) -> None:
        self._listener.settimeout(0.05)  # a closed listener does not wake accept() on Linux
        while not self._stopping:
            try:
                client, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            client.settimeout(None)
            server = socket.create_connection(self.upstream, timeout=5.0)
            server.settimeout(None)
            self._sockets += [client, server]
            self._spawn(self._pipe, client, server)
            self._spawn(self._corrupt, server, client)

    def _pipe(self, src: socket.socket, dst: socket.socket) -> None:
        """Client -> server, untouched (unless stalled)."""
        with contextlib.suppress(OSError):
            while self._flowing.wait() and (data := src.recv(65536)):
                dst.sendall(data)
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)

    def _corrupt(self, src: socket.socket, dst: socket.socket) -> None:
        """Server -> client, re-framed message by message, some damaged."""
        decoder = UrbiDecoder()
        with contextlib.suppress(OSError):
            while data := src.recv(65536):
                decoder.feed(data)
                out = []
                while True:
                    try:
                        msg = decoder.next_message()
                    except ProtocolError:  # the real server sent something odd: pass nothing
                        continue
                    if msg is None:
                        break
                    out.append(self._maybe_damage(msg, encode(msg)))
                dst.sendall(b"".join(out))
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)

    def _maybe_damage(self, msg: Message, data: bytes) -> bytes:
        if not (msg.tag or "").startswith(STREAM_TAGS):
            # A truncated binary swallows what follows; a reply must not be part of it.
            filler, self._swallow = b"\x00" * self._swallow, 0
            return filler + data
        if self._swallow:
            self._swallow = max(0, self._swallow - len(data))
        if not self.faults:
            return data
        self._stream_count += 1
        n = self._stream_count - self.start_after
        if n <= 0 or n % self.every or not self._fits(self.faults[0], msg):
            return data
        fault = self.faults.pop(0)
        self.injected.append(fault.__name__)
        self.last_fault_time_ms = msg.time_ms
        damaged = fault(msg, data)
        if fault is truncated_binary:
            self._swallow = len(data) - len(damaged)
        return damaged

    @staticmethod
    def _fits(fault, msg: Message) -> bool:
        if fault is truncated_binary:
            return isinstance(msg, ImageMessage) and msg.format == "jpeg"
        if fault is truncated_list:
            return isinstance(msg, ListMessage)
        return True
