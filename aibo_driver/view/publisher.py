"""A robot's streams, read like any other consumer's, handed to the live view (and a recorder).

:class:`StreamTap` runs one thread per stream (camera, sensors, microphones) that waits for
what is new on the Robot API and hands it to its sinks: a
:class:`~aibo_driver.view.server.ViewServer` (through :class:`ViewSink`) and/or a
:class:`~aibo_driver.recording.writer.Recorder`. The robot is never delayed by them: the
camera and the sensors are latest-wins slots the tap only reads (a slow tap sees fewer
frames, the robot and a brain the same ones), and the microphone queue it drains is the
tap's own subscription (``subscribe_audio``) where the robot has one, else the Robot's
consumer queue (``audio()``), never the one a brain's ``observe()`` reads.

The tap also runs its own :class:`~aibo_driver.perception.perceiver.Perception` on the frames
it hands out and publishes the pink-pixel count and the sound levels on ``/perception``
(:data:`PERCEPTION_TOPIC`): the same measurement a brain's skills make on the same frames,
without calling the robot's ``observe()`` (which would change what a brain's next
observation hears), and :class:`~aibo_driver.recording.derived.Derived`'s ``/touch``,
``/leds`` and (where the emulator's ground truth is known) ``/tf``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

from aibo_driver.errors import AiboError
from aibo_driver.recording.derived import Derived
from aibo_driver.recording.messages import (
    PERCEPTION_FIELDS,
    PERCEPTION_TOPIC,
    SENSORS_TOPIC,
    Record,
    audio_records,
    camera_records,
    json_record,
    sensors_message,
    stamp,
)
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame

if TYPE_CHECKING:
    from aibo_driver.api import RobotAPI
    from aibo_driver.view.server import ViewServer

__all__ = ["AUDIO_QUEUE", "PERCEPTION_FIELDS", "PERCEPTION_TOPIC", "Sink", "StreamTap", "ViewSink"]

log = logging.getLogger(__name__)

#: Microphone chunks (32 ms each, ~2 s) the tap queues for a live view: it shows the present.
AUDIO_QUEUE = 64

class Sink(Protocol):
    """Where the tap hands the streams: a Recorder has these methods, and so has ViewSink."""

    def write_camera(self, frame: CameraFrame) -> None: ...
    def write_audio(self, chunk: AudioChunk) -> None: ...
    def write_sensors(self, frame: SensorFrame) -> None: ...
    def write_record(self, record: Record) -> None: ...


class ViewSink:
    """A :class:`ViewServer` as a :class:`Sink`: each frame encoded as a recording encodes it,
    published at once (never blocking)."""

    def __init__(self, server: ViewServer) -> None:
        self.server = server

    def write_camera(self, frame: CameraFrame) -> None:
        for record in camera_records(frame):
            self.server.publish(record)

    def write_audio(self, chunk: AudioChunk) -> None:
        for record in audio_records(chunk):
            self.server.publish(record)

    def write_sensors(self, frame: SensorFrame) -> None:
        msg = sensors_message(frame)
        self.server.publish(json_record(SENSORS_TOPIC, "aibo.SensorFrame", msg, frame.seq))

    def write_record(self, record: Record) -> None:
        self.server.publish(record)


class StreamTap:
    """Reads ``robot``'s streams in three threads and hands each new frame to every sink in
    ``sinks`` (see the module docstring); :meth:`close` stops them. ``perception``: also
    publish ``/perception``; ``derived``: also ``/touch``, ``/leds`` and ``/tf``. A sink that
    raises is logged and skipped for that frame. :attr:`counts` has the frames handed out per
    stream, :attr:`skipped` the ones it never saw (sequence gaps: latest-wins camera and
    sensors read too late, microphone chunks beyond ``audio_queue`` dropped in a stall, or
    frames the robot never sent); :meth:`close` logs them. Raises what starting a thread
    raises (nothing is left hooked on the robot then)."""

    def __init__(
        self,
        robot: RobotAPI,
        sinks: Sequence[Sink],
        *,
        perception: bool = True,
        derived: bool = True,
        audio_queue: int = AUDIO_QUEUE,
    ) -> None:
        self._robot = robot
        self._sinks = list(sinks)
        self._stop = threading.Event()
        self._perception: Any = None
        self._perception_lock = threading.Lock()
        if perception:
            from aibo_driver.perception.perceiver import Perception

            self._perception = Perception()
        self.counts = {"camera": 0, "sensors": 0, "audio": 0}
        self.skipped = {"camera": 0, "sensors": 0, "audio": 0}
        self._last_seq: dict[str, int] = {}
        self.errors = 0
        self._threads: list[threading.Thread] = []
        subscribe = getattr(robot, "subscribe_audio", None)
        self._audio_sub = subscribe(audio_queue) if subscribe is not None else None
        self._extras: Derived | None = None
        try:
            self._extras = Derived(robot, emit=self._record) if derived else None
            for name, loop in (
                ("camera", self._camera), ("sensors", self._sensors), ("audio", self._audio)
            ):
                thread = threading.Thread(
                    target=self._guard, args=(loop,), name=f"aibo-tap-{name}", daemon=True
                )
                thread.start()
                self._threads.append(thread)
        except BaseException:  # (no threads left: the machine's limit) unhook, stop what started
            self.close()
            raise

    def _count(self, stream: str, seq: int, gap: int = 0) -> None:
        last = self._last_seq.get(stream)
        if last is not None and seq > last + 1:
            self.skipped[stream] += seq - last - 1
        elif gap > 0:  # (audio: the queue says how many it dropped)
            self.skipped[stream] += gap
        self._last_seq[stream] = seq
        self.counts[stream] += 1

    def _guard(self, loop: Any) -> None:
        while not self._stop.is_set():
            try:
                loop()
            except AiboError as err:
                self.errors += 1
                log.warning("view: %s", err)
                self._stop.wait(0.1)
            except Exception:
                self.errors += 1
                log.exception("view: stream thread error")
                self._stop.wait(0.1)

    def _hand(self, method: str, item: Any) -> None:
        for sink in self._sinks:
            try:
                getattr(sink, method)(item)
            except (AiboError, OSError) as err:  # a refused frame, a full disk
                self.errors += 1
                if self.errors <= 20:
                    log.warning("view: a sink refused a frame: %s", err)

    def _record(self, record: Record) -> None:
        self._hand("write_record", record)

    def _camera(self) -> None:
        frame = self._robot.wait_camera(timeout=0.25)
        if frame is None or self._stop.is_set():
            return
        self._count("camera", frame.seq)
        self._hand("write_camera", frame)
        if self._extras is not None:
            for record in self._extras.camera(frame):
                self._record(record)
        if self._perception is not None:
            with self._perception_lock:
                try:
                    self._perception.update_camera(frame)
                except AiboError as err:  # a corrupt frame: the view shows it, perception skips
                    log.debug("view: %s", err)

    def _sensors(self) -> None:
        frame = self._robot.wait_sensors(timeout=0.25)
        if frame is None or self._stop.is_set():
            return
        self._count("sensors", frame.seq)
        self._hand("write_sensors", frame)
        if self._extras is not None:
            for record in self._extras.sensors(frame):
                self._record(record)
        if self._perception is None:
            return
        with self._perception_lock:
            self._perception.update_sensors(frame)
            obs = self._perception.observation()
        values = dict(zip(obs.FIELDS, obs.to_vector(float).tolist(), strict=True))
        msg = {
            "timestamp": stamp(frame.robot_time),
            "robot_time": float(frame.robot_time),
            **{k.replace(".", "_"): _finite(values[k]) for k in PERCEPTION_FIELDS},
        }
        self._hand("write_record", json_record(PERCEPTION_TOPIC, "aibo.Perception", msg))

    def _audio(self) -> None:
        sub = self._audio_sub
        for chunk in sub.iterate(0.25) if sub is not None else self._robot.audio(timeout=0.25):
            if self._stop.is_set():
                return
            self._count("audio", chunk.seq, chunk.gap)
            self._hand("write_audio", chunk)
            if self._perception is not None:
                with self._perception_lock:
                    self._perception.update_audio(chunk)

    def close(self) -> None:
        """Stop the threads (idempotent; waits up to 2 s for each) and log the frames the tap
        never saw, if any."""
        if self._extras is not None:
            self._extras.close()
        already = self._stop.is_set()
        self._stop.set()
        deadline = time.monotonic() + 2.0
        for thread in self._threads:
            thread.join(max(0.0, deadline - time.monotonic()))
        if self._audio_sub is not None:
            self._audio_sub.close()
        if not already and any(self.skipped.values()):
            log.warning("view: the tap never saw %s (of %s handed out): its sinks (a --record "
                        "recording) miss them", self.skipped, self.counts)

    def __enter__(self) -> StreamTap:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
