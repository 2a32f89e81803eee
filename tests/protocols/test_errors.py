"""Bad input to protocols' public functions gives errors of the one hierarchy (protocols.errors),
each also its built-in; decoders given garbage raise only ProtocolError."""

from __future__ import annotations

import contextlib
import math
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols import ers7
from protocols.errors import (
    AiboError,
    BadArgument,
    PersistentError,
    ProtocolError,
    UnknownName,
    WrongType,
)
from protocols.link import control, envelope, streams
from protocols.link.control import Heartbeat, Reply, Request
from protocols.link.envelope import Envelope, MessageType, Stream
from protocols.link.streams import AudioBlock, CameraImage, SensorSample, Vector
from protocols.urbi import commands, encoder
from protocols.urbi.commands import CommandError
from protocols.urbi.decoder import PayloadError, UrbiDecoder, parse_payload
from protocols.urbi.encoder import EncodeError
from protocols.urbi.messages import (
    BinaryMessage,
    NumberMessage,
    StringMessage,
    SystemMessage,
)
from protocols.urbi.script import ScriptError, ScriptParser

# ---------------------------------------------------------------------------- the classes


@pytest.mark.parametrize(
    ("cls", "builtin"),
    [(CommandError, ValueError), (EncodeError, ValueError), (PayloadError, ProtocolError)],
)
def test_protocol_errors_derive_from_the_hierarchy_and_keep_their_builtins(cls, builtin):
    assert issubclass(cls, PersistentError) and issubclass(cls, builtin)


def test_a_payload_error_keeps_its_reason_and_index_when_pickled():
    with pytest.raises(PayloadError) as info:
        parse_payload(b'"unterminated', 0, None)
    err = pickle.loads(pickle.dumps(info.value))
    assert (type(err), err.reason, err.index) == (PayloadError, info.value.reason, 0)
    assert str(err) == "unterminated string"


# ---------------------------------------------------------------------------- ers7 lookups


@pytest.mark.parametrize("name", ["headTurn", "", "HEADPAN", 7, None, ["headPan"]])
def test_an_unknown_device_name_is_an_unknown_name(name):
    with pytest.raises(UnknownName) as info:
        ers7.device(name)
    assert isinstance(info.value, KeyError)
    assert str(info.value).startswith(f"no ERS-7 device named {name!r};")  # not a quoted repr


@pytest.mark.parametrize("name", ["ledF1", "accelX", "headSensor", "nope"])
def test_a_name_that_is_not_a_joint_is_an_unknown_name(name):
    with pytest.raises(UnknownName, match=repr(name)):
        ers7.joint(name)
    assert ers7.joint("headPan").name == "headPan" and ers7.device("distanceFar").name == "distance"


# ---------------------------------------------------------------------------- the Link codec

_ENVELOPE = Envelope(MessageType.DATA, Stream.SENSORS, 1, 0, 0.5, 0)


@pytest.mark.parametrize(
    ("fields", "error"),
    [
        ({"seq": -1}, BadArgument),
        ({"minor": 256}, BadArgument),
        ({"robot_time": -1.0}, BadArgument),
        ({"stream": Stream.NONE}, BadArgument),
        ({"seq": "1"}, WrongType),
        ({"robot_time": None}, WrongType),
        ({"minor": 1.5}, BadArgument),
    ],
)
def test_envelope_fields_give_typed_errors(fields, error):
    with pytest.raises(error):
        envelope.encode(_ENVELOPE._replace(**fields), b"x")


def test_envelope_bodies_and_envelopes_of_the_wrong_type_are_wrong_types():
    with pytest.raises(WrongType):
        envelope.encode(_ENVELOPE, "text")  # type: ignore[arg-type]
    with pytest.raises(WrongType):
        envelope.encode(None, b"")  # type: ignore[arg-type]
    with pytest.raises(BadArgument, match="cap"):
        envelope.encode(_ENVELOPE, bytes(envelope.MAX_BODY + 1))


def _sample(**changes) -> SensorSample:
    fields = {
        "seq": 1,
        "joints": dict.fromkeys(streams.JOINTS, 0.0),
        "touch": dict.fromkeys(streams.TOUCH, 0.0),
        "buttons": dict.fromkeys(streams.SWITCHES, False),
        "distances": dict.fromkeys(streams.DISTANCES, 0.5),
        "accel": (0.0, 0.0, -9.81),
        "battery": 0.5,
    }
    return SensorSample(**{**fields, **changes})


@pytest.mark.parametrize(
    ("body", "error"),
    [
        (_sample(seq=-1), BadArgument),
        (_sample(joints={}), BadArgument),
        (_sample(accel=(0.0, 0.0)), BadArgument),
        (_sample(battery=math.inf), BadArgument),
        (_sample(seq="1"), WrongType),
        (_sample(joints=None), WrongType),
        (CameraImage(1, 2, 2, "png", b"x"), BadArgument),
        (CameraImage(1, 2, 2, "YCbCr", b"\x00" * 11), BadArgument),
        (CameraImage(1, "2", 2, "jpeg", b"x"), WrongType),
        (CameraImage(1, 2, 2, "jpeg", None), WrongType),
        (AudioBlock(1, 16000, 2, b"\x00" * 3), BadArgument),
        (AudioBlock(1, None, 2, b"\x00" * 4), WrongType),
        (Vector(1, 2**16, ()), BadArgument),
        (Vector(1, 1, ("x",)), BadArgument),
        (Vector(1, 1, None), WrongType),
        ("not a body", WrongType),
        (None, WrongType),
    ],
)
def test_stream_bodies_that_break_their_layout_give_typed_errors(body, error):
    with pytest.raises(error):
        streams.encode_data(body)


def test_good_stream_bodies_still_encode():
    for body in (_sample(), CameraImage(1, 2, 2, "YCbCr", bytes(12)), Vector(1, 1, (1.0,))):
        assert streams.decode_data(streams.stream_of(body), streams.encode_data(body)) == body


@pytest.mark.parametrize(
    ("message", "error"),
    [
        (Reply(True, {"x": math.nan}), BadArgument),
        (Reply(True, {"x": b"bytes"}), WrongType),
        (Request("a", "b", "op", {}, 1.0, "not bytes"), WrongType),  # type: ignore[arg-type]
        (Request("a", "b", "op", {}, 1.0, bytes(envelope.MAX_BODY)), BadArgument),
        ("not a message", WrongType),
    ],
)
def test_control_messages_that_cannot_be_sent_give_typed_errors(message, error):
    with pytest.raises(error):
        control.encode_control(message)
    assert control.encode_control(Heartbeat("a", "b"))


# ---------------------------------------------------------------------------- URBI


@pytest.mark.parametrize(("max_line", "max_binary"), [(10, 0), (128.0, 0), (128, -1), (128, "x")])
def test_decoder_limits_are_bad_arguments(max_line, max_binary):
    with pytest.raises(BadArgument):
        UrbiDecoder(max_line=max_line, max_binary=max_binary)


@pytest.mark.parametrize(
    "message",
    [
        StringMessage(0, None, None),  # type: ignore[arg-type]
        StringMessage(0, None, "\u20ac"),
        NumberMessage(0, None, 10**400),
        NumberMessage(0, None, "1"),  # type: ignore[arg-type]
        SystemMessage(0, "bad tag!", "x"),
        SystemMessage(-1, None, "x"),
        BinaryMessage(0, None, None, b"x"),  # type: ignore[arg-type]
        BinaryMessage(0, None, ("raw",), "text"),  # type: ignore[arg-type]
        "not a message",
    ],
)
def test_the_urbi_encoder_refuses_with_encode_errors(message):
    with pytest.raises(EncodeError) as info:
        encoder.encode(message)
    assert isinstance(info.value, BadArgument)


def test_the_encoder_still_writes_what_it_wrote():
    assert encoder.encode(NumberMessage(5, "t", 1.5)) == b"[00000005:t] 1.500000\n"
    assert encoder.encode(BinaryMessage(1, None, ("raw",), b"ab")) == b"[00000001] BIN 2 raw\nab"


@pytest.mark.parametrize(
    "build",
    [
        lambda: commands.assign("head Pan", 1),
        lambda: commands.assign("headPan", math.nan),
        lambda: commands.assign("headPan", 1, time_ms=-1),
        lambda: commands.assign("headPan", 1, time_ms=1, speed=1),
        lambda: commands.statement("x", "tag", "."),
        lambda: commands.read("headPan", "loop"),
        lambda: commands.motor(1),
        lambda: commands.call(None),
        lambda: commands.every("t", 0, "x"),
        lambda: commands.upload("speaker", -1),
        lambda: commands.upload("speaker", "text"),
        lambda: commands.upload("speaker", None),
        lambda: commands.upload("speaker", 4),
        lambda: commands.upload("speaker", b"ab", fmt="mp3"),
        lambda: commands.format_value([1]),
    ],
)
def test_the_command_builder_refuses_with_command_errors(build):
    with pytest.raises(CommandError) as info:
        build()
    assert isinstance(info.value, BadArgument) and isinstance(info.value, ValueError)


_ANYTHING = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(),
    st.text(max_size=8),
    st.binary(max_size=8),
    st.lists(st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None)
@given(device=_ANYTHING, value=_ANYTHING, extra=_ANYTHING, tag=st.one_of(st.none(), _ANYTHING))
def test_the_command_builder_raises_nothing_but_command_errors(device, value, extra, tag):
    for build in (
        lambda: commands.assign(device, value, time_ms=extra, tag=tag),
        lambda: commands.call("robot.walk", value, extra, tag=tag),
        lambda: commands.upload(device, value, rate=extra),
        lambda: commands.statement(value, tag, extra),
        lambda: commands.every(tag, value, extra),
    ):
        with contextlib.suppress(CommandError):
            assert isinstance(build(), bytes)


@settings(max_examples=300, deadline=None)
@given(time_ms=_ANYTHING, tag=_ANYTHING, value=_ANYTHING)
def test_the_urbi_encoder_raises_nothing_but_encode_errors(time_ms, tag, value):
    for message in (
        NumberMessage(time_ms, tag, value),
        StringMessage(time_ms, tag, value),
        SystemMessage(time_ms, tag, value),
        BinaryMessage(time_ms, tag, ("raw",), value),
    ):
        with contextlib.suppress(EncodeError):
            assert isinstance(encoder.encode(message), bytes)


# ---------------------------------------------------------------------------- decoders on garbage


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=300))
def test_decoders_given_garbage_raise_only_protocol_errors(data):
    """Whatever the bytes, a decoder answers a message, None or a ProtocolError: never a bare
    built-in error (the fuzz tests of each decoder check the rest)."""
    decoder, parser = UrbiDecoder(max_line=128, max_binary=64), ScriptParser(max_statement=64)
    decoder.feed(data)
    parser.feed(data)
    for step in (decoder.next_message, parser.next_statement):
        for _ in range(len(data) + 2):
            try:
                if step() is None:
                    break
            except ProtocolError as err:
                assert isinstance(err, AiboError)
    for decode in (
        lambda: envelope.decode(data),
        lambda: streams.decode_data(Stream.SENSORS, data),
        lambda: streams.decode_data(Stream.CAMERA, data),
        lambda: streams.decode_data(Stream.OBSERVATION, data),
        lambda: control.decode_control(Request, data),
        lambda: control.decode_control(Reply, data),
    ):
        with contextlib.suppress(ProtocolError):
            decode()


def test_a_script_error_is_a_protocol_error_with_its_offset():
    parser = ScriptParser()
    parser.feed(b"headPan.val = ;")
    with pytest.raises(ScriptError) as info:
        parser.next_statement()
    assert isinstance(info.value, ProtocolError) and info.value.offset is not None
