"""The client side of the Aibo Link's PUB streams: one receiver thread for a ``link://`` robot.

It reads the two SUB sockets into the same latest-wins slots and audio fan-out as
:class:`~aibo_driver.robot.Robot`. Of the camera frames queued on its socket it decodes only
the newest (latest wins); every message of the streams socket is decoded, in order. Each
message goes in once: the per-stream sequence numbers drop repeats (a snapshot) and count what
was lost, and the marks of an ``advance`` or a snapshot are reached only once the data is in.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import zmq

from aibo_driver.clock import RobotClock
from aibo_driver.streams import AudioStream, LatestSlot
from aibo_driver.types import CameraFrame, SensorFrame
from protocols.link import (
    MAX_FRAME,
    AudioBlock,
    CameraImage,
    SensorSample,
    Stream,
    Vector,
    topic,
)
from protocols.link.session import Liveness, StreamSeqs

__all__ = ["StreamReceiver"]

_EVENTS, _POLLIN = int(zmq.EVENTS), int(zmq.POLLIN)  # plain ints: enum flag arithmetic is slow
_BATCH = 64  # messages read from one socket before looking at the other (= camera RCVHWM)


class StreamReceiver:
    """The streams of one served robot, as the driver's types. ``secure(sock)`` sets a new
    socket's CURVE keys; ``decode(data)`` is ``(envelope, body)``, or ``(None, None)`` for a
    malformed message (which it counts); ``liveness`` hears of every message received."""

    def __init__(
        self,
        ctx: zmq.Context,
        secure: Callable[[zmq.Socket], None],
        decode: Callable[[Any], tuple[Any, Any]],
        clock: RobotClock,
        liveness: Liveness,
    ) -> None:
        self.sensors: LatestSlot[SensorFrame] = LatestSlot()
        self.camera: LatestSlot[CameraFrame] = LatestSlot()
        self.observation: LatestSlot[tuple[float, ...]] = LatestSlot()
        self.audio = AudioStream()
        self.bytes = 0
        self.messages = 0
        self.ready = threading.Event()  # set once subscribed to the newest endpoints
        self._ctx = ctx
        self._secure = secure
        self._decode = decode
        self._clock = clock
        self._liveness = liveness
        self._cond = threading.Condition()
        self._seqs = StreamSeqs()  # guarded by _cond
        self._endpoints: tuple[str, str] = ("", "")
        self._version = 0

    def connect(self, streams_endpoint: str, camera_endpoint: str) -> None:
        """Subscribe (again) with fresh SUB sockets: the ports may have changed, and the old
        sockets may sit in a long reconnect backoff."""
        self.ready.clear()
        self._endpoints = (streams_endpoint, camera_endpoint)
        self._version += 1

    def reset_numbering(self) -> None:
        """A new server session: its streams count from 1 again."""
        with self._cond:
            self._seqs.reset()

    def wait_marks(self, marks: dict[str, int], timeout: float) -> bool:
        """Wait until every stream named in ``marks`` has delivered the message numbered so."""
        wanted = {}
        for name, seq in marks.items():
            with contextlib.suppress(KeyError):
                wanted[Stream[name.upper()]] = int(seq)
        with self._cond:
            return self._cond.wait_for(lambda: self._seqs.reached(wanted), timeout)

    def gaps(self) -> dict[str, int]:
        """Link messages each stream lost (or, on the camera, skipped to the newest)."""
        with self._cond:
            gaps = dict(self._seqs.gaps)
        return {s.name.lower(): gaps.get(s, 0) for s in Stream if s}

    def run(self, closing: Callable[[], bool]) -> None:
        """The receiver thread: until ``closing()`` or the context ends."""
        subs: list[zmq.Socket] = []
        poller = zmq.Poller()
        version = -1
        try:
            while not closing():
                if version != self._version:
                    for sock in subs:
                        poller.unregister(sock)
                        sock.close(linger=0)
                    version = self._version
                    subs = self._subscribe()
                    for sock in subs:
                        poller.register(sock, zmq.POLLIN)
                    self.ready.set()
                poller.poll(100)
                streams, camera = subs
                # At most _BATCH messages per socket per round, so that a flood on one socket
                # can neither starve the other nor keep this loop from decoding anything.
                for _ in range(_BATCH):  # every message, in order
                    if not streams.getsockopt(_EVENTS) & _POLLIN:
                        break
                    self._on_data(streams.recv(copy=False).buffer)
                newest = None
                for _ in range(_BATCH):  # latest wins: skip to the newest frame
                    if not camera.getsockopt(_EVENTS) & _POLLIN:
                        break
                    newest = camera.recv(copy=False)
                    self.bytes += len(newest.buffer)
                    self.messages += 1
                if newest is not None:
                    self._on_data(newest.buffer, counted=True)
        except zmq.ContextTerminated:
            pass
        finally:
            for sock in subs:
                sock.close(linger=0)

    def _subscribe(self) -> list[zmq.Socket]:
        streams_endpoint, camera_endpoint = self._endpoints
        streams = self._ctx.socket(zmq.SUB)
        camera = self._ctx.socket(zmq.SUB)
        # Latest wins by draining to the newest frame (see run) behind a short queue.
        # (ZMQ_CONFLATE would be safe too, every Link message being one frame, but it caps
        # reception at a few thousand messages per second.)
        camera.rcvhwm = _BATCH
        for sock, endpoint, subscribed in (
            (streams, streams_endpoint, (Stream.SENSORS, Stream.AUDIO, Stream.OBSERVATION)),
            (camera, camera_endpoint, (Stream.CAMERA,)),
        ):
            sock.linger = 0
            sock.maxmsgsize = MAX_FRAME
            sock.reconnect_ivl_max = 2000
            self._secure(sock)
            for stream in subscribed:
                sock.subscribe(topic(stream))
            sock.connect(endpoint)
        return [streams, camera]

    def _on_data(self, data: memoryview, counted: bool = False) -> None:
        received = time.monotonic()
        self._liveness.received(received)  # (a float store: safe from this thread)
        if not counted:
            self.bytes += len(data)
            self.messages += 1
        envelope, body = self._decode(data)
        if body is None:
            return
        with self._cond:  # marks (advance, snapshot) are reached only once the data is in
            if self._seqs.accept(envelope.stream, envelope.seq):  # else: a repeat (snapshot)
                self._put(envelope.robot_time, body, received)
                self._cond.notify_all()

    def _put(self, t: float, body: object, received: float) -> None:
        """Hand one stream message to its slot or fan-out, as the driver's types."""
        if isinstance(body, SensorSample):
            if math.isfinite(t):
                self._clock.observe_stamp(t, received)
            self.sensors.put(
                SensorFrame(
                    t,
                    body.seq,
                    body.joints,
                    body.touch,
                    body.buttons,
                    body.distances,
                    body.accel,
                    body.battery,
                    received,
                )
            )
        elif isinstance(body, CameraImage):
            self.camera.put(
                CameraFrame(t, body.seq, body.width, body.height, body.format, body.data, received)
            )
        elif isinstance(body, AudioBlock):
            samples = np.frombuffer(body.data, dtype="<i2").reshape(-1, body.channels)
            self.audio.publish(t, samples, body.rate, received)
        elif isinstance(body, Vector):
            self.observation.put(body.values)
