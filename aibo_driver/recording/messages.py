"""The MCAP format of a recording: topics, schemas and each message's encoding.

Format 2 (this one): the camera and the microphones are Foxglove's official
``foxglove.CompressedImage`` / ``foxglove.RawImage`` / ``foxglove.RawAudio`` messages, and log
lines ``foxglove.Log``, all protobuf-encoded by ``foxglove-sdk`` with its schemas (so Foxglove's
Image, Audio and Log panels work and any reader checks them against the official definitions).
What the project adds to a frame (its exact ``robot_time``, ``seq``, the size, an audio chunk's
``gap``) goes on a companion JSON channel (``<topic>/meta``, ``aibo.ImageMeta`` /
``aibo.AudioMeta``) written just before the frame at the same log time. Sensors, observations
and events are JSON with the ``aibo.*`` JSON schemas of :data:`SCHEMAS`. Log and publish times
are robot time in nanoseconds. RECORDING.md is the reference.

Format 1 (files written before format 2; no ``format`` key in the ``aibo.recording``
metadata) put the camera and the microphones in JSON with the extras inside; its decoders
(``camera_from_message``, ``audio_from_message``) stay so that ``replay://`` plays those files.

Both sides use this module: :mod:`aibo_driver.recording.writer` and the live viewer
(:mod:`aibo_driver.view`) encode with the ``*_records`` / ``*_message`` functions,
:mod:`aibo_driver.recording.replay` decodes with the ``*_from_*`` ones (every mismatch is a
:class:`~aibo_driver.errors.BadRecording`).
"""

from __future__ import annotations

import base64
import functools
import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from aibo_driver.errors import BadRecording, InvalidCommand
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = [
    "AUDIO_META_TOPIC",
    "AUDIO_TOPIC",
    "CAMERA_JPEG_TOPIC",
    "CAMERA_RAW_TOPIC",
    "DERIVED_TOPICS",
    "FORMAT",
    "IMAGE_SCHEMAS",
    "JPEG_IMAGE_SCHEMA",
    "LEDS_TOPIC",
    "LOG_TOPIC",
    "META_SUFFIX",
    "NS",
    "OBSERVATION_TOPIC",
    "PERCEPTION_FIELDS",
    "PERCEPTION_TOPIC",
    "RAW_IMAGE_SCHEMA",
    "RECORDING_METADATA",
    "RESERVED_TOPICS",
    "SCHEMAS",
    "SENSORS_TOPIC",
    "STREAM_TOPICS",
    "TF_TOPIC",
    "TOUCH_TOPIC",
    "WORLD_FRAME",
    "BadRecording",
    "Record",
    "Schema",
    "audio_from_message",
    "audio_from_records",
    "audio_records",
    "camera_from_message",
    "camera_from_records",
    "camera_records",
    "decode_foxglove",
    "encode",
    "event_message",
    "ground_truth_record",
    "json_record",
    "led_record",
    "log_record",
    "observation_from_message",
    "observation_message",
    "schema_of",
    "sensors_from_message",
    "sensors_message",
    "stamp",
    "to_ns",
    "touch_record",
]

CAMERA_JPEG_TOPIC = "/camera/compressed"
CAMERA_RAW_TOPIC = "/camera/raw"
#: The camera topics' foxglove-sdk schemas (the view keeps only the newest image per client).
JPEG_IMAGE_SCHEMA = "foxglove.CompressedImage"
RAW_IMAGE_SCHEMA = "foxglove.RawImage"
IMAGE_SCHEMAS = frozenset({JPEG_IMAGE_SCHEMA, RAW_IMAGE_SCHEMA})
SENSORS_TOPIC = "/sensors"
AUDIO_TOPIC = "/audio"
OBSERVATION_TOPIC = "/observation"
LOG_TOPIC = "/log"
#: What a live view (and an experiment's recording) measures on the frames it shows: the
#: pink-pixel count and the sound levels, as the skills see them (``aibo.Perception``).
PERCEPTION_TOPIC = "/perception"
#: The observation fields ``/perception`` carries (OBSERVATION.md's names, dots as ``_``).
PERCEPTION_FIELDS = (
    "ball.pink_pixels",
    "ball.pink_pixels_208",
    "ball.visible",
    "tone.left_db",
    "tone.right_db",
    "whistle.left_db",
    "whistle.right_db",
    "broadband.left_db",
    "broadband.right_db",
    "clap",
    "back_pat",
)
#: A foxglove.* stream's companion channel: its topic plus this (``/camera/compressed/meta``).
META_SUFFIX = "/meta"
AUDIO_META_TOPIC = AUDIO_TOPIC + META_SUFFIX
STREAM_TOPICS = frozenset(
    {CAMERA_JPEG_TOPIC, CAMERA_RAW_TOPIC, SENSORS_TOPIC, AUDIO_TOPIC, OBSERVATION_TOPIC}
)
#: The emulator's ground truth (``foxglove.FrameTransforms``; only where the pose is known),
#: the touch sensors' presses and releases, and the LED commands sent (``aibo.Touch``,
#: ``aibo.Led``): derived by :mod:`aibo_driver.recording.derived`, not streams of the robot.
TF_TOPIC = "/tf"
TOUCH_TOPIC = "/touch"
LEDS_TOPIC = "/leds"
DERIVED_TOPICS = frozenset({TF_TOPIC, TOUCH_TOPIC, LEDS_TOPIC})
#: The parent frame of every ``/tf`` transform: the room's floor (x east, y north, z up).
WORLD_FRAME = "world"
#: Topics the recorder writes itself: a brain's events go elsewhere.
RESERVED_TOPICS = STREAM_TOPICS | {
    CAMERA_JPEG_TOPIC + META_SUFFIX,
    CAMERA_RAW_TOPIC + META_SUFFIX,
    AUDIO_META_TOPIC,
    LOG_TOPIC,
}
#: Name of the MCAP metadata record that describes the recording (URL, start time, versions).
RECORDING_METADATA = "aibo.recording"
#: The format this module writes (the ``format`` key of that metadata; absent: format 1).
FORMAT = 2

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


#: JSON schema of every JSON message kind, by schema name (the project's own ``aibo.*``; the
#: ``foxglove.*`` schemas are foxglove-sdk's, see :func:`schema_of`).
SCHEMAS: dict[str, dict] = {
    "aibo.ImageMeta": _schema(
        "aibo.ImageMeta",
        "What the project adds to the camera frame of the same log time on the topic without "
        "/meta: its exact robot time, work cycle and size",
        {
            "robot_time": _ROBOT_TIME,
            "seq": _SEQ,
            "width": {"type": "integer", "minimum": 1},
            "height": {"type": "integer", "minimum": 1},
        },
    ),
    "aibo.AudioMeta": _schema(
        "aibo.AudioMeta",
        "What the project adds to the microphone chunk of the same log time on /audio",
        {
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
    "aibo.Perception": _schema(
        "aibo.Perception",
        "The pink-pixel count and sound levels (dB) measured on the frames shown",
        {
            "robot_time": _ROBOT_TIME,
            **{k.replace(".", "_"): {"type": ["number", "null"]} for k in PERCEPTION_FIELDS},
        },
    ),
    "aibo.Touch": _schema(
        "aibo.Touch",
        "A touch sensor pressed or released (Sony's on/off hysteresis on the head and back "
        "pads; the chin is a switch)",
        {
            "robot_time": _ROBOT_TIME,
            "sensor": {"type": "string", "description": "headSensor, chinSensor, backSensorF..."},
            "event": {"enum": ["press", "release"]},
            "value": {"type": "number", "description": "the reading: raw AD, or 0/1 (chin)"},
            "held": {"type": ["number", "null"], "minimum": 0, "description": "s pressed"},
        },
    ),
    "aibo.Led": _schema(
        "aibo.Led",
        "An LED command as the driver sent it (the value after clamping)",
        {
            "robot_time": _ROBOT_TIME,
            "led": {"type": "string", "description": "the ERS-7 LED (ledF1, ledBFC...)"},
            "value": {"type": "number", "minimum": 0, "maximum": 1},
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


def _time_ns(robot_time: object) -> int | None:
    """``robot_time`` (s) in MCAP nanoseconds, or None if it is not a number with
    0 <= ns < 2**64 (MCAP's log time is a uint64; a huge int or 1e300 must not overflow)."""
    if isinstance(robot_time, bool) or not isinstance(robot_time, int | float):
        return None
    try:
        if not math.isfinite(robot_time) or robot_time < 0:
            return None
        ns = round(robot_time * NS)
    except OverflowError:  # an int too large for a float
        return None
    return ns if ns < 1 << 64 else None


def to_ns(robot_time: float) -> int:
    """Robot time (s) -> MCAP nanoseconds. Raises :class:`~aibo_driver.errors.InvalidCommand`
    if it is negative, not finite or beyond MCAP's uint64 nanoseconds."""
    ns = _time_ns(robot_time)
    if ns is None:
        raise InvalidCommand(
            f"a recorded robot time must be finite, >= 0 s and < 2**64 ns: {robot_time!r}"
        )
    return ns


def stamp(robot_time: float) -> dict[str, int]:
    """Robot time (s) as a JSON message's ``timestamp`` ({``sec``, ``nsec``}). Raises
    :class:`~aibo_driver.errors.InvalidCommand` if it is negative or not finite."""
    ns = to_ns(robot_time)
    return {"sec": ns // NS, "nsec": ns % NS}


_stamp = stamp


def _num(value: float | None) -> float | None:
    """JSON has no NaN or infinity: non-finite numbers are stored as null (read back as NaN)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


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


@dataclass(frozen=True, slots=True)
class Schema:
    """A schema as MCAP and the Foxglove WebSocket protocol carry it: ``encoding`` is
    ``protobuf`` (a FileDescriptorSet) or ``jsonschema``; ``message_encoding`` what the messages
    of its channels are (``protobuf`` or ``json``)."""

    name: str
    encoding: str
    data: bytes
    message_encoding: str


@dataclass(frozen=True, slots=True)
class Record:
    """One message to write or publish: ``topic``, its ``schema`` name, the robot time ``ns``
    (log and publish time), the encoded ``data`` and the ``seq`` MCAP carries."""

    topic: str
    schema: str
    ns: int
    data: bytes
    seq: int = 0


@functools.cache
def schema_of(name: str) -> Schema:
    """The schema called ``name``: a ``foxglove.*`` one as foxglove-sdk defines it (protobuf),
    an ``aibo.*`` one from :data:`SCHEMAS` (JSON). Raises
    :class:`~aibo_driver.errors.InvalidCommand` for another name."""
    if name.startswith("foxglove."):
        cls = getattr(_fox(), name.removeprefix("foxglove."), None)
        if cls is None or not hasattr(cls, "get_schema"):
            raise InvalidCommand(f"foxglove-sdk has no message schema {name!r}")
        sdk = cls.get_schema()
        return Schema(sdk.name, sdk.encoding, bytes(sdk.data), "protobuf")
    if name not in SCHEMAS:
        raise InvalidCommand(f"no recording schema {name!r}")
    return Schema(name, "jsonschema", json.dumps(SCHEMAS[name]).encode(), "json")


def _fox() -> Any:
    """foxglove-sdk's message classes (imported on first use: it is a compiled extension)."""
    import foxglove.messages

    return foxglove.messages


def _fox_time(ns: int) -> Any:
    return _fox().Timestamp(ns // NS, ns % NS)


def json_record(topic: str, schema: str, msg: Mapping[str, Any], seq: int = 0) -> Record:
    """A JSON message (one with ``robot_time``) as a :class:`Record`. Raises
    :class:`~aibo_driver.errors.InvalidCommand` if it is not JSON-serialisable or its robot time
    is negative or not finite."""
    return Record(topic, schema, to_ns(msg["robot_time"]), encode(msg), seq)


def camera_records(frame: CameraFrame) -> list[Record]:
    """A :class:`CameraFrame` as its ``aibo.ImageMeta`` on ``<topic>/meta`` and then the frame:
    JPEG as ``foxglove.CompressedImage`` on :data:`CAMERA_JPEG_TOPIC` (the bytes as they came),
    raw YCbCr as ``foxglove.RawImage`` (8UC3) on :data:`CAMERA_RAW_TOPIC`. Raises
    :class:`~aibo_driver.errors.InvalidCommand` for another format or a robot time that is
    negative or not finite."""
    ns = to_ns(frame.robot_time)
    fox = _fox()
    if frame.format == "jpeg":
        topic, schema = CAMERA_JPEG_TOPIC, JPEG_IMAGE_SCHEMA
        image = fox.CompressedImage(
            timestamp=_fox_time(ns), frame_id="camera", data=frame.data, format="jpeg"
        )
    elif frame.format == "YCbCr":
        topic, schema = CAMERA_RAW_TOPIC, RAW_IMAGE_SCHEMA
        image = fox.RawImage(
            timestamp=_fox_time(ns),
            frame_id="camera",
            width=int(frame.width),
            height=int(frame.height),
            encoding=_RAW_ENCODING,
            step=int(frame.width) * 3,
            data=frame.data,
        )
    else:
        raise InvalidCommand(f"cannot record camera format {frame.format!r}: only jpeg and YCbCr")
    meta = {
        "timestamp": _stamp(frame.robot_time),
        "robot_time": float(frame.robot_time),
        "seq": int(frame.seq),
        "width": int(frame.width),
        "height": int(frame.height),
    }
    seq = int(frame.seq)
    return [
        Record(topic + META_SUFFIX, "aibo.ImageMeta", ns, encode(meta), seq),
        Record(topic, schema, ns, image.encode(), seq),
    ]


def audio_records(chunk: AudioChunk) -> list[Record]:
    """An :class:`AudioChunk` as its ``aibo.AudioMeta`` (``seq``, ``gap``) on
    :data:`AUDIO_META_TOPIC` and then a ``foxglove.RawAudio`` on :data:`AUDIO_TOPIC`
    (interleaved little-endian int16). Raises :class:`~aibo_driver.errors.InvalidCommand` if its
    samples are not (N, channels) int16 or its robot time is negative or not finite."""
    samples = np.asarray(chunk.samples)
    if samples.dtype != np.int16 or samples.ndim != 2:
        raise InvalidCommand(
            f"audio must be (N, channels) int16, got {samples.shape} {samples.dtype}"
        )
    ns = to_ns(chunk.robot_time)
    sound = _fox().RawAudio(
        timestamp=_fox_time(ns),
        data=np.ascontiguousarray(samples, dtype="<i2").tobytes(),
        format="pcm-s16",
        sample_rate=int(chunk.rate),
        number_of_channels=int(samples.shape[1]),
    )
    meta = {
        "timestamp": _stamp(chunk.robot_time),
        "robot_time": float(chunk.robot_time),
        "seq": int(chunk.seq),
        "gap": int(chunk.gap),
    }
    seq = int(chunk.seq)
    return [
        Record(AUDIO_META_TOPIC, "aibo.AudioMeta", ns, encode(meta), seq),
        Record(AUDIO_TOPIC, "foxglove.RawAudio", ns, sound.encode(), seq),
    ]


def ground_truth_record(truth: Any, seq: int = 0) -> Record:
    """The emulator's ground truth (an :class:`emulator.world.simulation.GroundTruth`: its
    ``time_ms`` and ``frames``, name -> ((x, y, z) m, (x, y, z, w))) as one
    ``foxglove.FrameTransforms`` on :data:`TF_TOPIC`: each frame a child of
    :data:`WORLD_FRAME`, stamped at the world's robot time. Raises
    :class:`~aibo_driver.errors.InvalidCommand` if the time is not an integer >= 0 ms or a frame
    is not three finite numbers and a unit quaternion."""
    time_ms = getattr(truth, "time_ms", None)
    frames = getattr(truth, "frames", None)
    if isinstance(time_ms, bool) or not isinstance(time_ms, int) or time_ms < 0:
        raise InvalidCommand(f"a ground truth's time must be an integer >= 0 ms: {time_ms!r}")
    if not isinstance(frames, Mapping) or not frames:
        raise InvalidCommand("a ground truth needs a mapping of frames")
    fox = _fox()
    ns = time_ms * 1_000_000
    transforms = []
    for name, pose in frames.items():
        try:
            (x, y, z), (qx, qy, qz, qw) = pose
            values = [float(v) for v in (x, y, z, qx, qy, qz, qw)]
        except (TypeError, ValueError):
            what = f"frame {name!r}: not ((x, y, z), (x, y, z, w)): {pose!r}"
            raise InvalidCommand(what) from None
        if not all(math.isfinite(v) for v in values) or abs(math.hypot(*values[3:]) - 1) > 1e-6:
            raise InvalidCommand(f"frame {name!r}: not finite or not a unit quaternion: {pose!r}")
        transforms.append(
            fox.FrameTransform(
                timestamp=_fox_time(ns),
                parent_frame_id=WORLD_FRAME,
                child_frame_id=str(name),
                translation=fox.Vector3(x=values[0], y=values[1], z=values[2]),
                rotation=fox.Quaternion(x=values[3], y=values[4], z=values[5], w=values[6]),
            )
        )
    data = fox.FrameTransforms(transforms=transforms).encode()
    return Record(TF_TOPIC, "foxglove.FrameTransforms", ns, data, seq)


def touch_record(edge: Any, seq: int = 0) -> Record:
    """A :class:`~aibo_driver.perception.touch.TouchEdge` as an ``aibo.Touch`` on
    :data:`TOUCH_TOPIC`. Raises :class:`~aibo_driver.errors.InvalidCommand` if its robot time
    is negative or not finite."""
    msg = {
        "timestamp": _stamp(edge.robot_time),
        "robot_time": float(edge.robot_time),
        "sensor": str(edge.sensor),
        "event": "press" if edge.pressed else "release",
        "value": float(edge.value),
        "held": _num(edge.held),
    }
    return json_record(TOUCH_TOPIC, "aibo.Touch", msg, seq)


def led_record(robot_time: float, led: str, value: float, seq: int = 0) -> Record:
    """An LED command (``led`` set to ``value``, 0..1, at ``robot_time``) as an ``aibo.Led``
    on :data:`LEDS_TOPIC`. Raises :class:`~aibo_driver.errors.InvalidCommand` if the robot
    time is negative or not finite."""
    msg = {
        "timestamp": _stamp(robot_time),
        "robot_time": float(robot_time),
        "led": str(led),
        "value": float(value),
    }
    return json_record(LEDS_TOPIC, "aibo.Led", msg, seq)


#: :mod:`logging` levels -> foxglove.Log levels (names of foxglove-sdk's LogLevel).
_LOG_LEVELS = (
    (logging.CRITICAL, "Fatal"),
    (logging.ERROR, "Error"),
    (logging.WARNING, "Warning"),
    (logging.INFO, "Info"),
    (0, "Debug"),
)


def log_record(ns: int, record: logging.LogRecord, seq: int = 0) -> Record:
    """A :mod:`logging` record as a ``foxglove.Log`` on :data:`LOG_TOPIC`, stamped ``ns``
    (robot time)."""
    fox = _fox()
    level = next(name for floor, name in _LOG_LEVELS if record.levelno >= floor)
    line = fox.Log(
        timestamp=_fox_time(ns),
        level=getattr(fox.LogLevel, level),
        message=record.getMessage(),
        name=record.name,
        file=record.pathname,
        line=int(record.lineno or 0),
    )
    return Record(LOG_TOPIC, "foxglove.Log", ns, line.encode(), seq)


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
        if _time_ns(value) is None:
            raise BadRecording(
                f"{self.what}: {key} must be a finite time >= 0 s and < 2**64 ns: {value!r}"
            )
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
    try:
        return float(value)
    except OverflowError:  # a JSON int too large for a float
        raise BadRecording(f"{what}: {key} is out of range: {value!r}") from None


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
    """The :class:`CameraFrame` of a format-1 (JSON) camera message on ``topic``. Raises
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
    """The :class:`AudioChunk` of a format-1 (JSON) audio message (with ``seq`` and ``gap``
    inside). Raises :class:`~aibo_driver.errors.BadRecording` if the message breaks its
    schema."""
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


@functools.cache
def _protobuf_class(name: str) -> Any:
    """The protobuf message class of a foxglove.* schema, built from foxglove-sdk's own
    FileDescriptorSet (the one recordings carry)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema_of(name).data)
    pool = descriptor_pool.DescriptorPool()
    for proto in files.file:
        pool.Add(proto)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode_foxglove(schema: str, data: bytes) -> Any:
    """A protobuf-encoded ``foxglove.*`` message (``schema`` is its name) as a protobuf
    message. Raises :class:`~aibo_driver.errors.BadRecording` if it does not decode, and
    :class:`~aibo_driver.errors.InvalidCommand` for a schema foxglove-sdk does not have."""
    from google.protobuf.message import DecodeError

    msg = _protobuf_class(schema)()
    try:
        msg.ParseFromString(data)
    except DecodeError as err:
        raise BadRecording(f"{schema}: bad protobuf ({err})") from None
    return msg


def _meta_ns(what: str, meta: _Fields, ns: int) -> float:
    robot_time = meta.time()
    if to_ns(robot_time) != ns:
        raise BadRecording(f"{what}: its meta is for {robot_time} s, the frame for {ns} ns")
    return robot_time


def camera_from_records(topic: str, meta: object, data: bytes, ns: int) -> CameraFrame:
    """The :class:`CameraFrame` of a format-2 camera message on ``topic`` (its protobuf
    ``data``, logged at ``ns``) and the ``aibo.ImageMeta`` written before it. Raises
    :class:`~aibo_driver.errors.BadRecording` if either breaks its schema or they disagree."""
    f = _Fields(topic + META_SUFFIX, meta)
    robot_time = _meta_ns(topic, f, ns)
    width, height = f.integer("width", 1, 1 << 16), f.integer("height", 1, 1 << 16)
    if topic == CAMERA_JPEG_TOPIC:
        image = decode_foxglove(JPEG_IMAGE_SCHEMA, data)
        if image.format != "jpeg":
            raise BadRecording(f"{topic}: format must be jpeg, got {image.format!r}")
        fmt = "jpeg"
    elif topic == CAMERA_RAW_TOPIC:
        image = decode_foxglove(RAW_IMAGE_SCHEMA, data)
        if image.encoding != _RAW_ENCODING or (image.width, image.height) != (width, height):
            raise BadRecording(f"{topic}: only {width}x{height} 8UC3 YCbCr frames are replayed")
        if len(image.data) != width * height * 3:
            raise BadRecording(f"{topic}: {len(image.data)} bytes for a {width}x{height} frame")
        fmt = "YCbCr"
    else:
        raise BadRecording(f"{topic} is not a camera topic")
    return CameraFrame(robot_time, f.integer("seq"), width, height, fmt, bytes(image.data))


def audio_from_records(meta: object, data: bytes, ns: int) -> AudioChunk:
    """The :class:`AudioChunk` of a format-2 ``foxglove.RawAudio`` (logged at ``ns``) and the
    ``aibo.AudioMeta`` written before it. Raises :class:`~aibo_driver.errors.BadRecording` if
    either breaks its schema or they disagree."""
    f = _Fields(AUDIO_META_TOPIC, meta)
    robot_time = _meta_ns(AUDIO_TOPIC, f, ns)
    sound = decode_foxglove("foxglove.RawAudio", data)
    if sound.format != "pcm-s16":
        raise BadRecording(f"{AUDIO_TOPIC}: format must be pcm-s16, got {sound.format!r}")
    channels = sound.number_of_channels
    if not 1 <= channels <= 16 or len(sound.data) % (2 * channels):
        raise BadRecording(f"{AUDIO_TOPIC}: {len(sound.data)} bytes in {channels} channels")
    if not 1 <= sound.sample_rate <= 1_000_000:
        raise BadRecording(f"{AUDIO_TOPIC}: sample rate {sound.sample_rate}")
    samples = np.frombuffer(sound.data, dtype="<i2").astype(np.int16).reshape(-1, channels)
    return AudioChunk(robot_time, f.integer("seq"), sound.sample_rate, samples, f.integer("gap"))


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
