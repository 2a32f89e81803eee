"""Stream bodies of the Aibo Link (DATA messages): sensors, camera, audio, vectors.

Fixed little-endian binary layouts, because these are the hot paths (every 32 ms each). The
envelope carries the robot time; the body starts with the robot's own frame number (``seq``,
one per 32 ms work cycle), which is not the envelope's per-stream message counter.
Units are SI and radians, as in the driver's API (the wire units of URBI are converted once,
in protocols/ers7.py, before anything reaches the Link).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from protocols import ers7
from protocols.errors import BadArgument, ProtocolError, WrongType
from protocols.link.envelope import HEADER, MAX_BODY, Stream, packing_error

__all__ = [
    "CAMERA_FORMATS",
    "SENSOR_FIELDS",
    "AudioBlock",
    "CameraImage",
    "SensorSample",
    "Vector",
    "decode_data",
    "encode_data",
]

JOINTS: tuple[str, ...] = ers7.URBI_JOINT_ORDER
TOUCH: tuple[str, ...] = tuple(b.name for b in ers7.BUTTONS if b.kind == "touch")
SWITCHES: tuple[str, ...] = tuple(b.name for b in ers7.BUTTONS if b.kind == "switch")
DISTANCES: tuple[str, ...] = tuple(s.name for s in ers7.SENSORS if s.unit == "cm")
ACCEL: tuple[str, ...] = tuple(s.name for s in ers7.SENSORS if s.unit == "m/s2")
#: The values of a sensors body, in order, after its seq (announced in the stream catalogue).
SENSOR_FIELDS: tuple[str, ...] = (*JOINTS, *TOUCH, *SWITCHES, *DISTANCES, *ACCEL, "battery")
CAMERA_FORMATS: tuple[str, ...] = ("jpeg", "YCbCr")  # format code = index
MAX_SIDE = 1024  # pixels; the ERS-7 camera is 208x160
MAX_AUDIO_FRAMES = 65536  # per message; the ERS-7 sends 512 per 32 ms
MAX_VECTOR = 4096

_SEQ = struct.Struct("<q")
_SENSORS = struct.Struct(f"<q{len(SENSOR_FIELDS)}d")
_CAMERA = struct.Struct("<qHHB3x")
_AUDIO = struct.Struct("<qIBB2x")
_VECTOR = struct.Struct("<qHH4x")
_AT = HEADER.size  # body offsets are reported from the start of the frame


@dataclass(frozen=True, slots=True)
class SensorSample:
    """Every body sensor of one work cycle (the driver's SensorFrame without its times)."""

    seq: int
    joints: dict[str, float]  # rad
    touch: dict[str, float]  # raw AD
    buttons: dict[str, bool]  # paws, chin, Wi-Fi switch
    distances: dict[str, float]  # m
    accel: tuple[float, float, float]  # m/s^2
    battery: float | None = None  # 0..1; NaN on the wire when unknown


@dataclass(frozen=True, slots=True)
class CameraImage:
    """One camera frame as the robot sent it: JPEG bytes or interleaved Y, Cb, Cr bytes."""

    seq: int
    width: int
    height: int
    format: str
    data: bytes


@dataclass(frozen=True, slots=True)
class AudioBlock:
    """One microphone buffer: interleaved signed 16-bit little-endian samples."""

    seq: int
    rate: int
    channels: int
    data: bytes


@dataclass(frozen=True, slots=True)
class Vector:
    """A float64 vector with a layout version (the observation vector, OBSERVATION.md)."""

    seq: int
    version: int
    values: tuple[float, ...]


DataBody = SensorSample | CameraImage | AudioBlock | Vector
_Raise = Callable[[str], Exception]  # BadArgument when encoding, ProtocolError when decoding
_STREAM_OF = {SensorSample: Stream.SENSORS, CameraImage: Stream.CAMERA, AudioBlock: Stream.AUDIO}


def stream_of(body: DataBody) -> Stream:
    """The stream a body travels on (vectors: the observation stream)."""
    return _STREAM_OF.get(type(body), Stream.OBSERVATION)


# ---------------------------------------------------------------------------- encode


def encode_data(body: DataBody) -> bytes:
    """The body bytes of one stream message.

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) if the body does not fit its
    layout, :class:`~protocols.errors.WrongType` (a ``TypeError``) if ``body`` is not a stream body
    or a field is of the wrong type.
    """
    try:
        return _encode_data(body)
    except (TypeError, AttributeError, ValueError, OverflowError, struct.error) as err:
        raise packing_error(err, body) from None


def _encode_data(body: DataBody) -> bytes:
    if not isinstance(body, SensorSample | CameraImage | AudioBlock | Vector):
        raise WrongType(
            f"not a Link stream body (SensorSample, CameraImage, AudioBlock, Vector): {body!r}"
        )
    if body.seq < 0 or body.seq >= 2**63:
        raise BadArgument(f"seq must be 0..2**63-1: {body.seq}")
    if isinstance(body, SensorSample):
        return _encode_sensors(body)
    if isinstance(body, CameraImage):
        if body.format not in CAMERA_FORMATS:
            raise BadArgument(f"camera format must be one of {CAMERA_FORMATS}: {body.format!r}")
        _check_image(body.format, body.width, body.height, len(body.data), BadArgument)
        code = CAMERA_FORMATS.index(body.format)
        return _CAMERA.pack(body.seq, body.width, body.height, code) + bytes(body.data)
    if isinstance(body, AudioBlock):
        _check_audio(body.rate, body.channels, len(body.data), BadArgument)
        return _AUDIO.pack(body.seq, body.rate, body.channels, 16) + bytes(body.data)
    if isinstance(body, Vector):
        if not (0 <= body.version < 2**16 and len(body.values) <= MAX_VECTOR):
            raise BadArgument(f"vector version must be u16 and at most {MAX_VECTOR} values")
        n = len(body.values)
        return _VECTOR.pack(body.seq, body.version, n) + struct.pack(f"<{n}d", *body.values)
    raise AssertionError("cannot happen: the body's type was checked above")


def _encode_sensors(s: SensorSample) -> bytes:
    try:
        values = [
            *(s.joints[n] for n in JOINTS),
            *(s.touch[n] for n in TOUCH),
            *(1.0 if s.buttons[n] else 0.0 for n in SWITCHES),
            *(s.distances[n] for n in DISTANCES),
            *s.accel,
            math.nan if s.battery is None else s.battery,
        ]
    except KeyError as err:
        raise BadArgument(f"sensor sample lacks {err.args[0]!r}") from None
    if len(values) != len(SENSOR_FIELDS):
        raise BadArgument(f"sensor sample has {len(s.accel)} accelerometer axes, not 3")
    if any(math.isinf(v) for v in values):
        raise BadArgument("sensor values must be finite (NaN: not read)")
    return _SENSORS.pack(s.seq, *values)


def _check_image(fmt: str, width: int, height: int, size: int, error: _Raise) -> None:
    if not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise error(f"image size {width}x{height} is outside 1..{MAX_SIDE}")
    if fmt == "YCbCr" and size != width * height * 3:
        raise error(f"YCbCr {width}x{height} needs {width * height * 3} bytes, has {size}")
    if size == 0 or size > MAX_BODY - _CAMERA.size:
        raise error(f"image data of {size} bytes is empty or over the cap")


def _check_audio(rate: int, channels: int, size: int, error: _Raise) -> None:
    if not (1 <= rate <= 192_000 and 1 <= channels <= 8):
        raise error(f"audio rate {rate} Hz / {channels} channels out of range")
    frame = 2 * channels
    if size == 0 or size % frame or size // frame > MAX_AUDIO_FRAMES:
        raise error(f"{size} audio bytes are not 1..{MAX_AUDIO_FRAMES} frames of {frame} bytes")


# ---------------------------------------------------------------------------- decode


def decode_data(stream: Stream, body: bytes | memoryview) -> DataBody:
    """Decode the body of a DATA message of ``stream`` (:class:`ProtocolError` if malformed)."""
    view = memoryview(body)
    if len(view) < _SEQ.size or _SEQ.unpack_from(view)[0] < 0:
        raise ProtocolError("stream body must start with a frame seq >= 0", _AT)
    if stream == Stream.SENSORS:
        return _decode_sensors(view)
    if stream == Stream.CAMERA:
        return _decode_camera(view)
    if stream == Stream.AUDIO:
        return _decode_audio(view)
    if stream == Stream.OBSERVATION:
        return _decode_vector(view)
    raise ProtocolError(f"no stream {stream}", 6)


def _decode_sensors(view: memoryview) -> SensorSample:
    if len(view) != _SENSORS.size:
        raise ProtocolError(f"sensors body is {len(view)} bytes, not {_SENSORS.size}", _AT)
    seq, *values = _SENSORS.unpack(view)
    for i, v in enumerate(values):
        if math.isinf(v):
            raise ProtocolError(f"sensor {SENSOR_FIELDS[i]} is infinite", _AT + 8 + 8 * i)
    it = iter(values)
    joints = {n: next(it) for n in JOINTS}
    touch = {n: next(it) for n in TOUCH}
    buttons = {}
    for i, n in enumerate(SWITCHES):
        v = next(it)
        if v not in (0.0, 1.0):
            at = _AT + 8 + 8 * (len(JOINTS) + len(TOUCH) + i)
            raise ProtocolError(f"switch {n} must be 0 or 1, is {v!r}", at)
        buttons[n] = v == 1.0
    distances = {n: next(it) for n in DISTANCES}
    accel = (next(it), next(it), next(it))
    battery = next(it)
    return SensorSample(
        seq, joints, touch, buttons, distances, accel, None if math.isnan(battery) else battery
    )


def _decode_camera(view: memoryview) -> CameraImage:
    if len(view) < _CAMERA.size:
        raise ProtocolError(f"camera body is {len(view)} bytes, header needs {_CAMERA.size}", _AT)
    seq, width, height, code = _CAMERA.unpack_from(view)
    if code >= len(CAMERA_FORMATS):
        raise ProtocolError(f"unknown camera format code {code}", _AT + 12)
    fmt = CAMERA_FORMATS[code]
    _check_image(fmt, width, height, len(view) - _CAMERA.size, _ProtocolAt(_AT + 8))
    return CameraImage(seq, width, height, fmt, bytes(view[_CAMERA.size :]))


def _decode_audio(view: memoryview) -> AudioBlock:
    if len(view) < _AUDIO.size:
        raise ProtocolError(f"audio body is {len(view)} bytes, header needs {_AUDIO.size}", _AT)
    seq, rate, channels, bits = _AUDIO.unpack_from(view)
    if bits != 16:
        raise ProtocolError(f"audio must be 16-bit, is {bits}-bit", _AT + 13)
    _check_audio(rate, channels, len(view) - _AUDIO.size, _ProtocolAt(_AT + 8))
    return AudioBlock(seq, rate, channels, bytes(view[_AUDIO.size :]))


def _decode_vector(view: memoryview) -> Vector:
    if len(view) < _VECTOR.size:
        raise ProtocolError(f"vector body is {len(view)} bytes, header needs {_VECTOR.size}", _AT)
    seq, version, n = _VECTOR.unpack_from(view)
    if n > MAX_VECTOR or len(view) != _VECTOR.size + 8 * n:
        raise ProtocolError(f"vector of {n} values does not fill {len(view)} bytes", _AT + 10)
    return Vector(seq, version, struct.unpack_from(f"<{n}d", view, _VECTOR.size))


class _ProtocolAt:
    """Makes the shared range checks raise ProtocolError at a fixed frame offset."""

    def __init__(self, offset: int) -> None:
        self.offset = offset

    def __call__(self, reason: str) -> ProtocolError:
        return ProtocolError(reason, self.offset)
