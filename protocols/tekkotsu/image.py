"""RawCam and SegCam image packets (ports 10011 and 10012): dataclasses, encoder, decoders.

Facts: ``aibo-remote-interfaces.md`` sections 2.4 and 2.8b. One packet::

    LSstring "TekkotsuImage"                      (uint32 13, 13 bytes, NUL) = 18 bytes
    int32    encoding        0 = colour, 1 = single channel
    int32    compression     0 = none, 1 = JPEG
    uint32   width, height   the larger of the transmitted layers
    uint32   time (ms), frame number
    per channel:
      LSstring "FbkImage"
      uint32   width, height, layer, channel id  (0 = Y, 1 = U, 2 = V, 3..5 Y derivatives)
      LSstring format       "JPEGColor" | "JPEGGrayscale" | "RawImage" | "blank" | "RLEImage"
      payload  JPEG*: uint32 n + n bytes; RawImage: width*height bytes; blank: none;
               RLEImage: uint32 nRuns + nRuns x {u8 colour, u16 x, u16 width},
                         uint32 nColours + nColours x {u8 R, G, B} (at most 128 colours)

The packet does not say how many channels follow. As the robot writes them: one for a JPEG
colour image or a single-channel packet, three (Y, U, V) for any other colour packet; an RLE
(SegCam) image is taken as one channel [INF]. The stream may also carry the LSstrings
``"#POS\\n..."`` (:class:`SensorText`) and ``"CloseConnection"`` (:class:`CloseConnection`).

Over TCP the packets follow each other (:class:`ImageDecoder`); over UDP each datagram is one
packet (:func:`decode_datagram`), and the first datagram answering ``connection request`` is
already an image. JPEG bytes are carried, not checked: a client must check the JPEG itself.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

from protocols.errors import ProtocolError, WrongType
from protocols.tekkotsu.framing import PacketDecoder
from protocols.tekkotsu.loadsave import (
    EncodeError,
    Malformed,
    NeedMore,
    Reader,
    check_uint,
    int32,
    lsstring,
    uint32,
)

__all__ = [
    "BLANK",
    "BLANK_FILL",
    "CLOSE_CONNECTION",
    "COMPRESSION_JPEG",
    "COMPRESSION_NONE",
    "CONNECTION_REQUEST",
    "ENCODE_COLOR",
    "ENCODE_SINGLE_CHANNEL",
    "FORMATS",
    "JPEG_COLOR",
    "JPEG_GRAYSCALE",
    "MAX_RLE_COLOURS",
    "MAX_TCP_PACKET",
    "MAX_UDP_PACKET",
    "RAW_IMAGE",
    "REFRESH_SENSORS",
    "RLE_IMAGE",
    "START_SENSORS",
    "STOP_SENSORS",
    "Channel",
    "CloseConnection",
    "ImageDecoder",
    "ImagePacket",
    "RleRun",
    "SensorText",
    "channel_count",
    "decode_datagram",
    "decode_rle",
    "encode_image",
    "encode_rle",
]

ENCODE_COLOR = 0
ENCODE_SINGLE_CHANNEL = 1
COMPRESSION_NONE = 0
COMPRESSION_JPEG = 1
JPEG_COLOR = "JPEGColor"
JPEG_GRAYSCALE = "JPEGGrayscale"
RAW_IMAGE = "RawImage"
BLANK = "blank"
RLE_IMAGE = "RLEImage"
FORMATS = (JPEG_COLOR, JPEG_GRAYSCALE, RAW_IMAGE, BLANK, RLE_IMAGE)
#: A client fills a blank channel with this byte.
BLANK_FILL = 0x80
MAX_RLE_COLOURS = 128
#: Largest packet the Aibo sends over TCP, and per UDP datagram (RawCam.h, Wireless.cc).
MAX_TCP_PACKET = 200_000
MAX_UDP_PACKET = 64 * 1024
#: The datagram a client sends first (and every 500 ms until an image comes).
CONNECTION_REQUEST = b"connection request"
#: Requests a client may send on the camera port for the "#POS" sensor text blocks.
START_SENSORS = b"startSensors\n"
STOP_SENSORS = b"stopSensors\n"
REFRESH_SENSORS = b"refreshSensors\n"

_IMAGE_TAG = "TekkotsuImage"
_CHANNEL_TAG = "FbkImage"
CLOSE_CONNECTION = "CloseConnection"
_SENSOR_PREFIX = "#POS\n"
# Where a message may start, for resynchronising: the LSstrings that open one.
_START_RE = re.compile(rb"\x0d\0\0\0TekkotsuImage\0|\x0f\0\0\0CloseConnection\0|(?s:....)#POS\n")
_RUN = struct.Struct("<BHH")


@dataclass(frozen=True, slots=True)
class RleRun:
    """One run of a segmented image: ``width`` pixels of ``colour`` from column ``x``."""

    colour: int
    x: int
    width: int


def encode_rle(runs: tuple[RleRun, ...], colours: tuple[tuple[int, int, int], ...]) -> bytes:
    """An RLEImage payload. Raises WrongType / :class:`EncodeError` for a value out of range
    or more than MAX_RLE_COLOURS colours."""
    if len(colours) > MAX_RLE_COLOURS:
        raise EncodeError(f"at most {MAX_RLE_COLOURS} colours, got {len(colours)}")
    out = [uint32(len(runs), "run count")]
    for run in runs:
        if not isinstance(run, RleRun):
            raise WrongType(f"runs must be RleRun, got {type(run).__name__}")
        check_uint(run.colour, "colour", 8)
        check_uint(run.x, "x", 16)
        check_uint(run.width, "width", 16)
        out.append(_RUN.pack(run.colour, run.x, run.width))
    out.append(uint32(len(colours), "colour count"))
    for colour in colours:
        if len(colour) != 3:
            raise EncodeError(f"a colour is (R, G, B), got {colour!r}")
        out.append(bytes(check_uint(c, "colour component", 8) for c in colour))
    return b"".join(out)


def _read_rle(r: Reader) -> tuple[tuple[RleRun, ...], tuple[tuple[int, int, int], ...]]:
    runs_n = r.count("RLE run")
    raw = r.raw(5 * runs_n)
    runs = tuple(RleRun(*t) for t in _RUN.iter_unpack(raw))
    at = r.pos
    colours_n = r.count("colour")
    if colours_n > MAX_RLE_COLOURS:
        raise Malformed(f"{colours_n} colours, more than {MAX_RLE_COLOURS}", at)
    table = r.raw(3 * colours_n)
    return runs, tuple(tuple(table[i : i + 3]) for i in range(0, len(table), 3))


def decode_rle(data: bytes) -> tuple[tuple[RleRun, ...], tuple[tuple[int, int, int], ...]]:
    """(runs, colours) of an RLEImage payload. Raises :class:`~protocols.errors.ProtocolError`
    if ``data`` is not exactly one."""
    r = Reader(data, 0, len(data), 1 << 62)
    try:
        found = _read_rle(r)
    except NeedMore:
        raise ProtocolError("truncated RLE payload", len(data)) from None
    except Malformed as bad:
        raise ProtocolError(bad.reason, bad.index) from None
    if r.pos != len(data):
        raise ProtocolError("bytes after the RLE payload", r.pos)
    return found


def channel_count(encoding: int, first_format: str) -> int:
    """How many channels a packet carries (the packet does not say; see the module doc)."""
    if encoding == ENCODE_SINGLE_CHANNEL or first_format in (JPEG_COLOR, RLE_IMAGE):
        return 1
    return 3


@dataclass(frozen=True, slots=True)
class Channel:
    """One channel of an image packet. ``data`` is the payload after the format: the JPEG
    (without its length word), the width*height raw bytes, b"" for blank, or an RLE payload
    (:func:`decode_rle`).

    Raises WrongType / :class:`EncodeError` for a field the wire cannot carry.
    """

    width: int
    height: int
    layer: int
    channel_id: int
    format: str
    data: bytes = b""

    def __post_init__(self) -> None:
        for name in ("width", "height", "layer", "channel_id"):
            check_uint(getattr(self, name), name)
        if self.format not in FORMATS:
            raise EncodeError(f"channel format must be one of {FORMATS}, got {self.format!r}")
        if not isinstance(self.data, bytes):
            raise WrongType(f"channel data must be bytes, got {type(self.data).__name__}")
        if self.format == BLANK and self.data:
            raise EncodeError("a blank channel has no data")
        if self.format == RAW_IMAGE and len(self.data) != self.width * self.height:
            raise EncodeError(
                f"a RawImage channel has width*height = {self.width * self.height} bytes, "
                f"got {len(self.data)}"
            )
        if self.format == RLE_IMAGE:
            try:
                decode_rle(self.data)
            except ProtocolError as exc:
                raise EncodeError(f"not an RLE payload: {exc}") from None


@dataclass(frozen=True, slots=True)
class ImagePacket:
    """One RawCam/SegCam image. ``width``/``height`` are the larger transmitted layer's; no
    channel may be larger. Raises WrongType / :class:`EncodeError` for a field the wire cannot
    carry or a channel list the robot would not send (see :func:`channel_count`)."""

    encoding: int
    compression: int
    width: int
    height: int
    time_ms: int
    frame: int
    channels: tuple[Channel, ...]

    def __post_init__(self) -> None:
        if self.encoding not in (ENCODE_COLOR, ENCODE_SINGLE_CHANNEL):
            raise EncodeError(f"encoding must be 0 (colour) or 1 (single), got {self.encoding!r}")
        if self.compression not in (COMPRESSION_NONE, COMPRESSION_JPEG):
            raise EncodeError(f"compression must be 0 or 1 (JPEG), got {self.compression!r}")
        for name in ("width", "height", "time_ms", "frame"):
            check_uint(getattr(self, name), name)
        channels = tuple(self.channels)
        if not all(isinstance(c, Channel) for c in channels):
            raise WrongType("channels must be Channel objects")
        if not channels:
            raise EncodeError("an image packet has at least one channel")
        expected = channel_count(self.encoding, channels[0].format)
        if len(channels) != expected:
            raise EncodeError(f"this packet carries {expected} channel(s), got {len(channels)}")
        if expected == 3 and any(c.format in (JPEG_COLOR, RLE_IMAGE) for c in channels):
            raise EncodeError("JPEGColor and RLEImage channels come alone")
        for c in channels:
            if c.width > self.width or c.height > self.height:
                raise EncodeError(
                    f"channel {c.width}x{c.height} larger than the packet's "
                    f"{self.width}x{self.height}"
                )
        object.__setattr__(self, "channels", channels)


@dataclass(frozen=True, slots=True)
class SensorText:
    """A ``"#POS\\n..."`` sensor text block sent on the camera stream (``text`` includes it)."""

    text: str

    def __post_init__(self) -> None:
        if not isinstance(self.text, str) or not self.text.startswith(_SENSOR_PREFIX):
            raise EncodeError(f"sensor text starts with {_SENSOR_PREFIX!r}: {self.text[:40]!r}")
        lsstring(self.text, "sensor text")  # Latin-1 only


@dataclass(frozen=True, slots=True)
class CloseConnection:
    """The ``"CloseConnection"`` string a server may end the stream with."""


ImageMessage = ImagePacket | SensorText | CloseConnection


def encode_image(message: ImageMessage) -> bytes:
    """The bytes of one camera-stream message. Raises :class:`~protocols.errors.WrongType`."""
    if isinstance(message, ImagePacket):
        out = [
            lsstring(_IMAGE_TAG),
            int32(message.encoding),
            int32(message.compression),
            *(uint32(v) for v in (message.width, message.height, message.time_ms, message.frame)),
        ]
        for c in message.channels:
            sizes = (c.width, c.height, c.layer, c.channel_id)
            out += [lsstring(_CHANNEL_TAG), *(uint32(v) for v in sizes), lsstring(c.format)]
            if c.format in (JPEG_COLOR, JPEG_GRAYSCALE):
                out.append(uint32(len(c.data), "JPEG size"))
            out.append(c.data)
        return b"".join(out)
    if isinstance(message, SensorText):
        return lsstring(message.text)
    if isinstance(message, CloseConnection):
        return lsstring(CLOSE_CONNECTION)
    raise WrongType(f"not a camera-stream message: {type(message).__name__}")


def _read_channel(r: Reader, packet_width: int, packet_height: int) -> Channel:
    at = r.pos
    if r.lsstring(16) != _CHANNEL_TAG:
        raise Malformed(f"expected the channel tag {_CHANNEL_TAG!r}", at)
    size_at = r.pos
    width, height, layer, channel_id = r.u32(), r.u32(), r.u32(), r.u32()
    if width > packet_width or height > packet_height:
        raise Malformed(
            f"channel {width}x{height} larger than the packet's {packet_width}x{packet_height}",
            size_at,
        )
    fmt_at = r.pos
    fmt = r.lsstring(32)
    if fmt in (JPEG_COLOR, JPEG_GRAYSCALE):
        data = r.raw(r.u32())
    elif fmt == RAW_IMAGE:
        data = r.raw(width * height)
    elif fmt == BLANK:
        data = b""
    elif fmt == RLE_IMAGE:
        start = r.pos
        _read_rle(r)
        data = bytes(r.buf[start : r.pos])
    else:
        raise Malformed(f"unknown channel format {fmt[:32]!r}", fmt_at)
    return Channel(width, height, layer, channel_id, fmt, data)


def _read_message(r: Reader) -> ImageMessage:
    at = r.pos
    tag = r.lsstring()
    if tag == CLOSE_CONNECTION:
        return CloseConnection()
    if tag.startswith(_SENSOR_PREFIX):
        return SensorText(tag)
    if tag != _IMAGE_TAG:
        raise Malformed(f"unknown camera-stream string {tag[:32]!r}", at, r.pos)
    head_at = r.pos
    encoding, compression = r.i32(), r.i32()
    if encoding not in (ENCODE_COLOR, ENCODE_SINGLE_CHANNEL):
        raise Malformed(f"unknown image encoding {encoding} (an Aibo sends 0 or 1)", head_at)
    if compression not in (COMPRESSION_NONE, COMPRESSION_JPEG):
        raise Malformed(f"unknown image compression {compression}", head_at + 4)
    width, height, time_ms, frame = r.u32(), r.u32(), r.u32(), r.u32()
    first = _read_channel(r, width, height)
    channels = [first]
    for _ in range(channel_count(encoding, first.format) - 1):
        at = r.pos
        channel = _read_channel(r, width, height)
        if channel.format in (JPEG_COLOR, RLE_IMAGE):
            raise Malformed(f"a {channel.format} channel inside a three-channel packet", at)
        channels.append(channel)
    return ImagePacket(encoding, compression, width, height, time_ms, frame, tuple(channels))


class ImageDecoder(PacketDecoder):
    """Incremental decoder of a TCP camera stream: yields :class:`ImagePacket`,
    :class:`SensorText` and :class:`CloseConnection`. After an error it resumes at the next
    string that opens a message."""

    _MARKER_KEEP = 19  # the longest start marker ("CloseConnection", 20 bytes), less one

    def __init__(self, *, max_message: int = MAX_TCP_PACKET) -> None:
        super().__init__(max_message=max_message, smallest=64)

    def _parse(self, reader: Reader) -> ImageMessage:
        return _read_message(reader)

    def _resync(self, buf: bytearray, pos: int) -> int | None:
        found = _START_RE.search(buf, pos)
        return None if found is None else found.start()


def decode_datagram(data: bytes) -> ImageMessage:
    """The one message of a UDP datagram (exactly: no byte more or less).

    Raises :class:`~protocols.errors.ProtocolError` if ``data`` is not one whole message.
    """
    r = Reader(data, 0, len(data), 1 << 62)
    try:
        message = _read_message(r)
    except NeedMore:
        raise ProtocolError(f"truncated camera datagram ({len(data)} bytes)", len(data)) from None
    except Malformed as bad:
        raise ProtocolError(bad.reason, bad.index) from None
    if r.pos != len(data):
        raise ProtocolError("bytes after the camera message in its datagram", r.pos)
    return message
