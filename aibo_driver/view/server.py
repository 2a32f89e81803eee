"""The live view's server: foxglove-sdk's WebSocket server behind :class:`~.front.Front`.

:class:`ViewServer` publishes :class:`~aibo_driver.recording.messages.Record` s, the same
encoded messages a recording holds, each on a channel made on first use from its schema
(:func:`~aibo_driver.recording.messages.schema_of`). ``publish`` never blocks: the SDK copies
the message into each subscriber's bounded queue, and the front contains slow clients.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

from aibo_driver.errors import BadArgument, InvalidCommand
from aibo_driver.recording.messages import Record, schema_of
from aibo_driver.view.front import ClientStats, Front

__all__ = ["DEFAULT_PORT", "ViewServer"]

log = logging.getLogger(__name__)

#: Foxglove's default WebSocket port.
DEFAULT_PORT = 8765
#: Messages the SDK server buffers for its one client, the front (which reads them at once).
_SDK_BACKLOG = 1024


class ViewServer:
    """A Foxglove WebSocket server on ``host:port`` (loopback unless told otherwise; port 0:
    any free one, see :attr:`port`), speaking both ``foxglove.sdk.v1`` and
    ``foxglove.websocket.v1``. ``limit``: message-data frames queued per slow client (images
    are latest-wins). Raises :class:`~aibo_driver.errors.BadArgument` if it cannot listen
    there, or ``port`` is out of range."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        name: str = "aibo",
        limit: int = 256,
    ) -> None:
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise BadArgument(f"port must be 0..65535: {port!r}")
        import foxglove

        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._sdk = foxglove.start_server(
            name=name,
            host="127.0.0.1",
            port=0,
            context=self._context,
            message_backlog_size=_SDK_BACKLOG,
        )
        try:
            self._front = Front(host, port, self._sdk.port, limit=limit)
        except BaseException:
            self._sdk.stop()
            raise
        self.host = host
        self.port = self._front.port
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.published = 0
        log.info("aibo view: ws://%s:%d (foxglove.websocket.v1, foxglove.sdk.v1)", host, self.port)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def publish(self, record: Record, metadata: dict[str, str] | None = None) -> None:
        """Send ``record`` to the clients subscribed to its topic (nothing if none are); never
        blocks. ``metadata``: the channel's, when this is its first message. Raises
        :class:`~aibo_driver.errors.InvalidCommand` if the server is closed or the schema is
        unknown."""
        channel = self._channels.get(record.topic)
        if channel is None:
            channel = self._channel(record, metadata)
        channel.log(record.data, log_time=record.ns)
        self.published += 1

    def _channel(self, record: Record, metadata: dict[str, str] | None) -> Any:
        fmt = schema_of(record.schema)
        with self._lock:
            if self._closed:
                raise InvalidCommand("the view server is closed")
            channel = self._channels.get(record.topic)
            if channel is None:
                fox = self._foxglove
                channel = fox.Channel(
                    record.topic,
                    schema=fox.Schema(name=fmt.name, encoding=fmt.encoding, data=fmt.data),
                    message_encoding=fmt.message_encoding,
                    context=self._context,
                    metadata=metadata or {},
                )
                self._channels[record.topic] = channel
            return channel

    def clients(self) -> list[ClientStats]:
        """The connected clients: subprotocol, frames sent, images replaced, frames dropped."""
        return self._front.stats()

    def close(self) -> None:
        """Stop both servers (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._front.close()
        self._sdk.stop()
        for channel in self._channels.values():
            channel.close()

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
