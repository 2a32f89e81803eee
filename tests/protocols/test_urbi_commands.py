"""The client command builder (protocols.urbi.commands) beyond the spec vectors."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.urbi import NumberMessage, SystemMessage, UrbiDecoder, commands, encode, parse_pong
from protocols.urbi.commands import CommandError

identifiers = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,20}", fullmatch=True).filter(
    lambda name: name not in commands.KEYWORDS
)


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_numbers_are_exact_and_never_use_an_exponent(value):
    text = commands.format_number(value)
    assert re.fullmatch(r"-?\d+(\.\d+)?", text), text
    assert float(text) == value


def test_number_forms():
    assert commands.format_number(15) == "15"
    assert commands.format_number(15.0) == "15"
    assert commands.format_number(-0.0) == "0"
    assert commands.format_number(1e16) == "10000000000000000"
    assert commands.format_number(-2.5e-5) == "-0.000025"
    for bad in (float("inf"), float("-inf"), float("nan"), True, "1", None):
        with pytest.raises(CommandError):
            commands.format_number(bad)


@settings(max_examples=100, deadline=None)
@given(identifiers, identifiers, st.floats(-1e6, 1e6))
def test_assign_shape(device, tag, value):
    wire = commands.assign(device, value, tag=tag)
    assert wire == f"{tag}: {device}.val = {commands.format_number(value)};\n".encode()


def test_keywords_are_refused_as_names():
    for word in ("loop", "every", "ping", "stop", "motoron", "on", "BIN"):
        with pytest.raises(CommandError, match="keyword"):
            commands.read(word, "t")
        with pytest.raises(CommandError, match="keyword"):
            commands.ping(word)


def test_tag_length_limit():
    assert commands.ping("t" * 64) == b"t" * 64 + b": ping;\n"
    with pytest.raises(CommandError, match="64"):
        commands.ping("t" * 65)


def _tagged_builders(tag):
    """Builders that need a tag, then builders where the tag is optional (None = untagged)."""
    required = [
        lambda: commands.read("headPan", tag),
        lambda: commands.loop(tag, "x: headPan.val"),
        lambda: commands.every(tag, 100, "x: headPan.val"),
        lambda: commands.stop(tag),
        lambda: commands.ping(tag),
    ]
    optional = [
        lambda: commands.statement("headPan.val", tag=tag),
        lambda: commands.assign("headPan", 1, tag=tag),
        lambda: commands.motor(True, tag=tag),
        lambda: commands.call("robot.walk", 1, tag=tag),
        lambda: commands.upload("speaker", b"\x00", tag=tag),
    ]
    return required, optional


@pytest.mark.parametrize("bad", ["", " ", "a b", "a.b", "é", "1a", 3])
def test_bad_tags_are_refused_everywhere(bad):
    required, optional = _tagged_builders(bad)
    for build in required + optional:
        with pytest.raises(CommandError):
            build()


def test_none_tag_means_untagged_where_a_tag_is_optional():
    required, optional = _tagged_builders(None)
    for build in required:
        with pytest.raises(CommandError):
            build()
    for build in optional:
        assert not re.match(rb"\w+: ", build())


def test_motor_never_says_motoron():
    assert commands.motor(True) == b"motor on;\n"
    assert commands.motor(False) == b"motor off;\n"
    assert b"motoron" not in commands.motor(True)
    with pytest.raises(CommandError):
        commands.motor(1)


def test_loops_run_in_the_background():
    assert commands.loop("l", "l: headPan.val").endswith(b"},\n")
    assert commands.every("e", 32.5, "e: headPan.val") == b"e: every (32.5) {e: headPan.val},\n"
    for bad_period in (0, -1, float("inf"), "32"):
        with pytest.raises(CommandError):
            commands.every("e", bad_period, "e: headPan.val")
    with pytest.raises(CommandError):
        commands.loop("l", "  ")


def test_assign_modifiers_are_checked():
    assert commands.assign("headPan", 0, time_ms=0) == b"headPan.val = 0 time:0;\n"
    for kwargs in ({"time_ms": -1}, {"speed": 0}, {"speed": -3}, {"time_ms": float("nan")}):
        with pytest.raises(CommandError):
            commands.assign("headPan", 0, **kwargs)


def test_strings_are_escaped_and_ascii_only():
    assert commands.format_string('a\\b"c\nd') == '"a\\\\b\\"c\\nd"'
    for bad in ("caf\xe9", "tab\there", "\x00"):
        with pytest.raises(CommandError):
            commands.format_string(bad)


def test_call_arguments():
    assert commands.call("robot.stopwalk") == b"robot.stopwalk();\n"
    assert commands.call("f", 1, -2.5, "s", terminator=",") == b'f(1,-2.5,"s"),\n'
    for bad in ("robot..walk", ".walk", "robot.loop", ""):
        with pytest.raises(CommandError):
            commands.call(bad)
    with pytest.raises(CommandError):
        commands.call("f", None)


def test_upload_appends_exactly_the_data():
    audio = bytes(range(256)) * 60  # 15360 bytes, liburbi's chunk size
    wire = commands.upload("speaker", audio, channels=2)
    header = b"speaker.val = BIN 15360 raw 2 16000 16 1;"
    assert wire == header + audio
    assert commands.upload("speaker", bytearray(b"\x01")) == (
        b"speaker.val = BIN 1 raw 1 16000 16 1;\x01"
    )
    for kwargs in ({"channels": 0}, {"rate": 1.5}, {"bits": True}, {"fmt": "mp3"}):
        with pytest.raises(CommandError):
            commands.upload("speaker", b"\x00\x00", **kwargs)


def test_command_error_is_a_value_error():
    assert issubclass(CommandError, ValueError)


def test_parse_pong():
    assert parse_pong(SystemMessage(1, "uping", "pong time=1234567.000000")) == 1234567.0
    assert parse_pong(SystemMessage(1, "uping", "pong time=1.23457e+06")) == 1234570.0
    assert parse_pong(SystemMessage(1, "uping", "pong time=soon")) is None
    assert parse_pong(SystemMessage(1, "uping", "Battery at 87.000000 %")) is None
    assert parse_pong(NumberMessage(1, "uping", 3.0)) is None


def test_ping_round_trip_through_the_codec():
    # What a driver does: send ping(tag), decode the server's bytes, read the time.
    assert commands.ping("uping") == b"uping: ping;\n"
    decoder = UrbiDecoder()
    decoder.feed(encode(SystemMessage(4321, "uping", "pong time=4321.000000")))
    reply = decoder.next_message()
    assert reply.tag == "uping" and parse_pong(reply) == 4321.0


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet=st.characters(max_codepoint=0x7F), min_size=1, max_size=40))
def test_statement_text_is_one_line_of_ascii_tabs_allowed(text):
    control = any(ord(c) < 0x20 and c != "\t" for c in text)
    ends = text.strip().endswith(commands.TERMINATORS)
    if control or not text.strip() or ends:
        with pytest.raises(CommandError):
            commands.statement(text)
    else:
        assert commands.statement(text) == f"{text.strip()};\n".encode()
