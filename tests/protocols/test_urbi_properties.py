"""Properties of the URBI codec: encode/decode round trips, split independence, fuzzing."""

from __future__ import annotations

import struct

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from protocols.urbi import (
    BinaryMessage,
    EncodeError,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UnknownMessage,
    UrbiDecoder,
    encode,
)
from protocols.urbi import decoder as decoder_module
from protocols.urbi.encoder import format_number
from protocols.urbi.messages import IMAGE_FORMATS, SOUND_FORMATS
from tests.protocols.test_urbi_vectors import ALL_WIRE, comparable, decode_chunks, drain, split

MAX_LINE = 256
MAX_BINARY = 512
FAST = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# -- strategies ---------------------------------------------------------------------------------

times = st.integers(min_value=0, max_value=10**12)
tags = st.one_of(
    st.none(),
    st.sampled_from(["notag", "start", "ident", "pos", "uimg"]),
    st.from_regex(r"[A-Za-z0-9_.]{1,64}", fullmatch=True),
)
# Numbers as the wire carries them: rounded to %f precision.
numbers = st.floats(allow_nan=False).map(lambda x: float(f"{x:f}"))
latin1 = st.text(alphabet=st.characters(max_codepoint=255), max_size=40)
one_line = latin1.filter(lambda t: "\n" not in t)
words = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-.", min_size=1, max_size=8)
data = st.binary(max_size=300)
uints = st.integers(min_value=0, max_value=10**9 - 1)
list_items = st.recursive(
    st.one_of(numbers, latin1),
    lambda inner: st.lists(inner, max_size=4).map(tuple),
    max_leaves=12,
)


def _unknown_ok(text: str) -> bool:
    try:
        encode(UnknownMessage(0, None, text))
    except EncodeError:
        return False
    return True


messages = st.one_of(
    st.builds(NumberMessage, times, tags, numbers),
    st.builds(StringMessage, times, tags, latin1),
    st.builds(ListMessage, times, tags, st.lists(list_items, max_size=5).map(tuple)),
    st.builds(SystemMessage, times, tags, one_line),
    st.builds(ErrorMessage, times, tags, one_line),
    st.builds(UnknownMessage, times, tags, one_line.filter(_unknown_ok)),
    st.builds(ImageMessage, times, tags, st.sampled_from(IMAGE_FORMATS), uints, uints, data),
    st.builds(
        SoundMessage, times, tags, st.sampled_from(SOUND_FORMATS), uints, uints, uints, uints, data
    ),
    st.builds(
        BinaryMessage,
        times,
        tags,
        st.lists(words, max_size=4)
        .map(tuple)
        .filter(lambda p: not p or p[0] not in IMAGE_FORMATS + SOUND_FORMATS),
        data,
    ),
)
streams = st.lists(messages, max_size=12)
cuts = st.lists(st.integers(min_value=0), max_size=30)


def _wire(items, legacy=False) -> bytes:
    return b"".join(encode(m, legacy_bin_spacing=legacy) for m in items)


# -- round trips --------------------------------------------------------------------------------


@FAST
@given(messages, st.booleans())
def test_encode_then_decode_gives_the_message_back(message, legacy):
    events, buffered = decode_chunks([encode(message, legacy_bin_spacing=legacy)])
    assert comparable(events) == comparable([message])
    assert buffered == 0


@FAST
@given(streams, cuts, st.booleans())
def test_stream_round_trip_under_any_split(items, cut_points, legacy):
    wire = _wire(items, legacy)
    events, buffered = decode_chunks(split(wire, cut_points))
    assert comparable(events) == comparable(items)
    assert buffered == 0


@settings(max_examples=25, deadline=None)
@given(st.lists(messages, min_size=1, max_size=6))
def test_stream_round_trip_byte_by_byte(items):
    wire = _wire(items)
    events, _ = decode_chunks([wire[i : i + 1] for i in range(len(wire))])
    assert comparable(events) == comparable(items)


@FAST
@given(streams, st.lists(st.binary(max_size=40).filter(lambda g: b"[" not in g), max_size=4))
def test_garbage_between_messages_loses_no_message(items, garbage):
    # Garbage without `[` cannot fake a prefix: every message after it must come out, and each
    # garbage run (other than blank lines) costs exactly one error.
    wire, expected_errors = b"", 0
    for i, message in enumerate(items):
        if i < len(garbage):
            wire += garbage[i]
            expected_errors += bool(garbage[i].strip(b"\n"))
        wire += encode(message)
    events, buffered = decode_chunks([wire])
    assert comparable([e for e in events if not isinstance(e, tuple)]) == comparable(items)
    assert sum(isinstance(e, tuple) for e in events) == expected_errors
    assert buffered == 0


# -- fuzzing ------------------------------------------------------------------------------------


def _fuzz_check(stream: bytes, cut_points) -> None:
    """Only ProtocolError escapes, decoding ends, `buffered` respects the caps, splits agree."""
    options = {"max_line": MAX_LINE, "max_binary": MAX_BINARY}
    decoder = UrbiDecoder(**options)
    events: list = []
    for chunk in split(stream, cut_points):
        decoder.feed(chunk)
        drain(decoder, events)  # raises on anything but ProtocolError; bounded loop
        assert decoder.buffered <= max(MAX_LINE, MAX_BINARY)
    whole, whole_buffered = decode_chunks([stream], **options)
    assert [e if isinstance(e, tuple) else repr(e) for e in events] == [
        e if isinstance(e, tuple) else repr(e) for e in whole
    ]
    assert decoder.buffered == whole_buffered


@FAST
@given(st.binary(max_size=2000), cuts)
def test_fuzz_random_bytes(stream, cut_points):
    _fuzz_check(stream, cut_points)


# Bytes that steer a fuzzer into the decoder's interesting states.
_TOKENS = [b"[", b"]", b"\n", b" ", b":", b'"', b"\\", b",", b"BIN ", b"***", b"!!!", b"0" * 8]
_tokens = st.lists(
    st.one_of(st.sampled_from(_TOKENS), st.binary(max_size=6), st.sampled_from([b"12", b"x"])),
    max_size=200,
)


@FAST
@given(_tokens, cuts)
def test_fuzz_token_soup(tokens, cut_points):
    _fuzz_check(b"".join(tokens), cut_points)


@st.composite
def mutated_streams(draw):
    """A valid stream (spec vectors or generated messages) with a few random edits."""
    stream = bytearray(ALL_WIRE if draw(st.booleans()) else _wire(draw(streams)))
    for _ in range(draw(st.integers(min_value=1, max_value=6))):
        at = draw(st.integers(min_value=0, max_value=len(stream)))
        edit = draw(st.sampled_from(["flip", "insert", "delete", "duplicate", "size"]))
        if edit == "flip" and at < len(stream):
            stream[at] ^= 1 << draw(st.integers(min_value=0, max_value=7))
        elif edit == "insert":
            stream[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif edit == "delete":
            del stream[at : at + draw(st.integers(min_value=1, max_value=40))]
        elif edit == "duplicate":
            stream[at:at] = stream[at : at + draw(st.integers(min_value=1, max_value=60))]
        elif edit == "size":  # make a BIN announce a different (possibly absurd) size
            header = stream.find(b"BIN ", at)
            if header >= 0:
                size = draw(st.sampled_from([b"0", b"1", b"999", b"99999999999999999999"]))
                end = header + 4
                while end < len(stream) and 0x30 <= stream[end] <= 0x39:
                    end += 1
                stream[header + 4 : end] = size
    return bytes(stream)


@FAST
@given(mutated_streams(), cuts)
def test_fuzz_mutated_valid_streams(stream, cut_points):
    _fuzz_check(stream, cut_points)


@FAST
@given(streams, st.integers(min_value=0))
def test_truncated_stream_waits_with_bounded_buffer(items, cut):
    wire = _wire(items)
    assume(wire)
    cut %= len(wire)
    events, buffered = decode_chunks([wire[:cut]])
    assert all(not isinstance(e, tuple) for e in events)  # a prefix of a valid stream is valid
    assert comparable(events) == comparable(items[: len(events)])
    rest = cut - len(_wire(items[: len(events)]))  # bytes of the incomplete next message
    pending = items[len(events)]
    header_len = encode(pending).find(b"\n") + 1
    if hasattr(pending, "data") and rest >= header_len:
        assert buffered == rest - header_len < len(pending.data)  # only its data is held
    else:
        assert buffered == rest


def test_round_trip_of_a_wav_sound_with_header():
    header = b"RIFF" + struct.pack("<I", 40) + b"WAVE" + b"fmt "
    header += struct.pack("<IHHIIHH", 16, 1, 1, 16000, 32000, 2, 16)
    header += b"data" + struct.pack("<I", 4)
    sound = SoundMessage(3, "w", "wav", 1, 16000, 16, 1, header + b"\x00\x01\x02\x03")
    events, _ = decode_chunks([encode(sound)])
    assert events == [sound]


# -- fast paths agree with the general code -----------------------------------------------------

# Number spellings the wire may carry (C %f, %g, nan/inf in any case) and the list separators
# the general list parser accepts, so the flat-list fast path is exercised on every shape.
_number_words = st.one_of(
    numbers.map(lambda x: b"%f" % x),
    st.floats().map(lambda x: repr(x).encode()),
    st.sampled_from([b"nan", b"-NaN", b"+inf", b"Infinity", b"-.5", b"7.", b"1e-3", b"+2E+8"]),
)
_list_junk = st.sampled_from([b"[", b"]", b'"a,b"', b"x", b"1_0", b"\t", b"", b"[1]", b"1 2"])


@st.composite
def _near_flat_lists(draw) -> bytes:
    """Flat number lists with, now and then, a separator, element or bracket gone wrong."""
    words = draw(st.lists(st.one_of(_number_words, _number_words, _list_junk), max_size=12))
    seps = st.sampled_from([b",", b", ", b" , ", b",", b"", b" ", b",,", b"_", b",\t"])
    body = b"".join(w + draw(seps) for w in words[:-1]) + (words[-1] if words else b"")
    opening = draw(st.sampled_from([b"[", b"[", b"[ ", b"[\t"]))
    return opening + body + draw(st.sampled_from([b"]", b" ]", b"] ", b"", b"]]", b"],", b"] x"]))


def _same(a, b) -> bool:
    return repr(a) == repr(b)  # nan == nan, -0.0 != 0.0


@FAST
@given(st.lists(_number_words, max_size=40), st.sampled_from([b",", b", ", b" , ", b" ,"]),
       st.sampled_from([(b"[", b"]"), (b"[ ", b" ]"), (b"[", b"]  ")]))
def test_flat_number_list_fast_path_equals_the_token_parser(words, sep, brackets):
    payload = brackets[0] + sep.join(words) + brackets[1]
    assert decoder_module._NUMBER_LIST_RE.fullmatch(payload) is not None  # the fast path ran
    assert _same(decoder_module._parse_list(payload),
                 decoder_module._parse_list_tokens(payload))


@settings(max_examples=400, deadline=None)
@given(_near_flat_lists())
def test_list_parser_with_fast_path_equals_the_token_parser(payload):
    try:
        expected = decoder_module._parse_list_tokens(payload)
    except decoder_module.PayloadError as err:
        expected = ("error", err.reason, err.index)
    try:
        got = decoder_module._parse_list(payload)
    except decoder_module.PayloadError as err:
        got = ("error", err.reason, err.index)
    assert _same(got, expected)


@FAST
@given(st.lists(st.floats(), min_size=1, max_size=40).map(tuple), times, tags)
def test_float_list_fast_encoding_equals_item_by_item(items, time_ms, tag):
    expected = b"[" + b",".join(format_number(x) for x in items) + b"]"
    wire = encode(ListMessage(time_ms, tag, items))
    assert wire[wire.index(b"] ") + 2 :] == expected + b"\n"


@FAST
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False).map(lambda x: b"%f" % x),
                min_size=1, max_size=40))
def test_a_kernels_plain_number_list_takes_the_plain_path_with_the_same_numbers(words):
    payload = b"[" + b",".join(words) + b"]"
    assert decoder_module._PLAIN_LIST_RE.fullmatch(payload) is not None  # the plain path ran
    assert _same(decoder_module._parse_list(payload), decoder_module._parse_list_tokens(payload))


_bin_words = st.one_of(
    st.sampled_from(["jpeg", "YCbCr", "rgb", "raw", "wav", "x", "0", "16000", "1x", "é"]),
    uints.map(str),
    st.integers(min_value=10**9, max_value=10**10).map(str),  # too wide for a dimension
)
_spaces = st.sampled_from([b" ", b" ", b"  ", b"   "])


@settings(max_examples=300, deadline=None)
@given(st.lists(_bin_words, max_size=6), st.lists(_spaces, min_size=8, max_size=8),
       st.lists(st.integers(min_value=0, max_value=40), min_size=1, max_size=3),
       st.sampled_from([b"", b" ", b"  "]), tags)
def test_a_bin_header_types_its_data_by_its_words_however_spaced(words, spaces, sizes, tail, tag):
    """The decoder's typed headers (cached by the words after the size) give what
    binary_message gives for the header's words, for any spacing and for several messages
    of one header with different sizes."""
    header_words = b"".join(spaces[i % 8] + w.encode("latin-1") for i, w in enumerate(words))
    prefix = b"[00000007:%s] " % tag.encode() if tag else b"[00000007] "
    stream, expected = b"", []
    for k, size in enumerate(sizes):
        body = bytes((k + i) % 256 for i in range(size))
        stream += prefix + b"BIN" + spaces[k] + b"%d" % size + header_words + tail + b"\n" + body
        expected.append(decoder_module.binary_message(7, tag, tuple(words), body))
    dec, events = UrbiDecoder(), []
    dec.feed(stream)
    drain(dec, events)
    assert comparable(events) == comparable(expected)
