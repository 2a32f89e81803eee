"""Recording every stream of a robot to MCAP, with schemas Foxglove opens.

A :class:`Recorder` reads a robot through the Robot API, like any other consumer, and writes one
MCAP message per camera frame, sensor frame, microphone chunk and observation, the touch
events, LED commands and (on an embedded emulator) ground-truth poses derived from them
(:mod:`aibo_driver.recording.derived`), plus whatever events the brain adds
(:meth:`Recorder.write_event`). The topics, schemas and message encodings
are :mod:`aibo_driver.recording.messages` (re-exported here); RECORDING.md is the reference.

The file is written in chunks and flushed at least every ``flush_interval`` seconds (PC time or
robot time, whichever comes first), so a recorder killed outright leaves a file that
:class:`aibo_driver.recording.replay.RecordingReader` reads up to its last flushed chunk.

With ``segment_seconds`` and/or ``segment_bytes`` the recording is a directory of complete MCAP
segments (:mod:`aibo_driver.recording.segments`): each is closed with its summary and indexes
before the next opens, so a crash loses at most the open one.

Two ways to drive it:

* lockstep: call :meth:`Recorder.capture` after each ``robot.advance`` (what the brain saw is
  what gets recorded), or let :meth:`Recorder.advance` step the robot cycle by cycle so that no
  frame is skipped;
* real time: :meth:`Recorder.start` runs one thread per stream until :meth:`Recorder.close`.

The Recorder drains ``robot.audio()``: a program that records should not also read that
iterator on the same robot (share a robot through ``aibo serve`` instead).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import os
import threading
import time
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any, BinaryIO

from mcap.writer import CompressionType, Writer

from aibo_driver.errors import AiboError, BadArgument, InvalidCommand, Timeout, Unsupported
from aibo_driver.recording.derived import Derived
from aibo_driver.recording.messages import (
    AUDIO_TOPIC,
    CAMERA_JPEG_TOPIC,
    CAMERA_RAW_TOPIC,
    DERIVED_TOPICS,
    FORMAT,
    LOG_TOPIC,
    NS,
    OBSERVATION_TOPIC,
    RECORDING_METADATA,
    RESERVED_TOPICS,
    SCHEMAS,
    SENSORS_TOPIC,
    STREAM_TOPICS,
    BadRecording,
    Record,
    audio_from_message,
    audio_from_records,
    audio_records,
    camera_from_message,
    camera_from_records,
    camera_records,
    event_message,
    json_record,
    log_record,
    observation_from_message,
    observation_message,
    schema_of,
    sensors_from_message,
    sensors_message,
    to_ns,
)
from aibo_driver.recording.segments import (
    SegmentPolicy,
    holds_recording,
    segment_dir_stem,
    segment_name,
    write_manifest,
)
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame
from protocols import ers7

if TYPE_CHECKING:
    from aibo_driver.api import RobotAPI
    from aibo_driver.perception.perceiver import Observation

# The format names stay importable from here, where replay and users have always found them.
__all__ = [
    "AUDIO_TOPIC",
    "CAMERA_JPEG_TOPIC",
    "CAMERA_RAW_TOPIC",
    "FORMAT",
    "LOG_TOPIC",
    "OBSERVATION_TOPIC",
    "RECORDING_METADATA",
    "SCHEMAS",
    "SENSORS_TOPIC",
    "STREAM_TOPICS",
    "BadRecording",
    "LogLines",
    "Recorder",
    "RecorderStats",
    "audio_from_message",
    "audio_from_records",
    "audio_records",
    "camera_from_message",
    "camera_from_records",
    "camera_records",
    "observation_from_message",
    "observation_message",
    "sensors_from_message",
    "sensors_message",
    "to_ns",
]

log = logging.getLogger(__name__)

_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


# ---------------------------------------------------------------------------- recorder


@dataclasses.dataclass(slots=True)
class RecorderStats:
    """What a Recorder has written so far."""

    messages: dict[str, int]  # per topic
    bytes_written: int  # file size, including what is not flushed yet
    chunks_flushed: int
    start_time: float  # robot time (s) when recording started
    last_time: float  # robot time of the newest message
    audio_gaps: int  # microphone chunks missing in the recording
    sensor_frames_missed: int  # sensor cycles skipped between recorded frames
    errors: int  # messages that could not be recorded (logged)


class Recorder:
    """Writes every stream of ``robot`` to the MCAP file ``path`` (see the module docstring).

    ``observations``: also record ``robot.observe()`` after each capture (lockstep) or each sensor
    frame (real time). ``derived``: also record ``/touch``, ``/leds`` and, where the emulator's
    ground truth is known, ``/tf`` (:mod:`aibo_driver.recording.derived`); a recorder fed by a
    :class:`~aibo_driver.view.publisher.StreamTap` leaves them to the tap (``derived=False``).
    ``compression``: ``zstd`` (default), ``lz4`` or ``none``. The file starts with the robot's
    current state (one capture at construction).

    ``segment_seconds`` (robot time) and/or ``segment_bytes``: ``path`` is a directory (made if
    missing) of segments ``NAME_0000.mcap``, ... and ``manifest.json``; :attr:`segments` lists
    the closed ones (see :class:`~aibo_driver.recording.segments.SegmentPolicy`).

    Raises :class:`~aibo_driver.errors.InvalidCommand` if ``compression``, ``chunk_size``,
    ``flush_interval`` or a segment bound is out of range, and
    :class:`~aibo_driver.errors.BadArgument` if ``path`` cannot be written (no such directory,
    no permission) or, segmented, ends in ``.mcap`` or already holds a recording; the robot's
    own errors pass through.
    """

    def __init__(
        self,
        robot: RobotAPI,
        path: str | os.PathLike[str],
        *,
        url: str | None = None,
        observations: bool = True,
        derived: bool = True,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        flush_interval: float = 1.0,
        segment_seconds: float | None = None,
        segment_bytes: int | None = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise InvalidCommand(
                f"compression must be one of {sorted(_COMPRESSION)}: {compression!r}"
            )
        if not (isinstance(flush_interval, int | float) and 0 < flush_interval <= 60):
            raise InvalidCommand(f"flush_interval must be 0..60 s: {flush_interval!r}")
        if not isinstance(chunk_size, int) or chunk_size < 1024:
            raise InvalidCommand(f"chunk_size must be an int >= 1024 bytes: {chunk_size!r}")
        self._policy = (
            None
            if segment_seconds is None and segment_bytes is None
            else SegmentPolicy(segment_seconds, segment_bytes)
        )
        self._robot = robot
        self.path = os.fspath(path)
        self._observations = observations
        self._derive = derived
        self._flush_interval = flush_interval
        self._chunk_size = chunk_size
        self._compression = compression
        self._url = url or ""
        self._lock = threading.RLock()
        self.segments: list[str] = []  # the closed segments, in order (segmented recordings)
        self._segment_bytes_closed = 0
        self._closed_info: list[dict[str, Any]] = []
        self._channel_metadata: dict[str, dict[str, str]] = {}
        self._segment_last_ns: int | None = None
        if self._policy is not None:
            self._prepare_directory()
        self._segment_path = self._next_segment_path()
        self._file = self._open_file(self._segment_path)
        try:
            self._open()
        except BaseException:
            extras = getattr(self, "_extras", None)
            if extras is not None:  # hooked on robot.on_led before the first capture()
                extras.close()
            self._file.close()
            raise

    def _prepare_directory(self) -> None:
        """A segmented recording's directory: made if missing, refused if it holds one."""
        if self.path.endswith(".mcap"):
            raise BadArgument(
                f"a segmented recording is a directory of .mcap files; name it without the "
                f".mcap suffix: {self.path}"
            )
        try:
            os.makedirs(self.path, exist_ok=True)
        except OSError as err:
            raise BadArgument(
                f"cannot make the recording directory {self.path}: {err.strerror or err}"
            ) from err
        if holds_recording(self.path):
            raise BadArgument(f"{self.path} already holds a recording (segments or a manifest)")
        self._stem = segment_dir_stem(self.path)

    def _next_segment_path(self) -> str:
        if self._policy is None:
            return self.path
        return os.path.join(self.path, segment_name(self._stem, len(self.segments)))

    @staticmethod
    def _open_file(path: str) -> BinaryIO:
        try:
            return open(path, "wb")  # the Recorder closes it (close(), or the next segment)
        except OSError as err:
            raise BadArgument(
                f"cannot write the recording {path}: {err.strerror or err}; check that its "
                "directory exists and is writable"
            ) from err

    def _open(self) -> None:
        robot = self._robot
        self._channels: dict[str, int] = {}
        self._event_seq: dict[str, int] = {}
        self._messages: dict[str, int] = {}
        self._chunks = 0
        self._unflushed = 0
        self._audio_gaps = 0
        self._sensor_missed = 0
        self._errors = 0
        self._last_ns = 0
        self._last_log_ns = 0
        self._last_sensors: SensorFrame | None = None
        self._last_camera: CameraFrame | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._closed = False
        self._extras: Derived | None = None
        self.start_time = float(robot.time())
        from aibo_driver.perception.perceiver import (
            Observation,  # here, so the codecs above load without OpenCV
        )

        self._info = {
            "url": self._url,
            "start_time_ns": str(to_ns(self.start_time)),
            "format": str(FORMAT),
            "lockstep": "1" if robot.lockstep else "0",
            "observation_version": str(Observation.VERSION),
            "recorder": f"aibo-imrl {_package_version()}",
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        self._flushed_wall = time.monotonic()
        self._flushed_ns = to_ns(self.start_time)
        self._start_segment(to_ns(self.start_time))
        self._write_manifest()
        if self._derive:
            self._extras = Derived(robot, emit=self._write_derived)
        self.capture()

    def _start_segment(self, start_ns: int) -> None:
        """Header and metadata of the file just opened (the whole recording's, or a segment's:
        a segment's ``start_time_ns`` is when it opened, so it also replays alone)."""
        self._writer = Writer(
            self._file, chunk_size=self._chunk_size, compression=_COMPRESSION[self._compression]
        )
        self._schemas: dict[str, int] = {}
        self._channels = {}
        self._segment_start_ns = start_ns
        self._segment_messages = 0
        self._segment_first_ns: int | None = None
        self._writer.start(profile="", library=f"aibo-imrl {_package_version()}")
        info = dict(self._info)
        if self._policy is not None:
            info.update(
                start_time_ns=str(start_ns),
                recording_start_time_ns=self._info["start_time_ns"],
                segment=str(len(self.segments)),
            )
        self._writer.add_metadata(RECORDING_METADATA, info)
        self._writer.flush()

    def _finish_segment(self) -> None:
        """Summary, indexes, fsync: the segment is complete on disk before the next opens."""
        try:
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def _roll(self, ns: int) -> None:
        """Close the open segment and open the next, stamped from ``ns``. Caller holds the
        lock."""
        self._finish_segment()
        self._segment_bytes_closed += os.path.getsize(self._segment_path)
        self.segments.append(self._segment_path)
        self._closed_info.append(self._segment_entry())
        self._segment_path = self._next_segment_path()
        try:
            self._file = self._open_file(self._segment_path)
        except BaseException:
            self._closed = True  # nothing more can be written; close() has nothing to finish
            raise
        try:
            self._start_segment(ns)
        except BaseException:
            self._closed = True
            self._file.close()
            raise
        self._write_manifest()
        log.info("recording: segment %s opened", self._segment_path)

    def _segment_entry(self) -> dict[str, Any]:
        return {
            "file": os.path.basename(self._segment_path),
            "start_time_ns": self._segment_start_ns,
            "first_ns": self._segment_first_ns,
            "last_ns": self._segment_last_ns,
            "messages": self._segment_messages,
            "bytes": os.path.getsize(self._segment_path),
        }

    def _write_manifest(self, finished: bool = False) -> None:
        """The segments closed so far and the one open (None once the recording is closed)."""
        if self._policy is None:
            return
        write_manifest(
            self.path,
            {
                "recording": self._info,
                "segment_seconds": self._policy.seconds,
                "segment_bytes": self._policy.bytes,
                "segments": self._closed_info,
                "open": None if finished else os.path.basename(self._segment_path),
                "finished": finished,
            },
        )

    # ------------------------------------------------------------------------ writing

    def write_sensors(self, frame: SensorFrame) -> None:
        """Record one sensor frame. Raises :class:`~aibo_driver.errors.InvalidCommand` if the
        recorder is closed or the frame's robot time is negative or not finite."""
        with self._lock:
            last = self._last_sensors
            if last is not None and frame.seq > last.seq + 1:
                self._sensor_missed += frame.seq - last.seq - 1
            self._last_sensors = frame
            msg = sensors_message(frame)
            self._write(json_record(SENSORS_TOPIC, "aibo.SensorFrame", msg, frame.seq))

    def write_camera(self, frame: CameraFrame) -> None:
        """Record one camera frame (JPEG or raw YCbCr). Raises
        :class:`~aibo_driver.errors.InvalidCommand` if its format is another, the recorder is
        closed or its robot time is negative or not finite."""
        records = camera_records(frame)
        with self._lock:
            self._last_camera = frame
            self._write(*records)

    def write_audio(self, chunk: AudioChunk) -> None:
        """Record one microphone chunk; its ``gap`` says how many chunks are missing before it.
        Raises :class:`~aibo_driver.errors.InvalidCommand` if its samples are not (N, channels)
        int16, the recorder is closed or its robot time is negative or not finite."""
        records = audio_records(chunk)
        with self._lock:
            self._audio_gaps += chunk.gap
            self._write(*records)

    def write_observation(self, obs: Observation) -> None:
        """Record one observation vector (skipped while no stream has reported: no robot time).
        Raises :class:`~aibo_driver.errors.InvalidCommand` if the recorder is closed."""
        if math.isnan(obs.robot_time):
            return
        from aibo_driver.perception.perceiver import Observation

        with self._lock:
            if OBSERVATION_TOPIC not in self._channels:
                self._channel(
                    OBSERVATION_TOPIC,
                    "aibo.Observation",
                    {"version": str(Observation.VERSION), "fields": json.dumps(Observation.FIELDS)},
                )
            msg = observation_message(obs)
            self._write(json_record(OBSERVATION_TOPIC, "aibo.Observation", msg))

    def write_event(
        self, topic: str, data: Mapping[str, Any], robot_time: float | None = None
    ) -> None:
        """Record an event of the brain on ``topic`` (e.g. ``/brain/option``) as an
        ``aibo.Event`` JSON message: the fields of ``data`` (numpy values become numbers and
        lists, NaN null) plus ``timestamp`` and ``robot_time`` (default: the robot's time now).
        Thread-safe. Raises :class:`~aibo_driver.errors.InvalidCommand` if ``topic`` is empty or
        a stream's, ``data`` is not a mapping, sets ``timestamp``/``robot_time`` or is not
        JSON-serialisable, ``robot_time`` is negative or not finite, or the recorder is closed."""
        if not isinstance(topic, str) or not topic or topic in RESERVED_TOPICS:
            raise InvalidCommand(
                f"event topic must be a non-empty string other than {sorted(RESERVED_TOPICS)}: "
                f"{topic!r}"
            )
        if not isinstance(data, Mapping):
            raise InvalidCommand(f"event data must be a mapping, got {type(data).__name__}")
        clash = {"timestamp", "robot_time"} & set(data)
        if clash:
            raise InvalidCommand(f"event fields {sorted(clash)} are set by the recorder")
        t = self._robot.time() if robot_time is None else robot_time
        msg = event_message(t, data)
        with self._lock:
            seq = self._event_seq.get(topic, 0)
            self._event_seq[topic] = seq + 1
            self._write(json_record(topic, "aibo.Event", msg, seq))

    def write_record(self, record: Record) -> None:
        """Write one already encoded message (a brain's publisher shares its encoding with
        the live viewer this way). Thread-safe. Raises
        :class:`~aibo_driver.errors.InvalidCommand` if its topic is one the recorder writes
        itself, its schema is unknown or the recorder is closed."""
        if record.topic in RESERVED_TOPICS or (
            self._extras is not None and record.topic in DERIVED_TOPICS
        ):
            raise InvalidCommand(f"{record.topic} is written by the recorder itself")
        schema_of(record.schema)
        with self._lock:
            self._write(record)

    def _write_derived(self, *records: Record) -> None:
        """Write what :class:`Derived` made (each record on its own: another log time)."""
        with self._lock:
            for record in records:
                self._write(record)

    def write_log(self, record: logging.LogRecord) -> None:
        """Record a :mod:`logging` record as a ``foxglove.Log`` line on ``/log``, stamped with
        the robot's time now (never earlier than the line before). Raises
        :class:`~aibo_driver.errors.InvalidCommand` if the recorder is closed."""
        ns = to_ns(max(0.0, float(self._robot.time())))
        with self._lock:
            ns = max(ns, self._last_log_ns)
            self._last_log_ns = ns
            seq = self._event_seq.get(LOG_TOPIC, 0)
            self._event_seq[LOG_TOPIC] = seq + 1
            self._write(log_record(ns, record, seq))

    def _channel(self, topic: str, schema: str, metadata: dict[str, str] | None = None) -> int:
        fmt = schema_of(schema)
        if schema not in self._schemas:
            self._schemas[schema] = self._writer.register_schema(schema, fmt.encoding, fmt.data)
        channel = self._writer.register_channel(
            topic, fmt.message_encoding, self._schemas[schema], metadata or {}
        )
        self._channels[topic] = channel
        if metadata:  # registered again, the same, in every segment
            self._channel_metadata[topic] = metadata
        return channel

    def _write(self, *records: Record) -> None:
        """Write ``records`` (a frame's meta and the frame stay in one segment). Caller holds
        the lock."""
        if self._closed:
            raise InvalidCommand(f"the recorder of {self.path} is closed")
        ns = records[0].ns
        if (
            self._policy is not None
            and self._segment_messages
            and self._policy.due(self._segment_start_ns, ns, self._file.tell())
        ):
            self._roll(ns)  # (it logs: the recorder's lock is an RLock, LogLines takes no other)
        for record in records:
            topic = record.topic
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channel(topic, record.schema, self._channel_metadata.get(topic))
            ns = record.ns
            self._writer.add_message(channel, ns, record.data, ns, record.seq & 0xFFFFFFFF)
            self._messages[topic] = self._messages.get(topic, 0) + 1
            self._segment_messages += 1
            if self._segment_first_ns is None:
                self._segment_first_ns = ns
            self._segment_last_ns = ns
            self._unflushed += 1
            self._last_ns = max(self._last_ns, ns)
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        due = self._flushed_ns + round(self._flush_interval * NS)
        if self._last_ns >= due or time.monotonic() - self._flushed_wall >= self._flush_interval:
            self.flush()

    def flush(self) -> None:
        """Write the chunk in progress and flush the file (a crash loses nothing before this)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            self._chunks += 1 if self._unflushed else 0
            self._unflushed = 0
            self._flushed_wall = time.monotonic()
            self._flushed_ns = self._last_ns

    # ------------------------------------------------------------------------ driving

    def capture(self) -> int:
        """Record what is new on every stream now: the latest camera frame, every queued
        microphone chunk, the latest sensor frame, then (if anything was new) the observation.
        Lockstep: call it after each ``robot.advance``. Returns the number of messages written.
        Raises :class:`~aibo_driver.errors.InvalidCommand` if the recorder is closed, and
        :class:`~aibo_driver.errors.CorruptFrame` if a ``frames=fetch`` robot's frame cannot be
        fetched."""
        robot = self._robot
        written = 0
        image = robot.camera()
        if image is not None and image is not self._last_camera:
            self.write_camera(image)
            written += 1
            if self._extras is not None:
                self._write_derived(*self._extras.camera(image))
        for chunk in robot.audio(timeout=0):
            self.write_audio(chunk)
            written += 1
        try:
            frame: SensorFrame | None = robot.sensors(timeout=0)
        except Timeout:
            frame = None
        if frame is not None and frame is not self._last_sensors:
            self.write_sensors(frame)
            written += 1
            if self._extras is not None:
                self._write_derived(*self._extras.sensors(frame))
        if written and self._observations:
            self.write_observation(robot.observe())
            written += 1
        return written

    def advance(self, dt: float) -> float:
        """Lockstep: advance the robot by ``dt`` s one 32 ms cycle at a time, capturing after each
        cycle, so that every frame is recorded. Returns the new robot time. Raises
        :class:`~aibo_driver.errors.Unsupported` if the robot is not lockstep and
        :class:`~aibo_driver.errors.InvalidCommand` if ``dt`` is not a number >= 0.001 s."""
        if not self._robot.lockstep:
            raise Unsupported("Recorder.advance() needs a lockstep robot; use start() in real time")
        cycle_ms = round(ers7.TIMING.cycle * 1000)
        remaining = round(dt * 1000) if isinstance(dt, int | float) and math.isfinite(dt) else 0
        if remaining <= 0:
            raise InvalidCommand(f"advance() needs dt >= 0.001 s: {dt!r}")
        while remaining > 0:
            step = min(cycle_ms, remaining)
            self._robot.advance(step / 1000)
            self.capture()
            remaining -= step
        return self._robot.time()

    def start(self) -> None:
        """Real time: record every stream as it arrives, one thread per stream, until close().
        Raises :class:`~aibo_driver.errors.Unsupported` for a lockstep robot (use
        :meth:`capture` or :meth:`advance`)."""
        if self._robot.lockstep:
            raise Unsupported(
                "a lockstep robot does not stream by itself: call capture() after each "
                "robot.advance(), or Recorder.advance()"
            )
        if self._threads:
            return
        for name, loop in (
            ("sensors", self._sensors_loop),
            ("camera", self._camera_loop),
            ("audio", self._audio_loop),
        ):
            thread = threading.Thread(
                target=self._guard, args=(loop,), name=f"aibo-rec-{name}", daemon=True
            )
            self._threads.append(thread)
            thread.start()

    def _guard(self, loop) -> None:
        """Run one stream loop until stopped; a bad message is logged, never fatal."""
        while not self._stop.is_set():
            try:
                loop()
            except AiboError as err:
                with self._lock:
                    self._errors += 1
                log.warning("recorder: %s", err)
            except Exception:
                with self._lock:
                    self._errors += 1
                log.exception("recorder thread error")
                self._stop.wait(0.1)

    def _sensors_loop(self) -> None:
        frame = self._robot.wait_sensors(timeout=0.25)
        if frame is None or frame is self._last_sensors:
            with self._lock:  # a quiet robot: still flush what is pending
                if not self._closed and self._unflushed:
                    self._maybe_flush()
            return
        obs = self._robot.observe() if self._observations else None
        with self._lock:  # the frame and the observation it led to stay together in the file
            if self._stop.is_set():
                return
            self.write_sensors(frame)
            if self._extras is not None:
                self._write_derived(*self._extras.sensors(frame))
            if obs is not None:
                self.write_observation(obs)

    def _camera_loop(self) -> None:
        frame = self._robot.wait_camera(timeout=0.25)
        if frame is not None and frame is not self._last_camera and not self._stop.is_set():
            self.write_camera(frame)
            if self._extras is not None:
                self._write_derived(*self._extras.camera(frame))

    def _audio_loop(self) -> None:
        for chunk in self._robot.audio(timeout=0.25):
            if self._stop.is_set():
                return
            self.write_audio(chunk)

    # ------------------------------------------------------------------------ lifecycle

    @property
    def stats(self) -> RecorderStats:
        with self._lock:
            if self._closed:
                size = self._segment_bytes_closed
            else:
                size = self._segment_bytes_closed + self._file.tell()
            return RecorderStats(
                messages=dict(self._messages),
                bytes_written=size,
                chunks_flushed=self._chunks,
                start_time=self.start_time,
                last_time=self._last_ns / NS,
                audio_gaps=self._audio_gaps,
                sensor_frames_missed=self._sensor_missed,
                errors=self._errors,
            )

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stop the threads, write the summary and close the file (the open segment, and mark
        the manifest finished) (idempotent). The robot stays open: the recorder does not own
        it."""
        if self._extras is not None:
            self._extras.close()
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        with self._lock:
            if self._closed:  # (or a segment failed to open: the others are closed already)
                return
            self._closed = True
            self._finish_segment()
            self._segment_bytes_closed += os.path.getsize(self._segment_path)
            if self._policy is not None:
                self.segments.append(self._segment_path)
                self._closed_info.append(self._segment_entry())
                self._write_manifest(finished=True)
        log.info("recording %s closed: %s", self.path, self._messages)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LogLines(logging.Handler):
    """A :mod:`logging` handler that records every line at ``level`` or above as
    ``foxglove.Log`` through ``recorder`` (:meth:`Recorder.write_log`), robot-time stamped. A
    line logged while one is being written (the recorder's own) is skipped, and so is every
    line once the recorder is closed. Use it as a context manager around the recording."""

    def __init__(self, recorder: Recorder, level: int = logging.INFO) -> None:
        super().__init__(level)
        self._recorder = recorder
        self._busy = threading.local()

    def handle(self, record: logging.LogRecord) -> bool:  # type: ignore[override]
        """Emit without the handler's lock: the recorder's lock orders the writes, and taking
        both (the handler's, then the recorder's) deadlocks against a thread that logs while
        it holds the recorder's (a segment rolling over, a derived message)."""
        rv = self.filter(record)
        if rv:
            self.emit(record)
        return bool(rv)

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(self._busy, "on", False) or self._recorder.closed:
            return
        self._busy.on = True
        try:
            self._recorder.write_log(record)
        except AiboError:
            pass  # closed meanwhile: the line is lost, the program goes on
        finally:
            self._busy.on = False

    def __enter__(self) -> LogLines:
        logging.getLogger().addHandler(self)
        return self

    def __exit__(self, *exc: object) -> None:
        logging.getLogger().removeHandler(self)


def _package_version() -> str:
    with contextlib.suppress(PackageNotFoundError):
        return version("aibo-imrl")
    return "unknown"
