"""What ``aibo serve`` publishes: the robot's streams on the two PUB sockets of the Link.

In real time, one pump thread per stream waits on the robot and publishes what arrives (and
one more computes an observation after each sensor frame, so that perception never delays the
sensor stream); in lockstep :meth:`StreamPublisher.flush` publishes everything new after each
``advance`` and returns the marks the commander waits for. A PUB socket never blocks: a slow
subscriber loses its own messages (and sees the gaps in the sequence numbers).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
import zmq

from aibo_driver.api import RobotAPI
from aibo_driver.errors import AiboError
from aibo_driver.link.stats import STREAM_NAMES, LogThrottle, ServerStats
from aibo_driver.types import cycle_seq
from protocols.link import AudioBlock, CameraImage, SensorSample, Stream, Vector, pack, stream_of

__all__ = ["STREAM_NAMES", "StreamPublisher"]

log = logging.getLogger(__name__)


class StreamPublisher:
    """Publishes one robot's streams: sensors, audio and observations on ``streams_sock``,
    camera frames on ``camera_sock``. Thread-safe; the pumps run until ``stop`` is set. What it
    logs per message goes through ``logs`` (the server's throttle; by default one of its own)."""

    def __init__(
        self,
        robot: RobotAPI,
        streams_sock: zmq.Socket,
        camera_sock: zmq.Socket,
        stats: ServerStats,
        stop: threading.Event,
        *,
        logs: LogThrottle | None = None,
    ) -> None:
        self.robot = robot
        self._streams_sock = streams_sock
        self._camera_sock = camera_sock
        self._stats = stats
        self._stop = stop
        self._log = (LogThrottle() if logs is None else logs).bind(log)
        self._new_sensors = threading.Event()
        self._pub_lock = threading.Lock()  # the streams PUB socket and the sequence numbers
        self._cam_lock = threading.Lock()  # the camera PUB socket
        self._seq = dict.fromkeys(STREAM_NAMES, 0)
        self._latest: dict[Stream, bytes] = {}  # the newest frame of each latest-wins stream
        self._published_items: dict[Stream, object] = {}  # the last robot item published

    def pumps(self) -> dict[str, Callable[[], None]]:
        """Real time: thread name -> target of the threads that publish as the robot streams."""
        return {
            "aibo-link-sensors": self._pump_sensors,
            "aibo-link-camera": self._pump_camera,
            "aibo-link-audio": self._pump_audio,
            "aibo-link-observations": self._pump_observations,
        }

    def _publish(self, body: SensorSample | CameraImage | AudioBlock | Vector, t: float) -> None:
        stream = stream_of(body)
        robot_time = t if math.isfinite(t) and t >= 0 else math.nan
        if stream == Stream.CAMERA:
            sock, lock = self._camera_sock, self._cam_lock
        else:
            sock, lock = self._streams_sock, self._pub_lock
        with lock:
            seq = self._seq[stream] + 1
            frame = pack(body, seq=seq, robot_time=robot_time, send_time=time.time_ns())
            self._seq[stream] = seq
            if stream != Stream.AUDIO:
                self._latest[stream] = frame
            if not self._stop.is_set():
                sock.send(frame)
            self._stats.published[STREAM_NAMES[stream]] += 1

    def _publish_sensors(self, frame) -> None:
        sample = SensorSample(
            frame.seq,
            frame.joints,
            frame.touch,
            frame.buttons,
            frame.distances,
            tuple(frame.accel),
            frame.battery,
        )
        self._publish(sample, frame.robot_time)

    def _publish_camera(self, frame) -> None:
        self._publish(
            CameraImage(frame.seq, frame.width, frame.height, frame.format, frame.data),
            frame.robot_time,
        )

    def _publish_audio(self, chunk) -> None:
        samples = np.ascontiguousarray(chunk.samples, dtype="<i2")
        channels = samples.shape[1] if samples.ndim == 2 else 1
        block = AudioBlock(chunk.seq, chunk.rate, channels, samples.tobytes())
        self._publish(block, chunk.robot_time)

    def _publish_observation(self) -> None:
        obs = self.robot.observe()
        values = obs.to_vector(np.float64)
        t = obs.robot_time
        seq = cycle_seq(t) if math.isfinite(t) and t >= 0 else 0
        self._publish(Vector(seq, obs.VERSION, tuple(values.tolist())), t)

    def _guarded(self, what: str, publish: Callable[..., None], *item: object) -> None:
        """Publish, logging (not raising) what the robot handed over that does not encode."""
        try:
            publish(*item)
        except (ValueError, AiboError) as err:
            self._stats.malformed += 1
            self._log.warning(
                "messages that could not be published",
                "could not publish a %s message: %s",
                what,
                err,
            )

    def _pump_latest(
        self,
        what: str,
        wait: Callable[[float], object | None],
        latest: Callable[[], object | None],
        publish: Callable[[object], None],
    ) -> None:
        """Real time: publish every new item of a latest-wins stream as soon as it arrives."""
        last = None
        while not self._stop.is_set():
            try:
                item = wait(0.2)
            except AiboError:
                self._stop.wait(0.1)
                continue
            # After publishing, look again: an item that arrived meanwhile goes out at once.
            while item is not None and item is not last and not self._stop.is_set():
                self._guarded(what, publish, item)
                last = item
                item = latest()

    def _pump_sensors(self) -> None:
        def publish(frame) -> None:
            self._publish_sensors(frame)
            self._new_sensors.set()

        self._pump_latest("sensors", self.robot.wait_sensors, self._latest_sensors, publish)

    def _pump_observations(self) -> None:
        """One observation after each new sensor frame, in a thread of its own so that
        perception (milliseconds per camera frame) never delays the sensor stream; when it
        falls behind, it skips to the newest (latest wins)."""
        while not self._stop.is_set():
            if self._new_sensors.wait(0.2):
                self._new_sensors.clear()
                self._guarded("observation", self._publish_observation)

    def _pump_camera(self) -> None:
        self._pump_latest("camera", self.robot.wait_camera, self.robot.camera, self._publish_camera)

    def _pump_audio(self) -> None:
        while not self._stop.is_set():
            try:
                for chunk in self.robot.audio(timeout=0.2):
                    self._guarded("audio", self._publish_audio, chunk)
                    if self._stop.is_set():
                        return
            except AiboError:
                self._stop.wait(0.1)

    def _latest_sensors(self):
        try:
            return self.robot.sensors(timeout=0.0)
        except AiboError:
            return None

    def flush(self) -> dict[str, int]:
        """Lockstep: publish what is new since the last flush; the marks (stream name -> seq of
        its last message) of the streams that published, for the commander to wait for. A
        message that does not encode is counted and logged, not raised; the robot's own
        :class:`~aibo_driver.errors.AiboError` (a lost link) passes through."""
        before = dict(self._seq)
        for stream, item, publish in (
            (Stream.SENSORS, self._latest_sensors(), self._publish_sensors),
            (Stream.CAMERA, self.robot.camera(), self._publish_camera),
        ):
            if item is not None and item is not self._published_items.get(stream):
                self._guarded(STREAM_NAMES[stream], publish, item)
                self._published_items[stream] = item
        for chunk in self.robot.audio(timeout=0):
            self._guarded("audio", self._publish_audio, chunk)
        self._guarded("observation", self._publish_observation)
        return {STREAM_NAMES[s]: n for s, n in self._seq.items() if n != before[s]}

    def republish(self) -> dict[str, int]:
        """Send the newest message of each latest-wins stream again (same seq: subscribers that
        have it ignore it); a new subscriber gets the robot's state without waiting."""
        marks = {}
        for stream in (Stream.SENSORS, Stream.OBSERVATION, Stream.CAMERA):
            cam = stream == Stream.CAMERA
            with self._cam_lock if cam else self._pub_lock:
                frame = self._latest.get(stream)
                if frame is not None:
                    (self._camera_sock if cam else self._streams_sock).send(frame, copy=False)
                    marks[STREAM_NAMES[stream]] = self._seq[stream]
        return marks
