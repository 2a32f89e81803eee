"""UrbiDecoder behaviour beyond the spec vectors: caps, waiting, offsets, resync, API."""

from __future__ import annotations

import pickle

import pytest

from protocols.errors import ProtocolError
from protocols.urbi import (
    BinaryMessage,
    ImageMessage,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UrbiDecoder,
    encode,
)
from tests.protocols.test_urbi_vectors import decode_chunks


def test_number_message_fields():
    decoder = UrbiDecoder()
    decoder.feed(b"[00001234:pos] 15.103027\n")
    message = decoder.next_message()
    assert message == NumberMessage(time_ms=1234, tag="pos", value=15.103027)
    assert decoder.next_message() is None
    assert decoder.buffered == 0


def test_messages_are_frozen_and_hashable():
    message = StringMessage(1, "s", "x")
    with pytest.raises(AttributeError):
        message.value = "y"
    assert hash(message) == hash(StringMessage(1, "s", "x"))


def test_messages_iterator_drains_what_is_complete():
    decoder = UrbiDecoder()
    decoder.feed(b"[00000001:a] 1.000000\n[00000002:b] 2.000000\n[00000003:c] 3.0")
    assert [m.tag for m in decoder.messages()] == ["a", "b"]
    assert decoder.buffered == len(b"[00000003:c] 3.0")
    decoder.feed(b"00000\n")
    assert list(decoder.messages()) == [NumberMessage(3, "c", 3.0)]


def test_messages_iterator_raises_then_continues():
    decoder = UrbiDecoder()
    decoder.feed(b"[00000001:a] 1.000000\ngarbage\n[00000002:b] 2.000000\n")
    seen = []
    with pytest.raises(ProtocolError) as info:
        seen.extend(decoder.messages())
    assert info.value.offset == len(b"[00000001:a] 1.000000\n")
    seen.extend(decoder.messages())
    assert [m.tag for m in seen] == ["a", "b"]


def test_bin_header_over_cap_is_refused_before_any_data():
    decoder = UrbiDecoder()
    decoder.feed(b"[00000001:img] BIN 999999999999 jpeg 208 160\n")
    with pytest.raises(ProtocolError) as info:
        decoder.next_message()
    assert info.value.offset == len(b"[00000001:img] ")
    assert "999999999999" in str(info.value) and "max_binary" in info.value.reason
    # The announced data never accumulates: 4 MB of it keep the decoder tiny.
    junk = bytes(range(256)).replace(b"[", b"") * 256
    for _ in range(64):
        decoder.feed(junk)
        assert decoder.next_message() is None
        assert decoder.buffered < 100
    decoder.feed(b"[00000002:t] 1.000000\n")
    assert decoder.next_message() == NumberMessage(2, "t", 1.0)


def test_huge_size_field_is_refused_without_int_parsing():
    decoder = UrbiDecoder()
    decoder.feed(b"[00000001:img] BIN " + b"9" * 5000 + b" jpeg 1 1\n")
    with pytest.raises(ProtocolError, match="exceeds max_binary"):
        decoder.next_message()


def test_bin_exactly_at_cap_is_accepted():
    decoder = UrbiDecoder(max_binary=8)
    decoder.feed(encode(BinaryMessage(1, "b", ("x",), b"12345678")))
    assert decoder.next_message() == BinaryMessage(1, "b", ("x",), b"12345678")


def test_truncated_bin_waits_and_holds_at_most_its_size():
    data = bytes(range(256)) * 40
    wire = encode(ImageMessage(7, "img", "jpeg", 208, 160, data))
    header_len = wire.index(b"\n") + 1
    decoder = UrbiDecoder()
    fed = 0
    for end in range(header_len, len(wire), 997):
        decoder.feed(wire[fed:end])
        fed = end
        assert decoder.next_message() is None
        assert decoder.buffered == end - header_len <= len(data)
    decoder.feed(wire[fed:])
    assert decoder.next_message() == ImageMessage(7, "img", "jpeg", 208, 160, data)
    assert decoder.buffered == 0


def test_long_line_is_refused_once_max_line_bytes_arrived():
    decoder = UrbiDecoder(max_line=200)
    decoder.feed(b"[00000001:s] " + b"x" * 187)  # 200 bytes, no newline yet: may still fit
    assert decoder.next_message() is None
    assert decoder.buffered == 200
    decoder.feed(b"x")
    with pytest.raises(ProtocolError, match="max_line=200") as info:
        decoder.next_message()
    assert info.value.offset == 0
    decoder.feed(b"x" * 10_000 + b"\n[00000002:t] 2.000000\n")
    assert decoder.next_message() == NumberMessage(2, "t", 2.0)


def test_line_of_exactly_max_line_bytes_is_accepted():
    line = b"[00000001:s] " + b'"' + b"x" * 185 + b'"'
    assert len(line) == 200
    events, _ = decode_chunks([line + b"\n"], max_line=200)
    assert events == [StringMessage(1, "s", "x" * 185)]


def test_error_offsets_are_absolute_across_feeds():
    decoder = UrbiDecoder()
    good = b"[00000001:a] 1.000000\n" * 1000
    decoder.feed(good)
    assert len(list(decoder.messages())) == 1000
    decoder.feed(b'[00000002:s] "unterminated\n')
    with pytest.raises(ProtocolError) as info:
        decoder.next_message()
    assert info.value.offset == len(good) + len(b"[00000002:s] ")


def test_resync_inside_binary_garbage_keeps_buffer_small():
    decoder = UrbiDecoder()
    decoder.feed(b"\x00")
    with pytest.raises(ProtocolError):
        decoder.next_message()
    for _ in range(100):
        decoder.feed(b"\xff" * 1000 + b"[0000")  # never a whole resync point
        assert decoder.next_message() is None
        assert decoder.buffered <= 87


def test_resync_point_split_across_feeds():
    decoder = UrbiDecoder()
    decoder.feed(b"junk[0000")
    with pytest.raises(ProtocolError):
        decoder.next_message()
    assert decoder.next_message() is None
    decoder.feed(b"0042:t")
    assert decoder.next_message() is None
    decoder.feed(b"ag] 1.500000\n")
    assert decoder.next_message() == NumberMessage(42, "tag", 1.5)


def test_resync_ignores_short_timestamps_inside_garbage():
    # `[1] ` is not how a kernel prints a prefix, so it is not a resync point.
    events, _ = decode_chunks([b"#x [1] 3\n[00000005:t] 5.000000\n"])
    assert [e if isinstance(e, tuple) else e.time_ms for e in events][1:] == [5]


def test_short_timestamp_is_accepted_at_a_message_start():
    events, _ = decode_chunks([b"[7:t] 1.000000\n"])
    assert events == [NumberMessage(7, "t", 1.0)]


def test_tags_with_dots_and_64_characters():
    tag = "a.b_" + "c" * 60
    events, _ = decode_chunks([f"[00000001:{tag}] 1.000000\n".encode()])
    assert events == [NumberMessage(1, tag, 1.0)]
    events, _ = decode_chunks([f"[00000001:{tag}x] 1.000000\n".encode()])
    assert events[0][0] == "error"


def test_sound_wav_8_bit_is_unsigned():
    import struct

    header = b"RIFF" + struct.pack("<I", 38) + b"WAVE" + b"fmt "
    header += struct.pack("<IHHIIHH", 16, 1, 2, 8000, 16000, 2, 8) + b"data" + struct.pack("<I", 2)
    wire = b"[00000001:w] BIN %d wav\n" % (len(header) + 2) + header + b"\x80\x7f"
    events, _ = decode_chunks([wire])
    assert events == [SoundMessage(1, "w", "wav", 2, 8000, 8, 2, header + b"\x80\x7f")]


def test_non_pcm_wav_and_odd_params_are_generic_binaries():
    wire = b"[00000001:b] BIN 4 jpeg 208\nabcd[00000002:b] BIN 4 raw 2 x 16 1\nabcd"
    wire += "[00000003:b] BIN 1 jpeg ²08 160\nz".encode("latin-1")
    events, _ = decode_chunks([wire])
    assert events == [
        BinaryMessage(1, "b", ("jpeg", "208"), b"abcd"),
        BinaryMessage(2, "b", ("raw", "2", "x", "16", "1"), b"abcd"),
        BinaryMessage(3, "b", ("jpeg", "²08", "160"), b"z"),
    ]


def test_latin1_text_is_lossless():
    events, _ = decode_chunks([b"[00000001:e] *** caf\xe9 \x00\xff\n"])
    assert events == [SystemMessage(1, "e", "caf\xe9 \x00\xff")]
    assert encode(events[0]) == b"[00000001:e] *** caf\xe9 \x00\xff\n"


def test_constructor_validates_caps():
    with pytest.raises(ValueError):
        UrbiDecoder(max_line=10)
    with pytest.raises(ValueError):
        UrbiDecoder(max_binary=-1)


def test_protocol_error_carries_offset_and_reason():
    error = ProtocolError("bad thing", 12)
    assert (error.reason, error.offset, str(error)) == ("bad thing", 12, "bad thing at byte 12")
    assert str(ProtocolError("no place")) == "no place"
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.reason, copy.offset) == ("bad thing", 12)


def test_feeding_empty_bytes_changes_nothing():
    decoder = UrbiDecoder()
    decoder.feed(b"")
    assert decoder.next_message() is None
    assert decoder.buffered == 0
