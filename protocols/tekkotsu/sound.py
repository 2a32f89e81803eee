"""Microphone (10070, robot -> PC) and speaker (10071, PC -> robot) frames.

Facts: ``aibo-remote-interfaces.md`` sections 2.7 and 2.8b. Little-endian::

    microphone: uint16 size (= payload + 4), uint16 type (0 = PCM), uint16 sample rate,
                uint8 bits, uint8 stereo (0/1), payload (PCM, native LE)
    speaker:    uint16 size (= samples + 4), uint16 type (0 = PCM), uint16 sample rate,
                uint8 bits, uint8 pad, samples

``size`` counts the 4 bytes after ``type`` and the samples, so a frame is ``size + 4`` bytes
and the ERS-7's 32 ms of 16 kHz 16-bit stereo (2048 bytes) travels as a 2056-byte frame. Only
type 0 (PCM) is known: another type is a ProtocolError and its frame is skipped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from protocols.errors import WrongType
from protocols.tekkotsu.framing import PacketDecoder
from protocols.tekkotsu.loadsave import EncodeError, Malformed, Reader, check_uint

__all__ = [
    "FRAME_HEADER",
    "MAX_FRAME",
    "PCM",
    "MicDecoder",
    "MicFrame",
    "SpeakerDecoder",
    "SpeakerFrame",
    "encode_sound",
]

PCM = 0
FRAME_HEADER = 8  # size, type, rate, bits, stereo/pad
MAX_PAYLOAD = 0xFFFF - 4
MAX_FRAME = FRAME_HEADER + MAX_PAYLOAD
_HEADER = struct.Struct("<HHHBB")


def _check(rate: int, bits: int, data: bytes) -> None:
    check_uint(rate, "sample rate", 16)
    check_uint(bits, "bits", 8)
    if not isinstance(data, bytes):
        raise WrongType(f"samples must be bytes, got {type(data).__name__}")
    if len(data) > MAX_PAYLOAD:
        raise EncodeError(f"a frame carries at most {MAX_PAYLOAD} bytes, got {len(data)}")


@dataclass(frozen=True, slots=True)
class MicFrame:
    """One microphone frame: ``data`` is PCM (LE) at ``rate`` Hz, ``bits`` per sample,
    interleaved stereo when ``stereo``. Raises WrongType / :class:`EncodeError` for a field the
    wire cannot carry."""

    rate: int
    bits: int
    stereo: bool
    data: bytes

    def __post_init__(self) -> None:
        _check(self.rate, self.bits, self.data)
        if not isinstance(self.stereo, bool):
            raise WrongType("stereo must be a bool")


@dataclass(frozen=True, slots=True)
class SpeakerFrame:
    """One speaker frame: ``data`` is PCM at ``rate`` Hz and ``bits`` per sample; ``pad`` is the
    header's unused byte, kept so a frame re-encodes to its bytes. Raises WrongType /
    :class:`EncodeError` for a field the wire cannot carry."""

    rate: int
    bits: int
    data: bytes
    pad: int = 0

    def __post_init__(self) -> None:
        _check(self.rate, self.bits, self.data)
        check_uint(self.pad, "pad", 8)


def encode_sound(frame: MicFrame | SpeakerFrame) -> bytes:
    """The bytes of one frame. Raises :class:`~protocols.errors.WrongType` for anything else."""
    if isinstance(frame, MicFrame):
        last = int(frame.stereo)
    elif isinstance(frame, SpeakerFrame):
        last = frame.pad
    else:
        raise WrongType(f"not a sound frame: {type(frame).__name__}")
    return _HEADER.pack(len(frame.data) + 4, PCM, frame.rate, frame.bits, last) + frame.data


class _SoundDecoder(PacketDecoder):
    def __init__(self, *, max_message: int = MAX_FRAME) -> None:
        super().__init__(max_message=max_message, smallest=FRAME_HEADER)

    def _frame(self, reader: Reader) -> tuple[int, int, int, int, bytes]:
        at = reader.pos
        size = reader.u16()
        if size < 4:
            raise Malformed(f"frame size {size} < 4 (the size counts a 4-byte header)", at)
        kind = reader.u16()
        rate, bits, last = reader.u16(), reader.u8(), reader.u8()
        data = reader.raw(size - 4)
        if kind != PCM:
            raise Malformed(f"unknown sound type {kind} (0 is PCM)", at + 2, reader.pos)
        return at, rate, bits, last, data


class MicDecoder(_SoundDecoder):
    """Incremental decoder of the microphone stream: yields :class:`MicFrame`."""

    def _parse(self, reader: Reader) -> MicFrame:
        at, rate, bits, stereo, data = self._frame(reader)
        if stereo > 1:
            raise Malformed(f"stereo flag {stereo}, not 0 or 1", at + 7, reader.pos)
        return MicFrame(rate, bits, bool(stereo), data)


class SpeakerDecoder(_SoundDecoder):
    """Incremental decoder of the speaker stream (the robot's side): yields
    :class:`SpeakerFrame`."""

    def _parse(self, reader: Reader) -> SpeakerFrame:
        _, rate, bits, pad, data = self._frame(reader)
        return SpeakerFrame(rate, bits, data, pad)
