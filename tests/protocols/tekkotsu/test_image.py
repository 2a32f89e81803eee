"""RawCam/SegCam packets: vectors written from the reference's layout (section 2.4)."""

from __future__ import annotations

import pytest

from protocols.errors import ProtocolError
from protocols.tekkotsu.image import (
    BLANK,
    JPEG_COLOR,
    RAW_IMAGE,
    RLE_IMAGE,
    Channel,
    CloseConnection,
    ImageDecoder,
    ImagePacket,
    RleRun,
    SensorText,
    decode_datagram,
    decode_rle,
    encode_image,
    encode_rle,
)
from protocols.tekkotsu.loadsave import EncodeError
from tests.protocols.tekkotsu.support import decode_chunks, every_split_agrees

JPEG = bytes.fromhex(
    "ffd8 ffe0 0010 4a46 ffd9"
)  # stands for a JPEG: the codec carries it unchecked
# One JPEG colour frame at 208x160, the layout of RawCam.cc: 89 bytes of header + the JPEG.
JPEG_FRAME = (
    bytes.fromhex(
        "0d000000 54656b6b6f74737549 6d616765 00"  # 0..17   LSstring "TekkotsuImage"
        "00000000"  # 18..21  encoding 0 (colour)
        "01000000"  # 22..25  compression 1 (JPEG)
        "d0000000 a0000000"  # 26..33  208 x 160
        "39300000"  # 34..37  time 12345 ms
        "2a000000"  # 38..41  frame 42
        "08000000 46626b496d616765 00"  # 42..54  LSstring "FbkImage"
        "d0000000 a0000000"  # 55..62  channel 208 x 160
        "04000000"  # 63..66  layer 4 (208x160, the native layer)
        "00000000"  # 67..70  channel 0 (Y)
        "09000000 4a504547436f6c6f72 00"  # 71..84  LSstring "JPEGColor"
        "0a000000"  # 85..88  10 bytes of JPEG
    )
    + JPEG
)  # 89..98
JPEG_PACKET = ImagePacket(0, 1, 208, 160, 12345, 42, (Channel(208, 160, 4, 0, JPEG_COLOR, JPEG),))
# Raw colour at 2x1 (Y) with U as raw 1x1 and V blank: three channels, none counted.
RAW_FRAME = bytes.fromhex(
    "0d000000 54656b6b6f74737549 6d616765 00"  # 0..17   "TekkotsuImage"
    "00000000 00000000"  # 18..25  colour, no compression
    "02000000 01000000 01000000 02000000"  # 26..41  2 x 1, time 1, frame 2
    "08000000 46626b496d616765 00"  # 42..54  "FbkImage"
    "02000000 01000000 00000000 00000000"  # 55..70  2 x 1, layer 0, channel Y
    "08000000 526177496d616765 00"  # 71..83  "RawImage"
    "1020"  # 84..85  2 pixels
    "08000000 46626b496d616765 00"  # 86..98  "FbkImage"
    "01000000 01000000 00000000 01000000"  # 99..114 1 x 1, channel U
    "08000000 526177496d616765 00"  # 115..127 "RawImage"
    "30"  # 128     1 pixel
    "08000000 46626b496d616765 00"  # 129..141 "FbkImage"
    "01000000 01000000 00000000 02000000"  # 142..157 1 x 1, channel V
    "05000000 626c616e6b 00"  # 158..167 "blank", no payload
)
RAW_PACKET = ImagePacket(
    0,
    0,
    2,
    1,
    1,
    2,
    (
        Channel(2, 1, 0, 0, RAW_IMAGE, b"\x10\x20"),
        Channel(1, 1, 0, 1, RAW_IMAGE, b"\x30"),
        Channel(1, 1, 0, 2, BLANK),
    ),
)
CLOSE = bytes.fromhex("0f000000 436c6f7365436f6e6e656374696f6e 00")  # LSstring "CloseConnection"
POS = bytes.fromhex("08000000 23504f530a312032 00")  # LSstring "#POS\n1 2"


def test_a_jpeg_colour_frame_has_89_bytes_of_header():
    assert len(JPEG_FRAME) == 89 + len(JPEG)
    assert decode_datagram(JPEG_FRAME) == JPEG_PACKET
    assert encode_image(JPEG_PACKET) == JPEG_FRAME


def test_a_raw_colour_frame_has_three_channels_and_blank_has_no_payload():
    assert decode_datagram(RAW_FRAME) == RAW_PACKET
    assert encode_image(RAW_PACKET) == RAW_FRAME


def test_the_stream_carries_sensor_text_and_ends_with_close_connection():
    assert decode_datagram(POS) == SensorText("#POS\n1 2")
    assert decode_datagram(CLOSE) == CloseConnection()
    assert encode_image(SensorText("#POS\n1 2")) == POS and encode_image(CloseConnection()) == CLOSE


def test_every_split_of_a_tcp_stream_gives_the_same_messages():
    stream = JPEG_FRAME + RAW_FRAME + POS + CLOSE
    every_split_agrees(
        ImageDecoder, stream, [JPEG_PACKET, RAW_PACKET, SensorText("#POS\n1 2"), CloseConnection()]
    )


def test_after_a_bad_packet_the_decoder_resumes_at_the_next_tekkotsu_image():
    bad = JPEG_FRAME[:71] + b"\x09\0\0\0JPEGColoX\0" + JPEG_FRAME[85:]  # unknown format
    events, buffered = decode_chunks(ImageDecoder, [bad + b"junk" + RAW_FRAME])
    assert events[0][:2] == ("error", 71) and "format" in events[0][2]
    assert events[1:] == [RAW_PACKET] and buffered == 0


def test_a_channel_larger_than_the_header_is_refused():
    wide = JPEG_FRAME[:55] + bytes.fromhex("d1000000") + JPEG_FRAME[59:]  # channel 209 wide
    with pytest.raises(ProtocolError, match="larger"):
        decode_datagram(wide)
    with pytest.raises(EncodeError, match="larger"):
        ImagePacket(0, 1, 208, 160, 0, 0, (Channel(209, 160, 4, 0, JPEG_COLOR, JPEG),))


def test_sizes_past_the_cap_are_refused_at_once():
    decoder = ImageDecoder(max_message=1000)
    decoder.feed(JPEG_FRAME[:85] + bytes.fromhex("ffffff00"))  # a 16 MB JPEG announced
    with pytest.raises(ProtocolError, match="max_message"):
        decoder.next_message()
    assert decoder.buffered <= 1000


def test_datagrams_must_hold_exactly_one_message():
    with pytest.raises(ProtocolError, match="truncated"):
        decode_datagram(JPEG_FRAME[:-1])
    with pytest.raises(ProtocolError, match="after"):
        decode_datagram(JPEG_FRAME + b"\0")
    with pytest.raises(ProtocolError, match="unknown camera-stream string"):
        decode_datagram(bytes.fromhex("02000000 6869 00"))


def test_rle_payloads_runs_then_colour_table():
    payload = bytes.fromhex(
        "02000000"  # two runs
        "01 0000 0500"  # colour 1 from x 0, 5 wide
        "02 0500 0300"  # colour 2 from x 5, 3 wide
        "01000000 ff8000"  # one colour: (255, 128, 0)
    )
    runs = (RleRun(1, 0, 5), RleRun(2, 5, 3))
    assert decode_rle(payload) == (runs, ((255, 128, 0),))
    assert encode_rle(runs, ((255, 128, 0),)) == payload
    packet = ImagePacket(1, 0, 8, 1, 0, 0, (Channel(8, 1, 0, 0, RLE_IMAGE, payload),))
    assert decode_datagram(encode_image(packet)) == packet
    with pytest.raises(ProtocolError, match="129 colours"):
        decode_rle(bytes.fromhex("00000000 81000000") + bytes(3 * 129))


def test_packets_refuse_channel_lists_the_robot_would_not_send():
    y = Channel(2, 1, 0, 0, RAW_IMAGE, b"ab")
    with pytest.raises(EncodeError, match="3 channel"):
        ImagePacket(0, 0, 2, 1, 0, 0, (y,))
    with pytest.raises(EncodeError, match="1 channel"):
        ImagePacket(1, 0, 2, 1, 0, 0, (y, y, y))
    with pytest.raises(EncodeError, match="encoding"):
        ImagePacket(2, 0, 2, 1, 0, 0, (y,))
    with pytest.raises(EncodeError, match="width\\*height"):
        Channel(2, 2, 0, 0, RAW_IMAGE, b"ab")


def test_while_resynchronising_a_marker_cut_in_two_is_kept():
    # Found by fuzzing: the tail kept between two feeds must hold the longest marker (20 bytes).
    bad = b"\x0c\0\0\0TekkotsuImage\0"  # length 12: "TekkotsuImag" not followed by its NUL
    stream = bad + b"\0" * 10 + CLOSE + CLOSE
    for cut in range(len(stream)):
        events, _ = decode_chunks(ImageDecoder, [stream[:cut], stream[cut:]])
        assert events[1:] == [CloseConnection(), CloseConnection()]
