"""Recording every stream of a robot to MCAP, with schemas Foxglove opens.

A :class:`Recorder` reads a robot through the Robot API, like any other consumer, and writes one
MCAP message per camera frame, sensor frame, microphone chunk and observation, plus whatever
events the brain adds (:meth:`Recorder.write_event`). Messages are JSON with a JSON schema:
Foxglove's own ``foxglove.CompressedImage``/``RawImage``/``RawAudio`` for the camera and the
microphones (so its Image and Audio panels work), ``aibo.*`` schemas for the rest. Every message
also carries its exact ``robot_time`` in seconds, so that a replay rebuilds the frames bit for bit.
Log and publish times are robot time in nanoseconds. RECORDING.md is the reference.

The file is written in chunks and flushed at least every ``flush_interval`` seconds (PC time or
robot time, whichever comes first), so a recorder killed outright leaves a file that
:class:`aibo_driver.recording.replay.RecordingReader` reads up to its last flushed chunk.

Two ways to drive it:

* lockstep: call :meth:`Recorder.capture` after each ``robot.advance`` (what the brain saw is
  what gets recorded), or let :meth:`Recorder.advance` step the robot cycle by cycle so that no
  frame is skipped;
* real time: :meth:`Recorder.start` runs one thread per stream until :meth:`Recorder.close`.

The Recorder drains ``robot.audio()``: a program that records should not also read that
iterator on the same robot (share a robot through ``aibo serve`` instead).
"""

from __future__ import annotations

import base64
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
from typing import TYPE_CHECKING, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from aibo_driver.errors import AiboError, BadRecording, InvalidCommand, Timeout, Unsupported
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame
from protocols import ers7

if TYPE_CHECKING:
    from aibo_driver.api import RobotAPI
    from aibo_driver.perception.perceiver import Observation

__all__ = [
    "AUDIO_TOPIC",
    "CAMERA_JPEG_TOPIC",
    "CAMERA_RAW_TOPIC",
    "OBSERVATION_TOPIC",
    "RECORDING_METADATA",
    "SCHEMAS",
    "SENSORS_TOPIC",
    "STREAM_TOPICS",
    "BadRecording",
    "Recorder",
    "RecorderStats",
    "audio_from_message",
    "audio_message",
    "camera_from_message",
    "camera_message",
    "observation_from_message",
    "observation_message",
    "sensors_from_message",
    "sensors_message",
    "to_ns",
]

log = logging.getLogger(__name__)

CAMERA_JPEG_TOPIC = "/camera/compressed"
CAMERA_RAW_TOPIC = "/camera/raw"
SENSORS_TOPIC = "/sensors"
AUDIO_TOPIC = "/audio"
OBSERVATION_TOPIC = "/observation"
STREAM_TOPICS = frozenset(
    {CAMERA_JPEG_TOPIC, CAMERA_RAW_TOPIC, SENSORS_TOPIC, AUDIO_TOPIC, OBSERVATION_TOPIC}
)
#: Name of the MCAP metadata record that describes the recording (URL, start time, versions).
RECORDING_METADATA = "aibo.recording"

_NS = 1_000_000_000
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_RAW_ENCODING = "8UC3"  # 3 interleaved 8-bit channels: Y, Cb, Cr as the robot sent them


# ---------------------------------------------------------------------------- schemas

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": _NS - 1},
    },
    "required": ["sec", "nsec"],
}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_ROBOT_TIME = {"type": "number", "description": "robot time (s), exact"}
_SEQ = {"type": "integer", "minimum": 0, "description": "32 ms robot work cycle number"}
_NUMBER_MAP = {"type": "object", "additionalProperties": {"type": ["number", "null"]}}


def _schema(name: str, description: str, properties: dict, extra: bool = False) -> dict:
    return {
        "title": name,
        "description": description,
        "type": "object",
        "properties": {"timestamp": _TIME, **properties},
        "required": ["timestamp", *properties],
        "additionalProperties": extra,
    }


#: JSON schema of every message kind, by schema name (the ``foxglove.*`` names are Foxglove's).
SCHEMAS: dict[str, dict] = {
    "foxglove.CompressedImage": _schema(
        "foxglove.CompressedImage",
        "One ERS-7 camera frame as the robot compressed it",
        {
            "frame_id": {"type": "string"},
            "format": {"type": "string", "enum": ["jpeg"]},
            "data": _BYTES,
            "robot_time": _ROBOT_TIME,
            "seq": _SEQ,
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
        },
    ),
    "foxglove.RawImage": _schema(
        "foxglove.RawImage",
        "One raw ERS-7 camera frame: interleaved Y, Cb, Cr bytes exactly as sent (8UC3)",
        {
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string"},
            "step": {"type": "integer", "minimum": 0},
            "data": _BYTES,
            "robot_time": _ROBOT_TIME,
            "seq": _SEQ,
            "color_space": {"type": "string", "enum": ["YCbCr"]},
        },
    ),
    "foxglove.RawAudio": _schema(
        "foxglove.RawAudio",
        "One 32 ms microphone buffer, interleaved little-endian int16, left then right",
        {
            "format": {"type": "string", "enum": ["pcm-s16"]},
            "sample_rate": {"type": "integer", "minimum": 1},
            "number_of_channels": {"type": "integer", "minimum": 1},
            "data": _BYTES,
            "robot_time": _ROBOT_TIME,
            "seq": _SEQ,
            "gap": {"type": "integer", "minimum": 0, "description": "chunks missing before"},
        },
    ),
    "aibo.SensorFrame": _schema(
        "aibo.SensorFrame",
        "One reading of every ERS-7 body sensor (SI units, radians)",
        {
            "robot_time": _ROBOT_TIME,
            "seq": _SEQ,
            "joints": {**_NUMBER_MAP, "description": "rad"},
            "touch": {**_NUMBER_MAP, "description": "raw AD"},
            "buttons": {"type": "object", "additionalProperties": {"type": "boolean"}},
            "distances": {**_NUMBER_MAP, "description": "m"},
            "accel": {
                "type": "array",
                "items": {"type": ["number", "null"]},
                "minItems": 3,
                "maxItems": 3,
                "description": "m/s^2: accelX, accelY, accelZ",
            },
            "battery": {"type": ["number", "null"], "description": "0..1"},
        },
    ),
    "aibo.Observation": _schema(
        "aibo.Observation",
        "One observation vector; the channel metadata gives its version and field names",
        {
            "robot_time": _ROBOT_TIME,
            "version": {"type": "integer"},
            "vector": {"type": "array", "items": {"type": ["number", "null"]}},
        },
    ),
    "aibo.Event": _schema(
        "aibo.Event",
        "An event of the brain or an experiment (free-form fields)",
        {"robot_time": _ROBOT_TIME},
        extra=True,
    ),
}


# ---------------------------------------------------------------------------- message codecs


def to_ns(robot_time: float) -> int:
    """Robot time (s) -> MCAP nanoseconds; :class:`InvalidCommand` if negative or not finite."""
    if not isinstance(robot_time, int | float) or not math.isfinite(robot_time) or robot_time < 0:
        raise InvalidCommand(f"a recorded robot time must be finite and >= 0 s: {robot_time!r}")
    return round(robot_time * _NS)


def _stamp(robot_time: float) -> dict[str, int]:
    ns = to_ns(robot_time)
    return {"sec": ns // _NS, "nsec": ns % _NS}


def _num(value: float | None) -> float | None:
    """JSON has no NaN or infinity: non-finite numbers are stored as null (read back as NaN)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def sensors_message(frame: SensorFrame) -> dict:
    """A :class:`SensorFrame` as an ``aibo.SensorFrame`` message."""
    return {
        "timestamp": _stamp(frame.robot_time),
        "robot_time": float(frame.robot_time),
        "seq": int(frame.seq),
        "joints": {k: _num(v) for k, v in frame.joints.items()},
        "touch": {k: _num(v) for k, v in frame.touch.items()},
        "buttons": {k: bool(v) for k, v in frame.buttons.items()},
        "distances": {k: _num(v) for k, v in frame.distances.items()},
        "accel": [_num(v) for v in frame.accel],
        "battery": _num(frame.battery),
    }


def camera_message(frame: CameraFrame) -> tuple[str, str, dict]:
    """A :class:`CameraFrame` as (topic, schema name, message): JPEG frames as
    ``foxglove.CompressedImage``, raw YCbCr frames as ``foxglove.RawImage`` (8UC3)."""
    common = {
        "timestamp": _stamp(frame.robot_time),
        "frame_id": "camera",
        "data": _b64(frame.data),
        "robot_time": float(frame.robot_time),
        "seq": int(frame.seq),
        "width": int(frame.width),
        "height": int(frame.height),
    }
    if frame.format == "jpeg":
        return CAMERA_JPEG_TOPIC, "foxglove.CompressedImage", {**common, "format": "jpeg"}
    if frame.format == "YCbCr":
        raw = {"encoding": _RAW_ENCODING, "step": int(frame.width) * 3, "color_space": "YCbCr"}
        return CAMERA_RAW_TOPIC, "foxglove.RawImage", {**common, **raw}
    raise InvalidCommand(f"cannot record camera format {frame.format!r}: only jpeg and YCbCr")


def audio_message(chunk: AudioChunk) -> dict:
    """An :class:`AudioChunk` as a ``foxglove.RawAudio`` message (with ``seq`` and ``gap``)."""
    samples = np.asarray(chunk.samples)
    if samples.dtype != np.int16 or samples.ndim != 2:
        raise InvalidCommand(
            f"audio must be (N, channels) int16, got {samples.shape} {samples.dtype}"
        )
    return {
        "timestamp": _stamp(chunk.robot_time),
        "format": "pcm-s16",
        "sample_rate": int(chunk.rate),
        "number_of_channels": int(samples.shape[1]),
        "data": _b64(np.ascontiguousarray(samples, dtype="<i2").tobytes()),
        "robot_time": float(chunk.robot_time),
        "seq": int(chunk.seq),
        "gap": int(chunk.gap),
    }


def observation_message(obs: Observation) -> dict:
    """An :class:`Observation` as an ``aibo.Observation`` message (float64 vector, NaN as null)."""
    return {
        "timestamp": _stamp(obs.robot_time),
        "robot_time": float(obs.robot_time),
        "version": obs.VERSION,
        "vector": [_num(v) for v in obs.to_vector(np.float64).tolist()],
    }


class _Fields:
    """Typed access to one decoded message; every mismatch is a :class:`BadRecording`."""

    def __init__(self, what: str, msg: object) -> None:
        if not isinstance(msg, dict):
            raise BadRecording(f"{what}: not a JSON object")
        self.what = what
        self.msg = msg

    def _get(self, key: str) -> Any:
        if key not in self.msg:
            raise BadRecording(f"{self.what}: no {key!r} field")
        return self.msg[key]

    def number(self, key: str) -> float:
        value = self._get(key)
        return _read_number(self.what, key, value)

    def time(self, key: str = "robot_time") -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise BadRecording(f"{self.what}: {key} must be a number: {value!r}")
        if not (math.isfinite(value) and value >= 0):
            raise BadRecording(f"{self.what}: {key} must be a finite time >= 0 s: {value!r}")
        return float(value)

    def integer(self, key: str, minimum: int = 0, maximum: int = 1 << 63) -> int:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not minimum <= value <= maximum:
            raise BadRecording(
                f"{self.what}: {key} must be an integer in {minimum}..{maximum}: {value!r}"
            )
        return value

    def text(self, key: str) -> str:
        value = self._get(key)
        if not isinstance(value, str):
            raise BadRecording(f"{self.what}: {key} must be a string: {value!r}")
        return value

    def data(self, key: str = "data") -> bytes:
        try:
            return base64.b64decode(self.text(key), validate=True)
        except ValueError as err:  # binascii.Error, or a non-ASCII string
            raise BadRecording(f"{self.what}: {key} is not base64 ({err})") from None

    def number_map(self, key: str) -> dict[str, float]:
        value = self._get(key)
        if not isinstance(value, dict):
            raise BadRecording(f"{self.what}: {key} must be an object")
        return {str(k): _read_number(self.what, f"{key}.{k}", v) for k, v in value.items()}

    def flag_map(self, key: str) -> dict[str, bool]:
        value = self._get(key)
        if not isinstance(value, dict) or not all(isinstance(v, bool) for v in value.values()):
            raise BadRecording(f"{self.what}: {key} must map names to true/false")
        return dict(value)

    def number_list(self, key: str, length: int | None = None) -> list[float]:
        value = self._get(key)
        if not isinstance(value, list) or (length is not None and len(value) != length):
            want = f"{length} numbers" if length is not None else "a list of numbers"
            raise BadRecording(f"{self.what}: {key} must be {want}")
        return [_read_number(self.what, f"{key}[{i}]", v) for i, v in enumerate(value)]


def _read_number(what: str, key: str, value: object) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BadRecording(f"{what}: {key} must be a number or null: {value!r}")
    return float(value)


def sensors_from_message(msg: object) -> SensorFrame:
    """The :class:`SensorFrame` of an ``aibo.SensorFrame`` message."""
    f = _Fields(SENSORS_TOPIC, msg)
    battery = f.number("battery")
    return SensorFrame(
        robot_time=f.time(),
        seq=f.integer("seq"),
        joints=f.number_map("joints"),
        touch=f.number_map("touch"),
        buttons=f.flag_map("buttons"),
        distances=f.number_map("distances"),
        accel=tuple(f.number_list("accel", 3)),  # type: ignore[arg-type]
        battery=None if math.isnan(battery) else battery,
    )


def camera_from_message(topic: str, msg: object) -> CameraFrame:
    """The :class:`CameraFrame` of a camera message on ``topic``."""
    f = _Fields(topic, msg)
    if topic == CAMERA_JPEG_TOPIC:
        if f.text("format") != "jpeg":
            raise BadRecording(f"{topic}: format must be jpeg, got {f.text('format')!r}")
        fmt = "jpeg"
    elif topic == CAMERA_RAW_TOPIC:
        if f.text("encoding") != _RAW_ENCODING or f.text("color_space") != "YCbCr":
            raise BadRecording(f"{topic}: only 8UC3 YCbCr raw frames are replayed")
        fmt = "YCbCr"
    else:
        raise BadRecording(f"{topic} is not a camera topic")
    width, height, data = f.integer("width", 1, 1 << 16), f.integer("height", 1, 1 << 16), f.data()
    if fmt == "YCbCr" and len(data) != width * height * 3:
        raise BadRecording(f"{topic}: {len(data)} bytes for a {width}x{height} YCbCr frame")
    return CameraFrame(f.time(), f.integer("seq"), width, height, fmt, data)


def audio_from_message(msg: object) -> AudioChunk:
    """The :class:`AudioChunk` of a ``foxglove.RawAudio`` message (with ``seq`` and ``gap``)."""
    f = _Fields(AUDIO_TOPIC, msg)
    if f.text("format") != "pcm-s16":
        raise BadRecording(f"{AUDIO_TOPIC}: format must be pcm-s16, got {f.text('format')!r}")
    channels, data = f.integer("number_of_channels", 1, 16), f.data()
    if len(data) % (2 * channels):
        raise BadRecording(f"{AUDIO_TOPIC}: {len(data)} bytes is not whole {channels}-ch frames")
    samples = np.frombuffer(data, dtype="<i2").astype(np.int16).reshape(-1, channels)
    return AudioChunk(
        robot_time=f.time(),
        seq=f.integer("seq"),
        rate=f.integer("sample_rate", 1, 1_000_000),
        samples=samples,
        gap=f.integer("gap"),
    )


def observation_from_message(msg: object, fields: int | None = None) -> np.ndarray:
    """The float64 observation vector of an ``aibo.Observation`` message (null -> NaN);
    ``fields``: the number of values the vector must have."""
    f = _Fields(OBSERVATION_TOPIC, msg)
    return np.array(f.number_list("vector", fields), dtype=np.float64)


def _plain(value: Any) -> Any:
    """Event data as plain JSON: numpy scalars and arrays become numbers and lists, and
    non-finite numbers null (JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _encode(msg: Mapping[str, Any]) -> bytes:
    try:
        return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as err:
        raise InvalidCommand(f"not JSON-serialisable: {err}") from None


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
    frame (real time). ``compression``: ``zstd`` (default), ``lz4`` or ``none``. The file starts
    with the robot's current state (one capture at construction).
    """

    def __init__(
        self,
        robot: RobotAPI,
        path: str | os.PathLike[str],
        *,
        url: str | None = None,
        observations: bool = True,
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        flush_interval: float = 1.0,
    ) -> None:
        if compression not in _COMPRESSION:
            raise InvalidCommand(
                f"compression must be one of {sorted(_COMPRESSION)}: {compression!r}"
            )
        if not (isinstance(flush_interval, int | float) and 0 < flush_interval <= 60):
            raise InvalidCommand(f"flush_interval must be 0..60 s: {flush_interval!r}")
        if not isinstance(chunk_size, int) or chunk_size < 1024:
            raise InvalidCommand(f"chunk_size must be an int >= 1024 bytes: {chunk_size!r}")
        self._robot = robot
        self.path = os.fspath(path)
        self._observations = observations
        self._flush_interval = flush_interval
        self._lock = threading.RLock()
        self._file = open(self.path, "wb")  # noqa: SIM115  (closed by close())
        try:
            self._open(url, chunk_size, compression)
        except BaseException:
            self._file.close()
            raise

    def _open(self, url: str | None, chunk_size: int, compression: str) -> None:
        robot = self._robot
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._event_seq: dict[str, int] = {}
        self._messages: dict[str, int] = {}
        self._chunks = 0
        self._unflushed = 0
        self._audio_gaps = 0
        self._sensor_missed = 0
        self._errors = 0
        self._last_ns = 0
        self._last_sensors: SensorFrame | None = None
        self._last_camera: CameraFrame | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._closed = False
        self.start_time = float(robot.time())
        self._writer.start(profile="", library=f"aibo-imrl {_package_version()}")
        from aibo_driver.perception.perceiver import (
            Observation,  # here, so the codecs above load without OpenCV
        )

        self._writer.add_metadata(
            RECORDING_METADATA,
            {
                "url": url or "",
                "start_time_ns": str(to_ns(self.start_time)),
                "lockstep": "1" if robot.lockstep else "0",
                "observation_version": str(Observation.VERSION),
                "recorder": f"aibo-imrl {_package_version()}",
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            },
        )
        self._flushed_wall = time.monotonic()
        self._flushed_ns = to_ns(self.start_time)
        self._writer.flush()
        self.capture()

    # ------------------------------------------------------------------------ writing

    def write_sensors(self, frame: SensorFrame) -> None:
        """Record one sensor frame."""
        with self._lock:
            last = self._last_sensors
            if last is not None and frame.seq > last.seq + 1:
                self._sensor_missed += frame.seq - last.seq - 1
            self._last_sensors = frame
            self._write(SENSORS_TOPIC, "aibo.SensorFrame", sensors_message(frame), frame.seq)

    def write_camera(self, frame: CameraFrame) -> None:
        """Record one camera frame (JPEG or raw YCbCr)."""
        topic, schema, msg = camera_message(frame)
        with self._lock:
            self._last_camera = frame
            self._write(topic, schema, msg, frame.seq)

    def write_audio(self, chunk: AudioChunk) -> None:
        """Record one microphone chunk; its ``gap`` says how many chunks are missing before it."""
        msg = audio_message(chunk)
        with self._lock:
            self._audio_gaps += chunk.gap
            self._write(AUDIO_TOPIC, "foxglove.RawAudio", msg, chunk.seq)

    def write_observation(self, obs: Observation) -> None:
        """Record one observation vector (skipped while no stream has reported: no robot time)."""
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
            self._write(OBSERVATION_TOPIC, "aibo.Observation", observation_message(obs), 0)

    def write_event(
        self, topic: str, data: Mapping[str, Any], robot_time: float | None = None
    ) -> None:
        """Record an event of the brain on ``topic`` (e.g. ``/brain/option``) as an
        ``aibo.Event`` JSON message: the fields of ``data`` (numpy values become numbers and
        lists, NaN null) plus ``timestamp`` and ``robot_time`` (default: the robot's time now).
        Thread-safe."""
        if not isinstance(topic, str) or not topic or topic in STREAM_TOPICS:
            raise InvalidCommand(
                f"event topic must be a non-empty string other than {sorted(STREAM_TOPICS)}: "
                f"{topic!r}"
            )
        if not isinstance(data, Mapping):
            raise InvalidCommand(f"event data must be a mapping, got {type(data).__name__}")
        clash = {"timestamp", "robot_time"} & set(data)
        if clash:
            raise InvalidCommand(f"event fields {sorted(clash)} are set by the recorder")
        t = self._robot.time() if robot_time is None else robot_time
        msg = {"timestamp": _stamp(t), "robot_time": float(t), **_plain(data)}
        with self._lock:
            seq = self._event_seq.get(topic, 0)
            self._event_seq[topic] = seq + 1
            self._write(topic, "aibo.Event", msg, seq)

    def _channel(self, topic: str, schema: str, metadata: dict[str, str] | None = None) -> int:
        if schema not in self._schemas:
            text = json.dumps(SCHEMAS[schema]).encode()
            self._schemas[schema] = self._writer.register_schema(schema, "jsonschema", text)
        channel = self._writer.register_channel(
            topic, "json", self._schemas[schema], metadata or {}
        )
        self._channels[topic] = channel
        return channel

    def _write(self, topic: str, schema: str, msg: Mapping[str, Any], seq: int) -> None:
        """Caller holds the lock."""
        if self._closed:
            raise InvalidCommand(f"the recorder of {self.path} is closed")
        data = _encode(msg)
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channel(topic, schema)
        ns = to_ns(msg["robot_time"])
        self._writer.add_message(channel, ns, data, ns, seq & 0xFFFFFFFF)
        self._messages[topic] = self._messages.get(topic, 0) + 1
        self._unflushed += 1
        self._last_ns = max(self._last_ns, ns)
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        due = self._flushed_ns + round(self._flush_interval * _NS)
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
        Lockstep: call it after each ``robot.advance``. Returns the number of messages written."""
        robot = self._robot
        written = 0
        image = robot.camera()
        if image is not None and image is not self._last_camera:
            self.write_camera(image)
            written += 1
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
        if written and self._observations:
            self.write_observation(robot.observe())
            written += 1
        return written

    def advance(self, dt: float) -> float:
        """Lockstep: advance the robot by ``dt`` s one 32 ms cycle at a time, capturing after each
        cycle, so that every frame is recorded. Returns the new robot time."""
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
        """Real time: record every stream as it arrives, one thread per stream, until close()."""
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
            if obs is not None:
                self.write_observation(obs)

    def _camera_loop(self) -> None:
        frame = self._robot.wait_camera(timeout=0.25)
        if frame is not None and frame is not self._last_camera and not self._stop.is_set():
            self.write_camera(frame)

    def _audio_loop(self) -> None:
        for chunk in self._robot.audio(timeout=0.25):
            if self._stop.is_set():
                return
            self.write_audio(chunk)

    # ------------------------------------------------------------------------ lifecycle

    @property
    def stats(self) -> RecorderStats:
        with self._lock:
            size = self._file.tell() if not self._closed else os.path.getsize(self.path)
            return RecorderStats(
                messages=dict(self._messages),
                bytes_written=size,
                chunks_flushed=self._chunks,
                start_time=self.start_time,
                last_time=self._last_ns / _NS,
                audio_gaps=self._audio_gaps,
                sensor_frames_missed=self._sensor_missed,
                errors=self._errors,
            )

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Stop the threads, write the summary and close the file (idempotent). The robot stays
        open: the recorder does not own it."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=5.0)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()
        log.info("recording %s closed: %s", self.path, self._messages)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _package_version() -> str:
    with contextlib.suppress(PackageNotFoundError):
        return version("aibo-imrl")
    return "unknown"
