"""WorldState packets (port 10031) and PID gains (port 10032): dataclasses, encoders, decoders.

Facts: ``aibo-remote-interfaces.md`` section 2.3. Two layouts, chosen by a declared version
(:func:`layout_for_version`); nothing in the bytes tells them apart.

Tekkotsu >= 4.0 (:class:`WorldState`), 374 bytes on the ERS-7::

    char[]  model name, NUL-terminated, no length      "ERS-7\\0"
    uint32  time (ms)       uint32 frame number
    uint32  NumOutputs   float outputs[NumOutputs]     47: joints rad, LEDs 0..1, ears 0/1
    uint32  NumSensors   float sensors[NumSensors]     11
    uint32  NumButtons   float buttons[NumButtons]     10
    uint32  NumPIDJoints float duties[NumPIDJoints]    18, PWM duty -1..1

The 2005 layout that Pyro reads (:class:`WorldState2005`)::

    int32 time; int32 NumPIDJoints; float positions[NumPIDJoints]; int32 NumSensors;
    float sensors[]; int32 NumButtons; float buttons[]; float duties[NumPIDJoints]

PID stream (:class:`PidGains`), 224 bytes on the ERS-7, as the robot sends it (2.8b)::

    uint32 time; uint32 NumPIDJoints; float pids[NumPIDJoints][3]   (P, I, D per joint)

Counts are read, not assumed, so other models' packets decode too; the ERS-7 counts are in
:mod:`protocols.tekkotsu.body`. Floats are float32: the dataclasses round them on construction, so
``decode(encode(m)) == m`` for every message that can be built (NaN aside, which is never equal).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from protocols.errors import BadArgument, ProtocolError, WrongType
from protocols.tekkotsu.framing import PacketDecoder
from protocols.tekkotsu.loadsave import (
    EncodeError,
    Malformed,
    NeedMore,
    Reader,
    check_uint,
    f32_tuple,
    float32s,
    int32,
    uint32,
)

__all__ = [
    "LAYOUT_4",
    "LAYOUT_2005",
    "MAX_MODEL_NAME",
    "PidDecoder",
    "PidGains",
    "WorldState",
    "WorldState2005",
    "WorldStateDecoder",
    "decode_world_state",
    "encode_pids",
    "encode_world_state",
    "layout_for_version",
]

Layout = Literal["4.0", "2005"]
LAYOUT_4: Layout = "4.0"
LAYOUT_2005: Layout = "2005"
#: The longest model name the decoder takes (a decoder limit; the ERS-7 sends "ERS-7").
MAX_MODEL_NAME = 63
_MODEL_RE = re.compile(rb"[\x21-\x7e][\x20-\x7e]*")  # printable ASCII, not starting blank
_DEFAULT_MAX = 16384


def layout_for_version(version: str) -> Layout:
    """The WorldState layout a Tekkotsu version sends: ``"4.0"`` for 4.0 and later, ``"2005"``
    for 2.x (``"2005"`` itself is also taken). The reference knows no 3.x server, so 3.x is
    refused rather than guessed.

    Raises :class:`~protocols.errors.BadArgument` for a version that is neither.
    """
    if not isinstance(version, str):
        raise WrongType(f"version must be a str, got {type(version).__name__}")
    if version in (LAYOUT_4, LAYOUT_2005):
        return version  # type: ignore[return-value]
    match = re.fullmatch(r"(\d+)(?:\.\d+)*", version.strip())
    if match is not None:
        major = int(match.group(1))
        if major >= 4:
            return LAYOUT_4
        if major == 2:
            return LAYOUT_2005
    raise BadArgument(
        f"no known WorldState layout for Tekkotsu version {version!r}: give '4.0' (or later) "
        "or '2005' (2.x, the layout Pyro reads)"
    )


def _int(value: int, what: str, signed: bool) -> int:
    if signed:
        int32(value, what)
    else:
        check_uint(value, what)
    return value


@dataclass(frozen=True, slots=True)
class WorldState:
    """One Tekkotsu >= 4.0 WorldState packet. On the ERS-7, ``outputs`` are in
    ``body.OUTPUT_NAMES`` order (47), ``sensors`` in ``SENSOR_NAMES`` (11), ``buttons`` in
    ``BUTTON_NAMES`` (10) and ``duties`` in ``PID_JOINT_NAMES`` (18).

    Raises WrongType / :class:`EncodeError` for a field the wire cannot carry.
    """

    model: str
    time_ms: int
    frame: int
    outputs: tuple[float, ...]
    sensors: tuple[float, ...]
    buttons: tuple[float, ...]
    duties: tuple[float, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.model, str):
            raise WrongType(f"model must be a str, got {type(self.model).__name__}")
        raw = self.model.encode("ascii", "replace")
        if not self.model.isascii() or len(raw) > MAX_MODEL_NAME or not _MODEL_RE.fullmatch(raw):
            raise EncodeError(
                f"model must be 1..{MAX_MODEL_NAME} printable ASCII characters, not starting "
                f"with a space: {self.model[:80]!r}"
            )
        _int(self.time_ms, "time_ms", False)
        _int(self.frame, "frame", False)
        for name in ("outputs", "sensors", "buttons", "duties"):
            object.__setattr__(self, name, f32_tuple(getattr(self, name), name))


@dataclass(frozen=True, slots=True)
class WorldState2005:
    """One WorldState packet of the 2005 layout (no model name, no frame number, only the PID
    joints' positions). ``time_ms`` is signed there. ``duties`` has one value per position.

    Raises WrongType / :class:`EncodeError` for a field the wire cannot carry.
    """

    time_ms: int
    positions: tuple[float, ...]
    sensors: tuple[float, ...]
    buttons: tuple[float, ...]
    duties: tuple[float, ...]

    def __post_init__(self) -> None:
        _int(self.time_ms, "time_ms", True)
        for name in ("positions", "sensors", "buttons", "duties"):
            object.__setattr__(self, name, f32_tuple(getattr(self, name), name))
        if len(self.duties) != len(self.positions):
            raise EncodeError(
                f"the 2005 layout has one duty per PID joint: {len(self.positions)} positions, "
                f"{len(self.duties)} duties"
            )


@dataclass(frozen=True, slots=True)
class PidGains:
    """One PID-stream packet: ``gains[j] = (P, I, D)`` for each PID joint (``PID_JOINT_NAMES``).

    Raises WrongType / :class:`EncodeError` for a field the wire cannot carry.
    """

    time_ms: int
    gains: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        _int(self.time_ms, "time_ms", False)
        if isinstance(self.gains, str | bytes) or not hasattr(self.gains, "__iter__"):
            raise WrongType("gains must be a sequence of (P, I, D) triples")
        triples = []
        for j, triple in enumerate(self.gains):
            values = f32_tuple(triple, f"gains[{j}]")
            if len(values) != 3:
                raise EncodeError(f"gains[{j}] must be (P, I, D), got {len(values)} values")
            triples.append(values)
        object.__setattr__(self, "gains", tuple(triples))


# -- encoding ------------------------------------------------------------------------------------


def _counted(values: tuple[float, ...], signed: bool = False) -> bytes:
    return (int32 if signed else uint32)(len(values)) + float32s(values)


def encode_world_state(packet: WorldState | WorldState2005) -> bytes:
    """The bytes of one packet, in the layout of its class.

    Raises :class:`~protocols.errors.WrongType` for anything else.
    """
    if isinstance(packet, WorldState):
        return b"".join(
            (
                packet.model.encode("ascii") + b"\0",
                uint32(packet.time_ms),
                uint32(packet.frame),
                _counted(packet.outputs),
                _counted(packet.sensors),
                _counted(packet.buttons),
                _counted(packet.duties),
            )
        )
    if isinstance(packet, WorldState2005):
        return b"".join(
            (
                int32(packet.time_ms),
                _counted(packet.positions, True),
                _counted(packet.sensors, True),
                _counted(packet.buttons, True),
                float32s(packet.duties),
            )
        )
    raise WrongType(f"not a WorldState packet: {type(packet).__name__}")


def encode_pids(packet: PidGains) -> bytes:
    """The bytes of one PID-stream packet. Raises :class:`~protocols.errors.WrongType`."""
    if not isinstance(packet, PidGains):
        raise WrongType(f"not a PidGains packet: {type(packet).__name__}")
    flat = tuple(v for triple in packet.gains for v in triple)
    return uint32(packet.time_ms) + uint32(len(packet.gains)) + float32s(flat)


# -- decoding ------------------------------------------------------------------------------------


def _read_4(r: Reader) -> WorldState:
    name_at = r.pos
    model = r.cstring(MAX_MODEL_NAME)
    if not _MODEL_RE.fullmatch(model):
        raise Malformed("model name is not printable ASCII", name_at)
    time_ms, frame = r.u32(), r.u32()
    arrays = [r.floats(r.count(what)) for what in ("output", "sensor", "button", "PID joint")]
    return WorldState(model.decode("ascii"), time_ms, frame, *arrays)


def _read_2005(r: Reader) -> WorldState2005:
    time_ms = r.i32()
    positions = r.floats(r.count("PID joint", signed=True))
    sensors = r.floats(r.count("sensor", signed=True))
    buttons = r.floats(r.count("button", signed=True))
    return WorldState2005(time_ms, positions, sensors, buttons, r.floats(len(positions)))


class WorldStateDecoder(PacketDecoder):
    """Incremental decoder of the WorldState stream in the layout of ``version`` (see
    :func:`layout_for_version`); yields :class:`WorldState` or :class:`WorldState2005`.

    After an error the >= 4.0 decoder resumes at the next ``model`` name followed by its NUL
    (``model`` given, or learnt from the first good packet); before it knows one, and in the
    2005 layout (which has no marker), at the next offset where a whole packet parses.

    Raises :class:`~protocols.errors.BadArgument` for an unknown version or a bad cap.
    """

    def __init__(
        self, version: str = LAYOUT_4, *, model: str | None = None, max_message: int = _DEFAULT_MAX
    ) -> None:
        super().__init__(max_message=max_message)
        self.layout = layout_for_version(version)
        self._read = _read_4 if self.layout == LAYOUT_4 else _read_2005
        self._marker: bytes | None = None
        if model is not None:
            self._set_model(WorldState(model, 0, 0, (), (), (), ()).model)

    def _set_model(self, model: str) -> None:
        self._marker = model.encode("ascii") + b"\0"
        self._MARKER_KEEP = len(self._marker) - 1

    def _parse(self, reader: Reader) -> WorldState | WorldState2005:
        packet = self._read(reader)
        if self._marker is None and self.layout == LAYOUT_4:
            self._set_model(packet.model)
        return packet

    def _resync(self, buf: bytearray, pos: int) -> int | None:
        if self._marker is None:
            return pos
        found = buf.find(self._marker, pos)
        return None if found < 0 else found


class PidDecoder(PacketDecoder):
    """Incremental decoder of the PID stream (port 10032); yields :class:`PidGains`."""

    def __init__(self, *, max_message: int = _DEFAULT_MAX) -> None:
        super().__init__(max_message=max_message)

    def _parse(self, reader: Reader) -> PidGains:
        time_ms = reader.u32()
        joints = reader.count("PID joint")
        flat = reader.floats(3 * joints)
        return PidGains(time_ms, tuple(flat[i : i + 3] for i in range(0, len(flat), 3)))


def decode_world_state(data: bytes, version: str = LAYOUT_4) -> WorldState | WorldState2005:
    """Exactly one packet from ``data`` (no byte more or less).

    Raises :class:`~protocols.errors.ProtocolError` if ``data`` is not one whole packet and
    :class:`~protocols.errors.BadArgument` for an unknown version.
    """
    read = _read_4 if layout_for_version(version) == LAYOUT_4 else _read_2005
    reader = Reader(data, 0, len(data), 1 << 62)  # no cap: a short packet is truncated
    try:
        packet = read(reader)
    except NeedMore:
        raise ProtocolError(f"truncated WorldState packet ({len(data)} bytes)", len(data)) from None
    except Malformed as bad:
        raise ProtocolError(bad.reason, bad.index) from None
    if reader.pos != len(data):
        raise ProtocolError("bytes after the WorldState packet", reader.pos)
    return packet
