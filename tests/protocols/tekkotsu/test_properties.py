"""Properties of every Tekkotsu codec: round trips under any split, exact encoders, fuzzing
(random and mutated bytes give only ProtocolError, memory stays under the cap, and the split of
the bytes never changes the outcome)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.tekkotsu import commands, gui, image, sound, worldstate
from tests.protocols.tekkotsu.support import comparable, decode_chunks, split

FAST = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])

u32 = st.integers(min_value=0, max_value=2**32 - 1)
u16 = st.integers(min_value=0, max_value=2**16 - 1)
u8 = st.integers(min_value=0, max_value=255)
f32s = st.lists(st.floats(width=32), max_size=6).map(tuple)
latin1_line = st.text(
    alphabet=st.characters(max_codepoint=255, exclude_characters="\n"), max_size=12
)
models = st.from_regex(r"[\x21-\x7e][\x20-\x7e]{0,10}", fullmatch=True)

world_states = st.builds(worldstate.WorldState, models, u32, u32, f32s, f32s, f32s, f32s)


@st.composite
def world_states_2005(draw):
    joints = draw(st.integers(min_value=0, max_value=5))
    joint_values = st.lists(st.floats(width=32), min_size=joints, max_size=joints).map(tuple)
    time_ms = draw(st.integers(min_value=-(2**31), max_value=2**31 - 1))
    return worldstate.WorldState2005(
        time_ms, draw(joint_values), draw(f32s), draw(f32s), draw(joint_values)
    )


pid_gains = st.builds(
    worldstate.PidGains,
    u32,
    st.lists(st.tuples(*[st.floats(width=32)] * 3), max_size=5).map(tuple),
)


@st.composite
def channels(draw, formats):
    fmt = draw(st.sampled_from(formats))
    width, height = draw(st.integers(0, 6)), draw(st.integers(0, 4))
    layer, channel_id = draw(st.integers(0, 5)), draw(st.integers(0, 5))
    if fmt in (image.JPEG_COLOR, image.JPEG_GRAYSCALE):
        data = draw(st.binary(max_size=30))
    elif fmt == image.RAW_IMAGE:
        data = draw(st.binary(min_size=width * height, max_size=width * height))
    elif fmt == image.RLE_IMAGE:
        runs = draw(st.lists(st.builds(image.RleRun, u8, u16, u16), max_size=4))
        data = image.encode_rle(
            tuple(runs), tuple(draw(st.lists(st.tuples(u8, u8, u8), max_size=3)))
        )
    else:
        data = b""
    return image.Channel(width, height, layer, channel_id, fmt, data)


@st.composite
def image_packets(draw):
    kind = draw(st.sampled_from(["jpeg colour", "single", "three"]))
    if kind == "jpeg colour":
        chans, encoding = [draw(channels([image.JPEG_COLOR]))], image.ENCODE_COLOR
    elif kind == "single":
        formats = [image.JPEG_GRAYSCALE, image.RAW_IMAGE, image.BLANK, image.RLE_IMAGE]
        chans, encoding = [draw(channels(formats))], image.ENCODE_SINGLE_CHANNEL
    else:
        formats = [image.JPEG_GRAYSCALE, image.RAW_IMAGE, image.BLANK]
        chans, encoding = [draw(channels(formats)) for _ in range(3)], image.ENCODE_COLOR
    width = max(c.width for c in chans) + draw(st.integers(0, 2))
    height = max(c.height for c in chans) + draw(st.integers(0, 2))
    return image.ImagePacket(
        encoding, draw(st.integers(0, 1)), width, height, draw(u32), draw(u32), tuple(chans)
    )


camera_messages = st.one_of(
    image_packets(),
    image_packets(),
    st.builds(image.SensorText, latin1_line.map(lambda t: "#POS\n" + t)),
    st.just(image.CloseConnection()),
)
menu_items = st.builds(
    gui.MenuItem, latin1_line, u32, st.booleans(), st.lists(latin1_line, max_size=2).map(tuple)
)
gui_replies = st.one_of(
    st.builds(gui.Refresh, latin1_line, st.lists(menu_items, max_size=3).map(tuple)),
    st.sampled_from([gui.Push(), gui.Pop(), gui.Goodbye()]),
    st.builds(gui.Load, latin1_line, latin1_line, u16),
    st.builds(gui.Close, latin1_line),
    st.builds(gui.StackDump, st.lists(latin1_line, max_size=3).map(tuple)),
    st.builds(gui.Hello, u32),
)
gui_commands = st.builds(gui.GuiCommand, st.sampled_from(gui.GUI_VERBS), st.none() | latin1_line)


@dataclass(frozen=True)
class Codec:
    name: str
    decoder: Any  # a factory of decoders for any generated message
    small: Any  # a factory with small caps, for fuzzing
    encode: Any
    messages: Any


CODECS = [
    Codec(
        "worldstate 4.0",
        worldstate.WorldStateDecoder,
        lambda: worldstate.WorldStateDecoder(max_message=256),
        worldstate.encode_world_state,
        world_states,
    ),
    Codec(
        "worldstate 2005",
        lambda: worldstate.WorldStateDecoder("2005"),
        lambda: worldstate.WorldStateDecoder("2005", max_message=256),
        worldstate.encode_world_state,
        world_states_2005(),
    ),
    Codec(
        "pids",
        worldstate.PidDecoder,
        lambda: worldstate.PidDecoder(max_message=128),
        worldstate.encode_pids,
        pid_gains,
    ),
    Codec(
        "camera",
        image.ImageDecoder,
        lambda: image.ImageDecoder(max_message=256),
        image.encode_image,
        camera_messages,
    ),
    Codec(
        "walk",
        commands.WalkDecoder,
        commands.WalkDecoder,
        commands.encode_command,
        st.builds(commands.WalkCommand, st.sampled_from(commands.WALK_CODES), st.floats(width=32)),
    ),
    Codec(
        "head",
        commands.HeadDecoder,
        commands.HeadDecoder,
        commands.encode_command,
        st.builds(commands.HeadCommand, st.sampled_from(commands.HEAD_CODES), st.floats(width=32)),
    ),
    Codec(
        "estop state",
        commands.EStopDecoder,
        commands.EStopDecoder,
        commands.encode_estop,
        st.builds(commands.EStopState, st.booleans()),
    ),
    Codec(
        "estop request",
        commands.EStopRequestDecoder,
        commands.EStopRequestDecoder,
        commands.encode_estop,
        st.builds(commands.EStopRequest, st.sampled_from(commands.ESTOP_REQUESTS)),
    ),
    Codec(
        "gui replies",
        gui.GuiDecoder,
        lambda: gui.GuiDecoder(max_line=32, max_message=128),
        gui.encode_gui,
        gui_replies,
    ),
    Codec(
        "gui commands",
        gui.GuiCommandDecoder,
        lambda: gui.GuiCommandDecoder(max_line=32),
        gui.encode_gui,
        gui_commands,
    ),
    Codec(
        "microphone",
        sound.MicDecoder,
        lambda: sound.MicDecoder(max_message=128),
        sound.encode_sound,
        st.builds(sound.MicFrame, u16, u8, st.booleans(), st.binary(max_size=200)),
    ),
    Codec(
        "speaker",
        sound.SpeakerDecoder,
        lambda: sound.SpeakerDecoder(max_message=128),
        sound.encode_sound,
        st.builds(sound.SpeakerFrame, u16, u8, st.binary(max_size=200), u8),
    ),
]
BY_NAME = {codec.name: codec for codec in CODECS}
codec_names = pytest.mark.parametrize("name", list(BY_NAME))
cuts = st.lists(st.integers(min_value=0), max_size=12)


@codec_names
@FAST
@given(data=st.data(), cut_points=cuts)
def test_a_stream_of_messages_round_trips_under_any_split(name, data, cut_points):
    codec = BY_NAME[name]
    items = data.draw(st.lists(codec.messages, max_size=5))
    wires = [codec.encode(m) for m in items]
    wire = b"".join(wires)
    events, buffered = decode_chunks(codec.decoder, split(wire, cut_points))
    assert comparable(events) == comparable(items) and buffered == 0
    # exact both ways: each decoded message encodes to the very bytes it came from
    assert [codec.encode(e) for e in events] == wires


@codec_names
@FAST
@given(data=st.data())
def test_a_truncated_stream_gives_the_whole_messages_and_waits(name, data):
    codec = BY_NAME[name]
    items = data.draw(st.lists(codec.messages, min_size=1, max_size=4))
    wire = b"".join(codec.encode(m) for m in items)
    cut = data.draw(st.integers(min_value=0, max_value=len(wire) - 1))
    events, buffered = decode_chunks(codec.decoder, [wire[:cut]])
    assert comparable(events) == comparable(items[: len(events)])  # no error on a prefix
    assert buffered == cut - sum(len(codec.encode(m)) for m in items[: len(events)])


def _fuzz_check(codec: Codec, stream: bytes, cut_points) -> None:
    """Only ProtocolError escapes (support.drain), the cap holds, splits agree."""
    events, buffered = decode_chunks(codec.small, split(stream, cut_points))
    whole, whole_buffered = decode_chunks(codec.small, [stream])
    assert comparable(events) == comparable(whole) and buffered == whole_buffered
    if not any(isinstance(e, tuple) for e in whole):  # no error: the bytes were all messages
        assert b"".join(codec.encode(e) for e in whole) == stream[: len(stream) - buffered]


@codec_names
@FAST
@given(stream=st.binary(max_size=600), cut_points=cuts)
def test_fuzz_random_bytes(name, stream, cut_points):
    _fuzz_check(BY_NAME[name], stream, cut_points)


@st.composite
def mutated(draw, codec: Codec):
    """A valid stream with a few random edits."""
    stream = bytearray(
        b"".join(codec.encode(m) for m in draw(st.lists(codec.messages, max_size=4)))
    )
    for _ in range(draw(st.integers(min_value=1, max_value=4))):
        at = draw(st.integers(min_value=0, max_value=len(stream)))
        edit = draw(st.sampled_from(["flip", "insert", "delete", "duplicate", "big"]))
        if edit == "flip" and at < len(stream):
            stream[at] ^= 1 << draw(st.integers(min_value=0, max_value=7))
        elif edit == "insert":
            stream[at:at] = draw(st.binary(min_size=1, max_size=6))
        elif edit == "delete":
            del stream[at : at + draw(st.integers(min_value=1, max_value=20))]
        elif edit == "duplicate":
            stream[at:at] = stream[at : at + draw(st.integers(min_value=1, max_value=40))]
        elif edit == "big" and at + 4 <= len(stream):  # a count or a length gone huge
            stream[at : at + 4] = draw(st.sampled_from([b"\xff\xff\xff\x7f", b"\x00\x01\x00\x00"]))
    return bytes(stream)


@codec_names
@FAST
@given(data=st.data(), cut_points=cuts)
def test_fuzz_mutated_valid_streams(name, data, cut_points):
    codec = BY_NAME[name]
    _fuzz_check(codec, data.draw(mutated(codec)), cut_points)


@FAST
@given(st.binary(max_size=400))
def test_fuzz_datagrams_and_one_shot_decoders_raise_only_protocol_errors(data):
    from protocols.errors import ProtocolError

    for decode in (
        image.decode_datagram,
        image.decode_rle,
        worldstate.decode_world_state,
        lambda b: worldstate.decode_world_state(b, "2005"),
    ):
        try:
            message = decode(data)
        except ProtocolError as exc:
            assert type(exc) is ProtocolError
        else:
            if decode is image.decode_datagram:
                assert image.encode_image(message) == data
