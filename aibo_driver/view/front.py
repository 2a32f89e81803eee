"""The front door of ``aibo view``: accepts both names of the Foxglove WebSocket protocol and
keeps a slow client from holding anything up.

foxglove-sdk's server (0.30) accepts only the subprotocol name ``foxglove.sdk.v1`` and answers
HTTP 400 to a client that offers only ``foxglove.websocket.v1`` (older Foxglove, Lichtblick,
``@foxglove/ws-protocol`` 0.8), although the two names are one protocol. So the SDK's server
listens on a private loopback port and :class:`Front` listens where the user asked: it accepts
a client offering either name, opens its own connection to the SDK server as
``foxglove.sdk.v1`` and relays every frame unchanged, both ways.

The relay is also where a slow client is contained. Frames from the SDK server are read at
once, whatever the client does, into a per-client :class:`Outbox`: the newest frame of each
image subscription replaces the one not yet sent (latest wins), other message data queue up to
``limit`` frames (the oldest dropped beyond), and the protocol's text frames (advertise,
status...) always go through. A client that stops reading therefore costs at most ``limit``
frames plus one image per subscription, and the SDK server, the robot and the brain never
wait for it.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import json
import logging
import socket
import struct
import threading
from dataclasses import dataclass
from typing import Any

from aibo_driver.errors import BadArgument, WrongState
from aibo_driver.recording.messages import IMAGE_SCHEMAS  # a client gets only the newest image

__all__ = ["IMAGE_SCHEMAS", "SUBPROTOCOLS", "ClientStats", "Front", "Outbox"]

log = logging.getLogger(__name__)

#: The protocol's two names, the SDK's first (what the front asks of the SDK server).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
_MESSAGE_DATA = 0x01  # server -> client binary opcode: u32 subscription id, u64 log time, data
_SNDBUF = 128 * 1024  # bytes the kernel holds for one client: ~0.4 s of every channel
#: The largest frame a client may send (its ops are small JSON; a client publishing big
#: messages is not what the view is for).
CLIENT_MAX_SIZE = 1 << 20
_FRAMES_PER_LIMIT = 4  # protocol frames queued for a client, per message-data frame of limit
_START_TIMEOUT = 10.0  # s for the front's thread to listen
_CONNECT_TIMEOUT = 10.0  # s for the SDK server to accept the front's connection


@dataclass(slots=True)
class ClientStats:
    """One client of the front: frames sent to it, and frames dropped for it (images replaced
    by newer ones, other message data beyond the queue's limit)."""

    subprotocol: str
    sent: int = 0
    images_replaced: int = 0
    dropped: int = 0
    queued: int = 0  # frames waiting for it now
    most_queued: int = 0  # the most that ever waited


class Outbox:
    """What waits for one client: text frames in order, message data in order up to ``limit``
    frames (dropping the oldest), and one newest frame per image subscription. Not
    thread-safe: the front's event loop owns it."""

    def __init__(self, stats: ClientStats, limit: int = 256) -> None:
        self.stats = stats
        self.limit = limit
        #: protocol frames (text, other binary ops) past which the client is too far behind
        self.frame_limit = _FRAMES_PER_LIMIT * limit
        self._items: collections.deque[tuple[str, Any]] = collections.deque()
        self._latest: dict[int, bytes] = {}
        self._data = 0  # message-data frames in _items
        self._frames = 0  # protocol frames in _items
        self._ready = asyncio.Event()
        self.image_subscriptions: set[int] = set()

    def __len__(self) -> int:
        return len(self._items)

    def put(self, frame: str | bytes) -> bool:
        """Queue ``frame``; False once more than :attr:`frame_limit` protocol frames wait (they
        cannot be dropped without breaking the session: the caller drops the client)."""
        if isinstance(frame, bytes) and len(frame) >= 13 and frame[0] == _MESSAGE_DATA:
            (sub,) = struct.unpack_from("<I", frame, 1)
            if sub in self.image_subscriptions:
                if sub in self._latest:
                    self.stats.images_replaced += 1
                else:
                    self._items.append(("image", sub))
                self._latest[sub] = frame
            else:
                self._items.append(("data", frame))
                self._data += 1
                if self._data > self.limit:
                    self._drop_oldest_data()
        else:
            self._items.append(("frame", frame))
            self._frames += 1
        self.stats.queued = len(self._items)
        self.stats.most_queued = max(self.stats.most_queued, self.stats.queued)
        self._ready.set()
        return self._frames <= self.frame_limit

    def _drop_oldest_data(self) -> None:
        for i, (kind, _) in enumerate(self._items):
            if kind == "data":
                del self._items[i]
                self._data -= 1
                self.stats.dropped += 1
                return

    async def get(self) -> str | bytes:
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        kind, item = self._items.popleft()
        self.stats.queued = len(self._items)
        if kind == "image":
            return self._latest.pop(item)
        if kind == "data":
            self._data -= 1
        else:
            self._frames -= 1
        return item


class Front:
    """Listens on ``host:port`` (0: any free port; see :attr:`port`) in its own thread and
    relays each client to the SDK server on ``127.0.0.1:upstream_port`` (see the module
    docstring). ``limit``: message-data frames queued per client. Raises
    :class:`~aibo_driver.errors.BadArgument` if it cannot listen there (the port is taken, the
    host is not this machine's), :class:`~aibo_driver.errors.WrongState` if its thread is not
    listening within 10 s."""

    def __init__(self, host: str, port: int, upstream_port: int, *, limit: int = 256) -> None:
        import websockets  # noqa: F401  (a core dependency; checked before the thread starts)

        self._upstream = f"ws://127.0.0.1:{upstream_port}"
        self._limit = limit
        self.clients: list[ClientStats] = []
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stopped: asyncio.Event | None = None
        self.port = 0
        self._thread = threading.Thread(
            target=self._run, args=(host, port), name="aibo-view-front", daemon=True
        )
        self._thread.start()
        if not self._ready.wait(_START_TIMEOUT):
            self.close()
            raise WrongState(f"aibo view: the front on {host}:{port} did not start within "
                             f"{_START_TIMEOUT:g} s")
        if self._error is not None:
            self._thread.join(5.0)
            raise BadArgument(f"aibo view cannot listen on {host}:{port}: {self._error}")

    def _run(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._serve(host, port))
        finally:
            self._loop.close()

    async def _serve(self, host: str, port: int) -> None:
        from websockets.asyncio.server import serve

        self._stopped = asyncio.Event()
        try:
            server = await serve(
                self._client,
                host,
                port,
                subprotocols=list(SUBPROTOCOLS),  # type: ignore[arg-type]
                compression=None,
                max_size=CLIENT_MAX_SIZE,
            )
        except OSError as err:
            self._error = err
            self._ready.set()
            return
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        async with server:
            await self._stopped.wait()
            server.close()

    async def _client(self, client: Any) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed, WebSocketException

        name = client.subprotocol  # websockets refused a client offering neither (HTTP 400)
        sock = client.transport.get_extra_info("socket")
        if sock is not None:  # a few frames in the kernel, not megabytes of stale ones
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SNDBUF)
        stats = ClientStats(name)
        self.clients.append(stats)
        outbox = Outbox(stats, self._limit)
        channels: dict[int, str] = {}  # advertised channel id -> schema name
        subs: dict[int, int] = {}  # the client's subscription id -> channel id
        try:
            async with connect(
                self._upstream, subprotocols=[SUBPROTOCOLS[0]],  # type: ignore[list-item]
                compression=None, max_size=None, open_timeout=_CONNECT_TIMEOUT,
            ) as upstream:

                async def down() -> None:  # SDK server -> outbox: never waits for the client
                    async for frame in upstream:
                        if isinstance(frame, str):
                            _note_server(frame, channels)
                        if not outbox.put(frame):
                            log.warning("aibo view: client (%s) %d protocol frames behind; "
                                        "dropped", name, outbox.frame_limit)
                            return

                async def send() -> None:  # outbox -> client, as fast as it reads
                    while True:
                        await client.send(await outbox.get())
                        stats.sent += 1

                async def up() -> None:  # client -> SDK server
                    async for frame in client:
                        if isinstance(frame, str):
                            _note_client(frame, subs)
                            outbox.image_subscriptions = {
                                s for s, c in subs.items() if channels.get(c) in IMAGE_SCHEMAS
                            }
                        await upstream.send(frame)

                tasks = [asyncio.ensure_future(t()) for t in (down, send, up)]
                try:
                    await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    for task in tasks:
                        task.cancel()
                    for task in tasks:
                        with contextlib.suppress(asyncio.CancelledError, ConnectionClosed):
                            await task
        except (OSError, ConnectionClosed) as err:
            log.info("aibo view: client (%s) gone: %s", name, err)
        except (TimeoutError, WebSocketException) as err:  # the SDK server refused or hung
            log.warning("aibo view: cannot relay client (%s) to the SDK server: %s", name, err)
        finally:
            with contextlib.suppress(ValueError):
                self.clients.remove(stats)

    def stats(self) -> list[ClientStats]:
        """The connected clients' counters (a copy)."""
        return [dataclasses.replace(s) for s in list(self.clients)]

    def close(self) -> None:
        """Stop listening and drop the clients (idempotent)."""
        if self._stopped is not None and not self._loop.is_closed():
            with contextlib.suppress(RuntimeError):
                self._loop.call_soon_threadsafe(self._stopped.set)
        self._thread.join(5.0)


def _json_object(text: str) -> dict[str, Any] | None:
    """A text frame as a JSON object, or None (the front only watches; the SDK judges frames)."""
    try:
        msg = json.loads(text)
    except ValueError:
        return None
    return msg if isinstance(msg, dict) else None


def _list(msg: dict[str, Any], key: str) -> list[Any]:
    """``msg[key]`` if it is a list, else nothing (a malformed op is the SDK's to refuse)."""
    value = msg.get(key)
    return value if isinstance(value, list) else []


def _id(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _note_server(text: str, channels: dict[int, str]) -> None:
    """Advertised and removed channels (their schema names say which carry images)."""
    msg = _json_object(text)
    if msg is None:
        return
    if msg.get("op") == "advertise":
        for ch in _list(msg, "channels"):
            if isinstance(ch, dict) and (cid := _id(ch.get("id"))) is not None:
                channels[cid] = str(ch.get("schemaName", ""))
    elif msg.get("op") == "unadvertise":
        for cid in _list(msg, "channelIds"):
            if _id(cid) is not None:
                channels.pop(cid, None)


def _note_client(text: str, subs: dict[int, int]) -> None:
    """The client's subscriptions (subscription id -> channel id); ids that are not integers
    are ignored."""
    msg = _json_object(text)
    if msg is None:
        return
    if msg.get("op") == "subscribe":
        for sub in _list(msg, "subscriptions"):
            if isinstance(sub, dict) and (sid := _id(sub.get("id"))) is not None:
                cid = _id(sub.get("channelId"))
                subs[sid] = -1 if cid is None else cid
    elif msg.get("op") == "unsubscribe":
        for sid in _list(msg, "subscriptionIds"):
            if _id(sid) is not None:
                subs.pop(sid, None)
