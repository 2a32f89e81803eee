"""encode(): the exact bytes of URBI for Aibo 1.0 rev 153, and what it refuses."""

from __future__ import annotations

import pytest

from protocols.urbi import (
    BinaryMessage,
    EncodeError,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UnknownMessage,
    encode,
)


@pytest.mark.parametrize(
    ("message", "wire"),
    [
        (NumberMessage(1234, "pos", 15.1030265089), b"[00001234:pos] 15.103027\n"),
        (NumberMessage(5, "notag", -0.0000004), b"[00000005:notag] -0.000000\n"),
        (NumberMessage(5, "notag", 3), b"[00000005:notag] 3.000000\n"),
        (NumberMessage(136901543, "x", 1e20), b"[136901543:x] 100000000000000000000.000000\n"),
        (NumberMessage(0, None, 1.5), b"[00000000] 1.500000\n"),
        (StringMessage(1, "s", 'a\\b"c\nd\re'), b'[00000001:s] "a\\\\b\\"c\\nd\re"\n'),
        (ListMessage(1, "l", (1, "x", (2.5, ()))), b'[00000001:l] [1.000000,"x",[2.500000,[]]]\n'),
        (SystemMessage(1, "start", "*" * 62), b"[00000001:start] " + b"*" * 65 + b"\n"),
        (SystemMessage(1, "e", ""), b"[00000001:e] *** \n"),
        (SystemMessage(1, "e", "*a"), b"[00000001:e] *** *a\n"),
        (ErrorMessage(1, "x", "EXPR failed"), b"[00000001:x] !!! EXPR failed\n"),
        (UnknownMessage(1, "v", "void"), b"[00000001:v] void\n"),
        (
            ImageMessage(9, "img", "jpeg", 208, 160, b"\xff\xd8\n\xff\xd9"),
            b"[00000009:img] BIN 5 jpeg 208 160\n\xff\xd8\n\xff\xd9",
        ),
        (
            SoundMessage(9, "s", "raw", 2, 16000, 16, 1, b"\x00" * 4),
            b"[00000009:s] BIN 4 raw 2 16000 16 1\n\x00\x00\x00\x00",
        ),
        (BinaryMessage(9, "b", (), b"ab"), b"[00000009:b] BIN 2\nab"),
    ],
)
def test_exact_bytes(message, wire):
    assert encode(message) == wire


def test_legacy_bin_spacing_puts_a_space_after_every_word():
    image = ImageMessage(9, "img", "jpeg", 2, 1, b"ab")
    assert encode(image, legacy_bin_spacing=True) == b"[00000009:img] BIN 2 jpeg 2 1 \nab"
    empty = BinaryMessage(9, "b", (), b"")
    assert encode(empty, legacy_bin_spacing=True) == b"[00000009:b] BIN 0 \n"
    # Text messages are not affected.
    number = NumberMessage(1, "t", 1.0)
    assert encode(number, legacy_bin_spacing=True) == encode(number)


@pytest.mark.parametrize(
    "message",
    [
        NumberMessage(-1, "t", 1.0),
        NumberMessage(10**20, "t", 1.0),
        NumberMessage(1.5, "t", 1.0),
        NumberMessage(True, "t", 1.0),
        NumberMessage(1, "", 1.0),
        NumberMessage(1, "a b", 1.0),
        NumberMessage(1, "x" * 65, 1.0),
        NumberMessage(1, "t", "1.0"),
        NumberMessage(1, "t", True),
        StringMessage(1, "s", "snow \u2603"),
        ListMessage(1, "l", (None,)),
        ListMessage(1, "l", ([1.0],)),
        ListMessage(1, "l", [1.0]),
        ListMessage(1, "l", (True,)),
        SystemMessage(1, "e", "two\nlines"),
        ErrorMessage(1, "e", "two\nlines"),
        UnknownMessage(1, "u", "15.5"),
        UnknownMessage(1, "u", '"quoted"'),
        UnknownMessage(1, "u", "[1]"),
        UnknownMessage(1, "u", "*** sys"),
        UnknownMessage(1, "u", "!!! err"),
        UnknownMessage(1, "u", "BIN 3 raw"),
        UnknownMessage(1, "u", " lead"),
        UnknownMessage(1, "u", '"unterminated'),
        ImageMessage(1, "i", "png", 1, 1, b""),
        ImageMessage(1, "i", "jpeg", -1, 1, b""),
        ImageMessage(1, "i", "jpeg", 10**9, 1, b""),
        SoundMessage(1, "s", "mp3", 1, 1, 1, 1, b""),
        BinaryMessage(1, "b", ("two words",), b""),
        BinaryMessage(1, "b", ("",), b""),
        BinaryMessage(1, "b", ("new\nline",), b""),
    ],
    ids=repr,
)
def test_refuses_what_would_not_read_back(message):
    with pytest.raises(EncodeError):
        encode(message)


def test_refuses_non_messages():
    with pytest.raises(EncodeError):
        encode(Message(1, "t"))
    with pytest.raises(EncodeError):
        encode("[00000001:t] 1.0\n")


def test_encode_error_is_a_value_error():
    assert issubclass(EncodeError, ValueError)
