"""WorldState (both layouts) and PID packets: vectors written from the reference's layouts."""

from __future__ import annotations

import pytest

from protocols.errors import BadArgument, ProtocolError
from protocols.tekkotsu import body
from protocols.tekkotsu.loadsave import EncodeError
from protocols.tekkotsu.worldstate import (
    PidDecoder,
    PidGains,
    WorldState,
    WorldState2005,
    WorldStateDecoder,
    decode_world_state,
    encode_pids,
    encode_world_state,
    layout_for_version,
)
from tests.protocols.tekkotsu.support import decode_chunks, every_split_agrees

Z = "00000000"  # one float 0.0 or a uint32 0
# Tekkotsu >= 4.0 on the ERS-7: 374 bytes.
ERS7_V4 = bytes.fromhex(
    "4552532d3700"  # 0..5     "ERS-7" NUL, no length word
    "e8030000"  # 6..9     time 1000 ms
    "07000000"  # 10..13   frame 7
    "2f000000"  # 14..17   NumOutputs 47
    "0000003f"
    + Z
    * 46  # 18..205  outputs: legLF1 0.5 rad, the rest 0
    + "0b000000"  # 206..209 NumSensors 11
    "00001643"
    + Z * 10  # 210..253 sensors: near IR 150.0 mm
    + "0a000000"  # 254..257 NumButtons 10
    + Z * 5
    + "0000803f"
    + Z * 4  # 258..297 buttons: HeadBut (5) 1.0 at 278
    + "12000000"  # 298..301 NumPIDJoints 18
    "000080be" + Z * 17  # 302..373 duties: legLF1 -0.25
)
ERS7_V4_PACKET = WorldState(
    "ERS-7",
    1000,
    7,
    (0.5,) + (0.0,) * 46,
    (150.0,) + (0.0,) * 10,
    (0.0,) * 5 + (1.0,) + (0.0,) * 4,
    (-0.25,) + (0.0,) * 17,
)
# The 2005 layout, with Pyro's ERS-7 counts (8 sensors, 6 buttons): 216 bytes.
PYRO_2005 = bytes.fromhex(
    "d2040000"  # 0..3     int32 time 1234
    "12000000"  # 4..7     NumPIDJoints 18
    + Z * 17
    + "0000803f"  # 8..79    positions: mouth (17) 1.0
    + "08000000"  # 80..83   NumSensors 8
    + "0000c842"
    + Z * 7  # 84..115  sensors: 100.0
    + "06000000"  # 116..119 NumButtons 6
    + Z * 6  # 120..143  buttons
    + Z * 18  # 144..215  duties, one per PID joint, no count
)
PYRO_2005_PACKET = WorldState2005(
    1234, (0.0,) * 17 + (1.0,), (100.0,) + (0.0,) * 7, (0.0,) * 6, (0.0,) * 18
)
# PID stream: time, count 18, then P, I, D per joint: 224 bytes.
PIDS = bytes.fromhex("0500000012000000" + "0000803f0000003f0000803e" * 1 + Z * 51)
PIDS_PACKET = PidGains(5, ((1.0, 0.5, 0.25),) + ((0.0, 0.0, 0.0),) * 17)


def test_the_ers7_packet_is_374_bytes_and_decodes_field_by_field():
    assert len(ERS7_V4) == 374 == (47 + 11 + 10 + 18) * 4 + 6 * 4 - 4 + 6 + 4
    packet = decode_world_state(ERS7_V4)
    assert packet == ERS7_V4_PACKET
    assert packet.outputs[body.output_index("legLF1")] == 0.5
    assert packet.sensors[body.sensor_index("distanceNear")] == 150.0
    assert packet.buttons[body.button_index("headSensor")] == 1.0
    assert encode_world_state(packet) == ERS7_V4


def test_the_2005_layout_is_chosen_by_version_and_has_no_name_nor_frame():
    assert len(PYRO_2005) == 216
    assert decode_world_state(PYRO_2005, "2005") == PYRO_2005_PACKET
    assert decode_world_state(PYRO_2005, "2.4") == PYRO_2005_PACKET
    assert encode_world_state(PYRO_2005_PACKET) == PYRO_2005
    with pytest.raises(ProtocolError):  # the same bytes do not read as the 4.0 layout
        decode_world_state(PYRO_2005, "4.0")


def test_versions():
    assert [layout_for_version(v) for v in ("4.0", "4", "5.1.2", "2005", "2.4.1")] == [
        "4.0", "4.0", "4.0", "2005", "2005",
    ]  # fmt: skip
    for unknown in ("3.0", "1.0", "new", ""):
        with pytest.raises(BadArgument):
            layout_for_version(unknown)


def test_the_pid_stream_interleaves_p_i_d_per_joint():
    assert len(PIDS) == 224
    assert decode_chunks(PidDecoder, [PIDS])[0] == [PIDS_PACKET]
    assert encode_pids(PIDS_PACKET) == PIDS


@pytest.mark.parametrize(
    ("version", "wire", "packet"),
    [("4.0", ERS7_V4, ERS7_V4_PACKET), ("2005", PYRO_2005, PYRO_2005_PACKET)],
)
def test_every_split_of_a_stream_gives_the_same_packets(version, wire, packet):
    stream = wire * 2 + wire[:100]  # two whole packets and the start of a third
    every_split_agrees(lambda: WorldStateDecoder(version), stream, [packet, packet])
    assert decode_chunks(lambda: WorldStateDecoder(version), [stream])[1] == 100


def test_a_bad_packet_costs_one_error_and_the_next_good_one_comes_out():
    bad = b"ERS\x017\x00" + ERS7_V4[6:]  # a control byte in the name
    # The decoder resumes at the next "ERS-7" NUL, learnt from the first packet or given.
    events, buffered = decode_chunks(WorldStateDecoder, [ERS7_V4 + bad + ERS7_V4])
    assert events[0] == ERS7_V4_PACKET and events[1][:2] == ("error", 374)
    assert events[2:] == [ERS7_V4_PACKET] and buffered == 0
    events, _ = decode_chunks(lambda: WorldStateDecoder(model="ERS-7"), [bad + ERS7_V4])
    assert events[0][:2] == ("error", 0) and events[1:] == [ERS7_V4_PACKET]
    # Without a model to look for, a name's tail is a name: "7" NUL parses as a packet.
    events, _ = decode_chunks(WorldStateDecoder, [bad + ERS7_V4])
    assert events[1].model == "7"


def test_counts_past_the_cap_are_refused_before_their_bytes_arrive():
    huge = ERS7_V4[:14] + bytes.fromhex("ffffff0f")  # NumOutputs 268435455
    decoder = WorldStateDecoder(max_message=1024)
    decoder.feed(huge)
    with pytest.raises(ProtocolError, match="max_message"):
        decoder.next_message()


def test_one_shot_decoding_wants_exactly_one_packet():
    with pytest.raises(ProtocolError, match="truncated"):
        decode_world_state(ERS7_V4[:-1])
    with pytest.raises(ProtocolError, match="after"):
        decode_world_state(ERS7_V4 + b"\0")


def test_packets_refuse_fields_the_wire_cannot_carry():
    fields = ("ERS-7", 0, 0, (), (), (), ())
    for i, bad in [(0, "ERS 7\u00e9"), (0, ""), (0, " x"), (0, "x" * 64), (1, -1), (3, (1e39,))]:
        with pytest.raises(BadArgument):
            WorldState(*fields[:i], bad, *fields[i + 1 :])
    with pytest.raises(EncodeError, match="one duty per PID joint"):
        WorldState2005(0, (0.0,), (), (), ())
    assert WorldState("ERS-7", 0, 0, (0.1,), (), (), ()).outputs == (0.10000000149011612,)
