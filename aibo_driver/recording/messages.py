"""The MCAP format of a recording: topics, JSON schemas and each message's encoding.

One MCAP message per camera frame, sensor frame, microphone chunk and observation, plus the
events a brain adds. Messages are JSON with a JSON schema: Foxglove's own
``foxglove.CompressedImage``/``RawImage``/``RawAudio`` for the camera and the microphones (so its
Image and Audio panels work), ``aibo.*`` schemas for the rest. Every message also carries its
exact ``robot_time`` in seconds, so that a replay rebuilds the frames bit for bit. Log and
publish times are robot time in nanoseconds. RECORDING.md is the reference.

Both sides use this module: :mod:`aibo_driver.recording.writer` encodes with the ``*_message``
functions, :mod:`aibo_driver.recording.replay` decodes with the ``*_from_message`` ones (every
mismatch is a :class:`~aibo_driver.errors.BadRecording`).
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from aibo_driver.errors import BadRecording, InvalidCommand
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = [
    "AUDIO_TOPIC",
    "CAMERA_JPEG_TOPIC",
    "CAMERA_RAW_TOPIC",
    "NS",
    "OBSERVATION_TOPIC",
    "RECORDING_METADATA",
    "SCHEMAS",
    "SENSORS_TOPIC",
    "STREAM_TOPICS",
    "BadRecording",
    "audio_from_message",
    "audio_message",
    "camera_from_message",
    "camera_message",
    "encode",
    "event_message",
    "observation_from_message",
    "observation_message",
    "sensors_from_message",
    "sensors_message",
    "to_ns",
]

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

#: Nanoseconds per second: MCAP log and publish times are integer robot nanoseconds.
NS = 1_000_000_000
_RAW_ENCODING = "8UC3"  # 3 interleaved 8-bit channels: Y, Cb, Cr as the robot sent them


# ---------------------------------------------------------------------------- schemas

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": NS - 1},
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
    """Robot time (s) -> MCAP nanoseconds. Raises :class:`~aibo_driver.errors.InvalidCommand`
    if it is negative or not finite."""
    if not isinstance(robot_time, int | float) or not math.isfinite(robot_time) or robot_time < 0:
        raise InvalidCommand(f"a recorded robot time must be finite and >= 0 s: {robot_time!r}")
    return round(robot_time * NS)


def _stamp(robot_time: float) -> dict[str, int]:
    ns = to_ns(robot_time)
    return {"sec": ns // NS, "nsec": ns % NS}


def _num(value: float | None) -> float | None:
    """JSON has no NaN or infinity: non-finite numbers are stored as null (read back as NaN)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def sensors_message(frame: SensorFrame) -> dict:
    """A :class:`SensorFrame` as an ``aibo.SensorFrame`` message. Raises
    :class:`~aibo_driver.errors.InvalidCommand` if its robot time is negative or not finite."""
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
    ``foxglove.CompressedImage``, raw YCbCr frames as ``foxglove.RawImage`` (8UC3). Raises
    :class:`~aibo_driver.errors.InvalidCommand` for another format or a robot time that is
    negative or not finite."""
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
    """An :class:`AudioChunk` as a ``foxglove.RawAudio`` message (with ``seq`` and ``gap``).
    Raises :class:`~aibo_driver.errors.InvalidCommand` if its samples are not (N, channels)
    int16 or its robot time is negative or not finite."""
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


def event_message(robot_time: float, data: Mapping[str, Any]) -> dict:
    """An event as an ``aibo.Event`` message: ``timestamp`` and ``robot_time``, then the fields
    of ``data`` (numpy values become numbers and lists, NaN null). Raises
    :class:`~aibo_driver.errors.InvalidCommand` if ``robot_time`` is negative or not finite."""
    return {"timestamp": _stamp(robot_time), "robot_time": float(robot_time), **_plain(data)}


def observation_message(obs: Observation) -> dict:
    """An :class:`Observation` as an ``aibo.Observation`` message (float64 vector, NaN as null).
    Raises :class:`~aibo_driver.errors.InvalidCommand` if its robot time is negative or not
    finite."""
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
    """The :class:`SensorFrame` of an ``aibo.SensorFrame`` message. Raises
    :class:`~aibo_driver.errors.BadRecording` if the message breaks its schema."""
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
    """The :class:`CameraFrame` of a camera message on ``topic``. Raises
    :class:`~aibo_driver.errors.BadRecording` if ``topic`` is not a camera topic or the message
    breaks its schema."""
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
    """The :class:`AudioChunk` of a ``foxglove.RawAudio`` message (with ``seq`` and ``gap``).
    Raises :class:`~aibo_driver.errors.BadRecording` if the message breaks its schema."""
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
    ``fields``: the number of values the vector must have. Raises
    :class:`~aibo_driver.errors.BadRecording` if the message breaks its schema or has another
    number of values."""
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


def encode(msg: Mapping[str, Any]) -> bytes:
    """A message as the bytes the file holds: compact JSON. Raises
    :class:`~aibo_driver.errors.InvalidCommand` if it is not JSON-serialisable or holds NaN."""
    try:
        return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as err:
        raise InvalidCommand(f"not JSON-serialisable: {err}") from None
