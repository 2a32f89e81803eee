"""Walk/head commands, e-stop lines, ControllerGUI lines, microphone/speaker frames:
vectors written from the reference (sections 2.5-2.7)."""

from __future__ import annotations

import pytest

from protocols.errors import BadArgument
from protocols.tekkotsu.commands import (
    EStopDecoder,
    EStopRequest,
    EStopRequestDecoder,
    EStopState,
    HeadCommand,
    HeadDecoder,
    WalkCommand,
    WalkDecoder,
    encode_command,
    encode_estop,
)
from protocols.tekkotsu.gui import (
    Close,
    Goodbye,
    GuiCommand,
    GuiCommandDecoder,
    GuiDecoder,
    Hello,
    Load,
    MenuItem,
    Pop,
    Push,
    Refresh,
    StackDump,
    encode_gui,
    parse_set,
    select,
    set_value,
)
from protocols.tekkotsu.sound import (
    MicDecoder,
    MicFrame,
    SpeakerDecoder,
    SpeakerFrame,
    encode_sound,
)
from tests.protocols.tekkotsu.support import decode_chunks, every_split_agrees

# uint8 code + float32 LE (Pyro: struct.pack('<bf', ord('f'), 0.5))
WALK = bytes.fromhex("66 0000003f73 000080bf72 cdcccc3d35 00000000")
WALK_COMMANDS = [
    WalkCommand("f", 0.5),
    WalkCommand("s", -1.0),
    WalkCommand("r", 0.1),  # 0x3dcccccd, 0.1 as float32
    WalkCommand("5"),  # option button 5: howl
]
HEAD = bytes.fromhex("74 000080bf70 0000803f72 0000003f")
HEAD_COMMANDS = [HeadCommand("t", -1.0), HeadCommand("p", 1.0), HeadCommand("r", 0.5)]


def test_walk_and_head_commands_are_5_bytes_each_under_any_split():
    every_split_agrees(WalkDecoder, WALK, WALK_COMMANDS)
    every_split_agrees(HeadDecoder, HEAD, HEAD_COMMANDS)
    assert b"".join(encode_command(c) for c in WALK_COMMANDS) == WALK
    assert b"".join(encode_command(c) for c in HEAD_COMMANDS) == HEAD


def test_an_unknown_code_is_skipped_whole():
    events, buffered = decode_chunks(HeadDecoder, [bytes.fromhex("66 0000003f") + HEAD])
    assert events[0][:2] == ("error", 0) and events[1:] == HEAD_COMMANDS and buffered == 0
    with pytest.raises(BadArgument):
        HeadCommand("f", 0.5)  # 'f' is a walk code


def test_estop_lines_both_ways():
    requests = [EStopRequest("refresh"), EStopRequest("stop"), EStopRequest("start")]
    every_split_agrees(EStopRequestDecoder, b"refresh\nstop\nstart\n", requests)
    every_split_agrees(EStopDecoder, b"off\non\n", [EStopState(False), EStopState(True)])
    assert encode_estop(EStopState(True)) == b"on\n" and encode_estop(requests[0]) == b"refresh\n"
    events, _ = decode_chunks(EStopDecoder, [b"maybe\non\n"])
    assert events[0][:2] == ("error", 0) and events[1] == EStopState(True)


def test_gui_commands():
    wire = (
        b"!refresh\n"
        b'!select "World State Serializer"\n'
        b"!set vision.rawcam_interval=50\n"
        b"!msg hello there\n"
        b"!select\n"
    )
    commands = [
        GuiCommand("refresh"),
        select("World State Serializer"),
        set_value("vision.rawcam_interval", "50"),
        GuiCommand("msg", "hello there"),
        select(),
    ]
    every_split_agrees(GuiCommandDecoder, wire, commands)
    assert b"".join(encode_gui(c) for c in commands) == wire
    assert parse_set(commands[2]) == ("vision.rawcam_interval", "50")
    events, _ = decode_chunks(GuiCommandDecoder, [b"refresh\n!bogus\n!next\n"])
    assert [e[:2] for e in events[:2]] == [("error", 0), ("error", 8)]
    assert events[2] == GuiCommand("next")


MENU = (
    b"refresh\n"  # the reply kind
    b"Root Control\n"  # title
    b"2\n"  # two items
    b"0\n1\nWalk Remote Control\n1\nDrive the walk from the PC\n"  # submenus, hilight, name,
    b"3\n0\nRaw Cam Server\n0\n"  # description line count, the lines
)
MENU_MESSAGE = Refresh(
    "Root Control",
    (
        MenuItem("Walk Remote Control", 0, True, ("Drive the walk from the PC",)),
        MenuItem("Raw Cam Server", 3, False, ()),
    ),
)


def test_gui_replies_of_several_lines_under_any_split():
    wire = (
        MENU
        + b"push\npop\n"
        + b"load\nWalkGUI\nWalk Remote Control\n10050\n"
        + b"close\nWalk Remote Control\n"
        + b"stack_dump\n2\nRoot Control\nMode Switch\n"
        + b"hello\n3\n"
        + b"goodbye\n"
    )
    messages = [
        MENU_MESSAGE,
        Push(),
        Pop(),
        Load("WalkGUI", "Walk Remote Control", 10050),
        Close("Walk Remote Control"),
        StackDump(("Root Control", "Mode Switch")),
        Hello(3),
        Goodbye(),
    ]
    every_split_agrees(GuiDecoder, wire, messages)
    assert b"".join(encode_gui(m) for m in messages) == wire


def test_a_bad_count_drops_the_lines_read_so_far_and_numbers_are_canonical():
    events, _ = decode_chunks(GuiDecoder, [b"refresh\nT\n02\npush\n"])
    assert events[0][:2] == ("error", 10) and events[1] == Push()
    events, _ = decode_chunks(GuiDecoder, [b"hello\n-1\n"])
    assert events[0][:2] == ("error", 6)


def test_too_long_lines_and_messages_are_refused_and_skipped():
    decoder = GuiDecoder(max_line=32, max_message=64)
    decoder.feed(b"close\n" + b"x" * 40)
    with pytest.raises(Exception, match="max_line") as info:
        decoder.next_message()
    assert info.value.offset == 6  # the long line's start
    decoder.feed(b"yy\npush\n")
    assert decoder.next_message() == Push() and decoder.buffered == 0
    events, _ = decode_chunks(lambda: GuiDecoder(max_line=32, max_message=64),
                              [b"stack_dump\n20\n" + b"name\n" * 20 + b"pop\n"])  # fmt: skip
    assert events[0][:2] == ("error", 0) and "max_message" in events[0][2]


# uint16 size (= payload + 4), uint16 type 0, uint16 rate, uint8 bits, uint8 stereo, payload
MIC = bytes.fromhex("0408 0000 803e 10 01") + bytes(range(256)) * 8  # 2048 bytes at 16 kHz
MIC_FRAME = MicFrame(16000, 16, True, bytes(range(256)) * 8)
# speaker: uint16 size (= samples + 4), uint16 type 0, {uint16 rate, uint8 bits, uint8 pad}
SPEAKER = bytes.fromhex("0800 0000 401f 08 00 80818283")
SPEAKER_FRAME = SpeakerFrame(8000, 8, b"\x80\x81\x82\x83")


def test_a_microphone_frame_is_2056_bytes_for_32_ms():
    assert len(MIC) == 2056
    assert decode_chunks(MicDecoder, [MIC])[0] == [MIC_FRAME]
    assert encode_sound(MIC_FRAME) == MIC


def test_speaker_frames_under_any_split():
    every_split_agrees(SpeakerDecoder, SPEAKER * 2, [SPEAKER_FRAME, SPEAKER_FRAME])
    assert encode_sound(SPEAKER_FRAME) == SPEAKER


def test_a_frame_of_an_unknown_type_is_skipped_whole():
    other = bytes.fromhex("0600 0100 803e 10 01 0000")
    events, _ = decode_chunks(MicDecoder, [other + MIC])
    assert events[0][:2] == ("error", 2) and events[1:] == [MIC_FRAME]
