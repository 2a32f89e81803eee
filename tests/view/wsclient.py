"""A Foxglove WebSocket client for the tests, on the `websockets` library: it speaks the
protocol's text ops (serverInfo, advertise, subscribe) and decodes message-data frames."""

import asyncio
import json
import socket
import struct
import time
from dataclasses import dataclass, field

import websockets

MESSAGE_DATA = 0x01


@dataclass
class Received:
    topic: str
    schema: str
    log_time: int
    data: bytes
    wall: float  # time.monotonic() when it arrived


@dataclass
class Session:
    subprotocol: str
    server_info: dict
    channels: dict = field(default_factory=dict)  # channel id -> advertised channel


async def open_session(port, subprotocols, topics=None, wait_for=(), timeout=20.0,
                       rcvbuf=None):
    """Connect, collect the advertised channels until every topic of ``wait_for`` is there,
    subscribe to ``topics`` (None: all advertised). ``rcvbuf``: the socket's receive buffer
    (small: a client that stops reading pushes back at once, not after the kernel's megabytes).
    Returns (websocket, session, subs)."""
    sock = None
    if rcvbuf is not None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        sock.connect(("127.0.0.1", port))
    ws = await websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=subprotocols,
                                  max_size=None, compression=None, sock=sock, max_queue=4)
    info = json.loads(await asyncio.wait_for(ws.recv(), timeout))
    assert info["op"] == "serverInfo"
    session = Session(ws.subprotocol, info)
    deadline = time.monotonic() + timeout
    while not set(wait_for) <= {c["topic"] for c in session.channels.values()}:
        msg = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
        if isinstance(msg, str):
            op = json.loads(msg)
            if op["op"] == "advertise":
                for ch in op["channels"]:
                    session.channels[ch["id"]] = ch
    wanted = [c for c in session.channels.values() if topics is None or c["topic"] in topics]
    subs = {i: c for i, c in enumerate(wanted)}
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
    return ws, session, subs


async def receive(ws, subs, seconds, until=None):
    """Message data for ``seconds`` (or until ``until(list)`` is true)."""
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not (until and until(got)):
        try:
            msg = await asyncio.wait_for(ws.recv(), max(0.01, deadline - time.monotonic()))
        except TimeoutError:
            break
        if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
            sub, log_time = struct.unpack_from("<IQ", msg, 1)
            ch = subs[sub]
            got.append(Received(ch["topic"], ch["schemaName"], log_time, msg[13:],
                                time.monotonic()))
    return got
