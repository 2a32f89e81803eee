"""Fuzzing the Link codec: whatever bytes arrive, decoding returns a message or raises a typed
ProtocolError; whatever the codec packs, it unpacks to the same thing."""

from __future__ import annotations

import dataclasses
import json
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.errors import ProtocolError
from protocols.link import (
    CAMERA_FORMATS,
    CONTROL_TYPES,
    HEADER,
    MAX_BODY,
    OPS,
    AudioBlock,
    CameraImage,
    Envelope,
    Heartbeat,
    MessageType,
    Reply,
    Request,
    SensorSample,
    Status,
    Stream,
    Vector,
    pack,
    unpack,
)
from protocols.link.envelope import encode
from protocols.link.streams import DISTANCES, JOINTS, SWITCHES, TOUCH

FAST = settings(
    max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow]
)


def canon(value):
    """A comparable form in which NaN equals NaN and dict order does not matter."""
    if dataclasses.is_dataclass(value):
        return (type(value).__name__, canon(dataclasses.asdict(value)))
    if isinstance(value, dict):
        return tuple(sorted((k, canon(v)) for k, v in value.items()))
    if isinstance(value, tuple | list):
        return tuple(canon(v) for v in value)
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


def decodes_or_typed(frame: bytes) -> None:
    try:
        unpack(frame)
    except ProtocolError as err:
        assert err.reason and (err.offset is None or 0 <= err.offset <= max(len(frame), 44))


# -- arbitrary bytes -----------------------------------------------------------------------------


@FAST
@given(st.binary(max_size=400))
def test_random_bytes_give_typed_errors(data):
    decodes_or_typed(data)
    decodes_or_typed(b"ALNK\x01" + data)


@FAST
@given(
    kind=st.sampled_from(list(MessageType)),
    stream=st.sampled_from(list(Stream)),
    seq=st.integers(0, 2**64 - 1),
    robot_time=st.floats(allow_nan=True, allow_infinity=True),
    body=st.binary(max_size=600),
)
def test_random_bodies_behind_a_valid_header_give_typed_errors(kind, stream, seq, robot_time, body):
    header = HEADER.pack(b"ALNK", 1, kind, stream, 0, seq, 0, robot_time, 0, len(body))
    decodes_or_typed(header + body)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=20,
)
control_keys = st.sampled_from(
    [
        "client",
        "session",
        "op",
        "args",
        "timeout",
        "ok",
        "result",
        "error",
        "type",
        "message",
        "attrs",
        "code",
        "reason",
        "version",
        "lease",
        "estop",
        "connected",
        "holder",
        "expiry",
        "name",
        "software",
        "streams",
        "body",
        "stream_port",
        "camera_port",
    ]
)


@FAST
@given(
    kind=st.sampled_from(list(CONTROL_TYPES)),
    obj=st.dictionaries(control_keys, json_values, max_size=12),
    blob=st.binary(max_size=8),
)
def test_random_json_control_bodies_give_typed_errors(kind, obj, blob):
    text = json.dumps(obj).encode()
    body = struct.pack("<I", len(text)) + text + blob
    decodes_or_typed(encode(Envelope(kind), body))


@FAST
@given(st.sampled_from(list(OPS)), st.dictionaries(st.text(max_size=10), json_values, max_size=4))
def test_requests_with_random_arguments_decode_or_give_typed_errors(op, args):
    obj = {"client": "c", "session": "s", "op": op, "args": args, "timeout": 1.0}
    text = json.dumps(obj).encode()
    decodes_or_typed(encode(Envelope(MessageType.REQUEST), struct.pack("<I", len(text)) + text))


def test_deeply_nested_json_is_a_typed_error():
    text = b"[" * 100_000 + b"]" * 100_000
    body = struct.pack("<I", len(text)) + text
    with pytest.raises(ProtocolError):
        unpack(encode(Envelope(MessageType.HEARTBEAT), body))


# -- round trips ---------------------------------------------------------------------------------

ids = st.from_regex(r"[A-Za-z0-9_.:-]{1,64}", fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
reading = st.floats(allow_infinity=False)  # NaN allowed: a value not read
robot_times = st.one_of(st.just(math.nan), st.floats(min_value=0, max_value=1e9))
frame_seqs = st.integers(0, 2**63 - 1)


def readings(names):
    return st.fixed_dictionaries({n: reading for n in names})


sensor_samples = st.builds(
    SensorSample,
    seq=frame_seqs,
    joints=readings(JOINTS),
    touch=readings(TOUCH),
    buttons=st.fixed_dictionaries({n: st.booleans() for n in SWITCHES}),
    distances=readings(DISTANCES),
    accel=st.tuples(reading, reading, reading),
    battery=st.one_of(st.none(), st.floats(0, 1)),
)


@st.composite
def camera_images(draw):
    fmt = draw(st.sampled_from(CAMERA_FORMATS))
    w, h = draw(st.integers(1, 16)), draw(st.integers(1, 16))
    size = w * h * 3 if fmt == "YCbCr" else draw(st.integers(1, 64))
    return CameraImage(draw(frame_seqs), w, h, fmt, draw(st.binary(min_size=size, max_size=size)))


@st.composite
def audio_blocks(draw):
    channels = draw(st.integers(1, 8))
    frames = draw(st.integers(1, 32))
    data = draw(st.binary(min_size=2 * channels * frames, max_size=2 * channels * frames))
    return AudioBlock(draw(frame_seqs), draw(st.integers(1, 192_000)), channels, data)


vectors = st.builds(
    Vector,
    seq=frame_seqs,
    version=st.integers(0, 2**16 - 1),
    values=st.lists(st.floats(), max_size=64).map(tuple),
)
requests = st.builds(
    lambda op, client, session, timeout, value: Request(
        client, session, op, {name: value for name in OPS[op].required}, timeout
    ),
    op=st.sampled_from([name for name, op in OPS.items() if not op.blob]),
    client=ids,
    session=ids,
    timeout=st.floats(min_value=1e-3, max_value=3600),
    value=st.one_of(finite, st.text(max_size=30), st.dictionaries(st.text(max_size=8), finite)),
)
bodies = st.one_of(
    sensor_samples,
    camera_images(),
    audio_blocks(),
    vectors,
    requests,
    st.builds(Heartbeat, ids, ids),
    st.builds(Reply, st.just(True), st.dictionaries(st.text(max_size=8), finite, max_size=4)),
    st.builds(
        Status,
        ids,
        st.booleans(),
        st.booleans(),
        st.sampled_from(["you", "other", "free"]),
        st.text(max_size=20),
        st.floats(0, 3600),
    ),
)


@FAST
@given(
    body=bodies,
    seq=st.integers(0, 2**64 - 1),
    ref=st.integers(0, 2**64 - 1),
    robot_time=robot_times,
    send_time=st.integers(-(2**63), 2**63 - 1),
)
def test_pack_then_unpack_gives_the_same_message(body, seq, ref, robot_time, send_time):
    frame = pack(body, seq=seq, ref=ref, robot_time=robot_time, send_time=send_time)
    envelope, decoded = unpack(frame)
    assert (envelope.seq, envelope.ref, envelope.send_time) == (seq, ref, send_time)
    assert canon(envelope.robot_time) == canon(robot_time)
    assert canon(decoded) == canon(body)


# -- what the encoder refuses --------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [
        {"seq": 2**64},
        {"ref": -1},
        {"robot_time": -0.5},
        {"robot_time": math.inf},
        {"send_time": 2**63},
    ],
)
def test_envelope_fields_out_of_range_are_refused(kwargs):
    with pytest.raises(ValueError):
        pack(Heartbeat("a", "b"), **kwargs)


def test_bodies_that_break_their_layout_are_refused():
    with pytest.raises(ValueError):
        pack(CameraImage(1, 2, 2, "YCbCr", b"\x00" * 11))  # 2x2 YCbCr needs 12 bytes
    with pytest.raises(ValueError):
        pack(AudioBlock(1, 16000, 2, b"\x00" * 3))
    with pytest.raises(ValueError):
        pack(Request("a", "b", "play_sound", {}, 1.0, b"\x00" * MAX_BODY))
    with pytest.raises(ValueError):
        pack(Reply(True, {"x": math.nan}))  # control JSON is strict
    sample = SensorSample(1, {}, {}, {}, {}, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="lacks"):
        pack(sample)
