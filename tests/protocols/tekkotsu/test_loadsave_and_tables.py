"""LoadSave primitives, the port table and the ERS-7 order, against the reference's facts."""

from __future__ import annotations

import math

import pytest

from protocols import ers7
from protocols.errors import BadArgument, UnknownName, WrongType
from protocols.tekkotsu import body, loadsave, ports
from protocols.tekkotsu.loadsave import EncodeError, Malformed, NeedMore, Reader


def test_a_string_is_its_length_its_bytes_and_a_nul():
    # 0..3 uint32 13 (the word Pyro's C code misread as a header), 4..16 the text, 17 NUL
    assert loadsave.lsstring("TekkotsuImage") == bytes.fromhex(
        "0d000000 54656b6b6f74737549 6d616765 00"
    )
    assert loadsave.STRINGPAD == 5 and len(loadsave.lsstring("")) == 5


def test_numbers_are_little_endian_4_bytes():
    assert loadsave.uint32(10031) == bytes.fromhex("2f270000")
    assert loadsave.int32(-2) == bytes.fromhex("feffffff")
    assert loadsave.float32s((1.0, -1.0, 0.5)) == bytes.fromhex("0000803f 000080bf 0000003f")


def test_the_reader_reads_what_the_writers_wrote_and_waits_for_the_rest():
    wire = loadsave.uint32(7) + loadsave.lsstring("FbkImage") + loadsave.float32s((0.25,))
    r = Reader(wire, 0, len(wire), 64)
    assert (r.u32(), r.lsstring(), r.floats(1), r.pos) == (7, "FbkImage", (0.25,), len(wire))
    short = Reader(wire, 0, 10, 64)  # the length word is there, the text is not
    short.u32()
    with pytest.raises(NeedMore) as more:
        short.lsstring()
    assert more.value.need == 4 + 4 + 8 + 1


def test_the_reader_refuses_what_the_cap_or_the_format_forbids():
    with pytest.raises(Malformed, match="max_message"):
        Reader(loadsave.uint32(1000) + b"x", 0, 5, 64).lsstring()  # refused before the bytes come
    with pytest.raises(Malformed, match="NUL"):
        Reader(bytes.fromhex("02000000 6869 21"), 0, 7, 64).lsstring()
    snan = bytes.fromhex("0100807f")  # a signalling NaN: Python would write it back quiet
    with pytest.raises(Malformed, match="signalling"):
        Reader(snan, 0, 4, 64).floats(1)
    assert math.isnan(Reader(bytes.fromhex("0000c07f"), 0, 4, 64).floats(1)[0])  # quiet is fine


def test_encoders_refuse_what_the_wire_cannot_carry():
    for bad, exc in [
        (-1, EncodeError),
        (1 << 32, EncodeError),
        (True, WrongType),
        (1.0, WrongType),
    ]:
        with pytest.raises(exc):
            loadsave.uint32(bad)
    with pytest.raises(EncodeError):
        loadsave.lsstring("\u20ac")
    with pytest.raises(EncodeError):
        loadsave.f32(1e39)
    with pytest.raises(WrongType):
        loadsave.f32_tuple(["x"], "values")
    assert issubclass(EncodeError, BadArgument) and issubclass(EncodeError, ValueError)
    assert loadsave.f32(0.1) == 0.10000000149011612


def test_the_port_table_has_the_reference_defaults():
    assert (ports.RAWCAM, ports.SEGCAM, ports.CONTROLLER_GUI, ports.WORLD_STATE) == (
        10011, 10012, 10020, 10031,
    )  # fmt: skip
    assert (ports.WALK, ports.HEAD, ports.ESTOP, ports.MICROPHONE, ports.SPEAKER) == (
        10050, 10052, 10053, 10070, 10071,
    )  # fmt: skip
    assert ports.port("rawcam").transports == ("udp", "tcp")  # UDP is the default
    assert len({p.number for p in ports.PORTS}) == len(ports.PORTS)
    with pytest.raises(UnknownName):
        ports.port("nope")


def test_the_ers7_output_order_is_tekkotsus():
    names = body.OUTPUT_NAMES
    assert len(names) == body.NUM_OUTPUTS == 47
    # legs LFr, RFr, LBk, RBk {rotor, elvtr, knee}: Tekkotsu's order, not URBI's
    assert names[0:12:3] == ("legLF1", "legRF1", "legLH1", "legRH1")
    assert names[12:18] == ("neck", "headPan", "headTilt", "tailTilt", "tailPan", "mouth")
    assert names[18:24] == ("ledHC", "ledHW", "modeR", "modeG", "modeB", "ledWIFI")
    assert names[24] == "ledF1" and names[37] == "ledF14" and names[43] == "ledBRW"
    assert names[44:] == ("ABmod", "earL", "earR")
    assert body.PID_JOINT_NAMES == ers7.TEKKOTSU_JOINT_ORDER
    assert body.SENSOR_NAMES[:3] == ("distanceNear", "distance", "distanceChest")
    assert body.SENSOR_NAMES[6:] == ers7.TEKKOTSU_POWER_SENSORS and len(body.SENSOR_NAMES) == 11
    assert body.BUTTON_NAMES[4:6] == ("chinSensor", "headSensor") and len(body.BUTTON_NAMES) == 10
    assert body.output_index("headPan") == 13 and body.sensor_index("accelZ") == 5
    assert body.button_index("WIFIswitch") == 9
    with pytest.raises(UnknownName):
        body.output_index("tail")
