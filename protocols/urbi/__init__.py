"""URBI 1.x wire codec (URBI for Aibo 1.0 rev 153), sans-I/O. The spec is protocols/URBI.md.

`UrbiDecoder` reads server output, `encode` writes it (for the emulator), and
`protocols.urbi.commands` builds client commands.
"""

from protocols.errors import ProtocolError
from protocols.urbi.commands import CommandError, parse_pong
from protocols.urbi.decoder import UrbiDecoder
from protocols.urbi.encoder import EncodeError, encode
from protocols.urbi.messages import (
    IMAGE_FORMATS,
    SAMPLE_SIGNED,
    SAMPLE_UNSIGNED,
    SOUND_FORMATS,
    BinaryMessage,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UnknownMessage,
)

__all__ = [
    "IMAGE_FORMATS",
    "SAMPLE_SIGNED",
    "SAMPLE_UNSIGNED",
    "SOUND_FORMATS",
    "BinaryMessage",
    "CommandError",
    "EncodeError",
    "ErrorMessage",
    "ImageMessage",
    "ListMessage",
    "Message",
    "NumberMessage",
    "ProtocolError",
    "SoundMessage",
    "StringMessage",
    "SystemMessage",
    "UnknownMessage",
    "UrbiDecoder",
    "encode",
    "parse_pong",
]
