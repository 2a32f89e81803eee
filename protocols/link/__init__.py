"""Aibo Link wire codec (the project's ZeroMQ protocol), sans-I/O. The spec is protocols/LINK.md.

``pack(body, seq=, ref=, robot_time=, send_time=)`` makes one frame; ``unpack(frame)`` gives
``Message(envelope, body)`` or raises :class:`~protocols.errors.ProtocolError`
(:class:`VersionMismatch` for a peer of another major version). Bodies are the control
messages of :mod:`.control` and the stream bodies of :mod:`.streams`; :mod:`.session` holds
the session rules (lease, stream numbering, liveness), also sans-I/O.
"""

from protocols.errors import ProtocolError
from protocols.link.body_model import digest, summary
from protocols.link.codec import CONTROL_TYPES, Message, pack, unpack
from protocols.link.control import (
    MAX_JSON,
    OPS,
    Bye,
    ErrorInfo,
    Heartbeat,
    Hello,
    Op,
    Refused,
    Reply,
    Request,
    Status,
    StreamInfo,
    Welcome,
)
from protocols.link.envelope import (
    HEADER,
    MAGIC,
    MAJOR,
    MAX_BODY,
    MAX_FRAME,
    MINOR,
    Envelope,
    MessageType,
    Stream,
    VersionMismatch,
    topic,
)
from protocols.link.session import Admission, LeaseTable, Liveness, StreamSeqs
from protocols.link.streams import (
    CAMERA_FORMATS,
    SENSOR_FIELDS,
    AudioBlock,
    CameraImage,
    SensorSample,
    Vector,
    stream_of,
)

__all__ = [
    "CAMERA_FORMATS",
    "CONTROL_TYPES",
    "HEADER",
    "MAGIC",
    "MAJOR",
    "MAX_BODY",
    "MAX_FRAME",
    "MAX_JSON",
    "MINOR",
    "OPS",
    "SENSOR_FIELDS",
    "Admission",
    "AudioBlock",
    "Bye",
    "CameraImage",
    "Envelope",
    "ErrorInfo",
    "Heartbeat",
    "Hello",
    "LeaseTable",
    "Liveness",
    "Message",
    "MessageType",
    "Op",
    "ProtocolError",
    "Refused",
    "Reply",
    "Request",
    "SensorSample",
    "Status",
    "Stream",
    "StreamInfo",
    "StreamSeqs",
    "Vector",
    "VersionMismatch",
    "Welcome",
    "digest",
    "pack",
    "stream_of",
    "summary",
    "topic",
    "unpack",
]
