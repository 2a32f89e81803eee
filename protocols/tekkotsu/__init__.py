"""Tekkotsu's network servers (CMU), sans-I/O: the bytes of each port, decoded and encoded.

Facts: ``aibo-remote-interfaces.md`` section 2 (beside the repository, ``../shared/reference``).
One module per job:

* ``loadsave``: the LoadSave primitives (little-endian uint32/int32/float32, strings as
  uint32 length + bytes + NUL) and :class:`EncodeError`;
* ``framing``: the incremental, capped decoders all streams share (binary packets, text lines);
* ``ports``: the port table; ``body``: the ERS-7's output, sensor and button order;
* ``worldstate``: WorldState (10031; the >= 4.0 layout and the 2005 one Pyro reads) and the
  PID stream (10032);
* ``image``: RawCam/SegCam packets (10011/10012, TCP stream or UDP datagrams);
* ``commands``: walk (10050) and head (10052) 5-byte commands, e-stop (10053) lines;
* ``gui``: the ControllerGUI text protocol (10020);
* ``sound``: microphone (10070) and speaker (10071) frames.

Every decoder takes bytes split anywhere, holds at most its ``max_message``, and raises only
:class:`~protocols.errors.ProtocolError` for bad bytes; every encoder writes the exact bytes its
decoder reads back as the same message.
"""

from protocols.errors import ProtocolError
from protocols.tekkotsu import body, ports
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
)
from protocols.tekkotsu.image import (
    Channel,
    CloseConnection,
    ImageDecoder,
    ImagePacket,
    SensorText,
    decode_datagram,
    encode_image,
)
from protocols.tekkotsu.loadsave import EncodeError
from protocols.tekkotsu.sound import (
    MicDecoder,
    MicFrame,
    SpeakerDecoder,
    SpeakerFrame,
    encode_sound,
)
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

__all__ = [
    "Channel",
    "Close",
    "CloseConnection",
    "EStopDecoder",
    "EStopRequest",
    "EStopRequestDecoder",
    "EStopState",
    "EncodeError",
    "Goodbye",
    "GuiCommand",
    "GuiCommandDecoder",
    "GuiDecoder",
    "HeadCommand",
    "HeadDecoder",
    "Hello",
    "ImageDecoder",
    "ImagePacket",
    "Load",
    "MenuItem",
    "MicDecoder",
    "MicFrame",
    "PidDecoder",
    "PidGains",
    "Pop",
    "ProtocolError",
    "Push",
    "Refresh",
    "SensorText",
    "SpeakerDecoder",
    "SpeakerFrame",
    "StackDump",
    "WalkCommand",
    "WalkDecoder",
    "WorldState",
    "WorldState2005",
    "WorldStateDecoder",
    "body",
    "decode_datagram",
    "decode_world_state",
    "encode_command",
    "encode_estop",
    "encode_gui",
    "encode_image",
    "encode_pids",
    "encode_sound",
    "encode_world_state",
    "layout_for_version",
    "ports",
]
