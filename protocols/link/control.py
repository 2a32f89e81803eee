"""Control bodies of the Aibo Link: hello, welcome, refusal, requests, replies, heartbeats.

A control body is a u32 length, that many bytes of one strict JSON object (UTF-8, no NaN), and
then, for a request that carries samples (``play_sound``), raw binary data. JSON keeps the
control plane readable in a packet dump and extensible by minor versions (unknown keys are
ignored); the hot paths (sensor, camera and audio streams) are fixed binary (:mod:`.streams`).
Every decoder checks types, lengths and names and raises :class:`ProtocolError` otherwise.
"""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import dataclass, field
from typing import Any

from protocols.errors import BadArgument, ProtocolError
from protocols.link.envelope import HEADER, MAJOR, MAX_BODY, MINOR, packing_error

__all__ = [
    "MAX_JSON",
    "OPS",
    "Bye",
    "ErrorInfo",
    "Heartbeat",
    "Hello",
    "Op",
    "Refused",
    "Reply",
    "Request",
    "Status",
    "StreamInfo",
    "Welcome",
    "decode_control",
    "encode_control",
]

MAX_JSON = 64 * 1024
_LENGTH = struct.Struct("<I")
_JSON_AT = HEADER.size + _LENGTH.size  # frame offset of the JSON text
_ID_RE = re.compile(r"[A-Za-z0-9_.:-]{1,64}")
_MAX_TEXT = 4096  # names, messages, URLs, banner lines
_MAX_ITEMS = 256  # list and object entries in a control message
_LEASES = ("you", "other", "free")
_REFUSALS = ("version", "malformed", "session", "auth", "full")


@dataclass(frozen=True, slots=True)
class Op:
    """One request operation: its argument names, whether it needs the command lease, and
    whether binary data follows the JSON."""

    required: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()
    lease: bool = False
    blob: bool = False


#: Every request operation (LINK.md §4). Operations that only make the robot safer (``stop``,
#: ``motors_off``, ``estop``), reads and the lease itself need no lease; everything that moves
#: or configures the robot does (and takes the lease when nobody holds it).
OPS: dict[str, Op] = {
    "ping": Op(),
    "snapshot": Op(),
    "read": Op(("device",)),
    "estop": Op(),
    "stop": Op(),
    "motors_off": Op(),
    "take_lease": Op(),
    "release_lease": Op(),
    "motors_on": Op(lease=True),
    "release_estop": Op(lease=True),
    "set_joints": Op(("targets",), ("duration",), lease=True),
    "walk": Op((), ("forward", "turn"), lease=True),
    "set_led": Op(("name", "value"), lease=True),
    "play_sound": Op((), ("rate",), lease=True, blob=True),
    "advance": Op(("dt",), lease=True),
    "configure_camera": Op(("format", "resolution"), lease=True),
    "set_expiry": Op(("seconds",), lease=True),
}


# ---------------------------------------------------------------------------- typed fields


class _Obj:
    """Typed reads from a decoded JSON object; every mismatch is a ProtocolError."""

    def __init__(self, obj: object, what: str) -> None:
        if not isinstance(obj, dict):
            raise ProtocolError(f"{what} must be a JSON object", _JSON_AT)
        if len(obj) > _MAX_ITEMS:
            raise ProtocolError(f"{what} has {len(obj)} keys (cap {_MAX_ITEMS})", _JSON_AT)
        self.obj = obj
        self.what = what

    def _get(self, key: str, kinds: tuple[type, ...], kind_name: str) -> Any:
        if key not in self.obj:
            raise ProtocolError(f"{self.what}: missing {key!r}", _JSON_AT)
        value = self.obj[key]
        # bool is an int in Python; JSON true must not pass for a number (nor 1 for true).
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            raise ProtocolError(f"{self.what}: {key!r} must be {kind_name}", _JSON_AT)
        return value

    def text(self, key: str, pattern: re.Pattern[str] | None = None) -> str:
        value = self._get(key, (str,), "a string")
        if len(value) > _MAX_TEXT or (pattern is not None and not pattern.fullmatch(value)):
            raise ProtocolError(f"{self.what}: {key!r} is not a valid value", _JSON_AT)
        return value

    def choice(self, key: str, choices: tuple[str, ...]) -> str:
        value = self.text(key)
        if value not in choices:
            raise ProtocolError(f"{self.what}: {key!r} must be one of {choices}", _JSON_AT)
        return value

    def flag(self, key: str) -> bool:
        return self._get(key, (bool,), "true or false")

    def number(self, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
        raw = self._get(key, (int, float), "a number")
        try:
            value = float(raw)
        except OverflowError:  # a JSON integer with hundreds of digits
            value = math.inf
        if not lo <= value <= hi:
            raise ProtocolError(f"{self.what}: {key!r} must be in {lo}..{hi}", _JSON_AT)
        return value

    def integer(self, key: str, lo: int, hi: int) -> int:
        value = self._get(key, (int,), "an integer")
        if not lo <= value <= hi:
            raise ProtocolError(f"{self.what}: {key!r} must be in {lo}..{hi}", _JSON_AT)
        return value

    def mapping(self, key: str) -> dict[str, Any]:
        value = self._get(key, (dict,), "an object")
        if len(value) > _MAX_ITEMS:
            raise ProtocolError(f"{self.what}: {key!r} has too many entries", _JSON_AT)
        return value

    def texts(self, key: str) -> tuple[str, ...]:
        value = self._get(key, (list,), "a list of strings")
        if len(value) > _MAX_ITEMS or not all(
            isinstance(v, str) and len(v) <= _MAX_TEXT for v in value
        ):
            raise ProtocolError(f"{self.what}: {key!r} must be a list of strings", _JSON_AT)
        return tuple(value)

    def objects(self, key: str) -> list[_Obj]:
        value = self._get(key, (list,), "a list of objects")
        if len(value) > _MAX_ITEMS:
            raise ProtocolError(f"{self.what}: {key!r} has too many entries", _JSON_AT)
        return [_Obj(v, f"{self.what}.{key}") for v in value]


# ---------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class Hello:
    """Client -> server on connect. ``client`` is a random id the client keeps for its life
    (leases belong to it); ``name`` is for people (logs, ``aibo status``)."""

    client: str
    name: str = ""
    software: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"client": self.client, "name": self.name, "software": self.software}

    @classmethod
    def from_json(cls, o: _Obj) -> Hello:
        return cls(o.text("client", _ID_RE), o.text("name"), o.text("software"))


@dataclass(frozen=True, slots=True)
class StreamInfo:
    """One entry of the stream catalogue: which socket carries it and how."""

    id: int
    name: str
    socket: str  # "streams" or "camera": which PUB port
    encoding: str  # the body layout (LINK.md §5)
    latest_wins: bool  # a subscriber may skip to the newest message (never for audio)
    rate: float  # nominal messages per second (0: on demand, e.g. lockstep)
    fields: tuple[str, ...] = ()  # for vector-like bodies: what each value is

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "name": self.name,
            "socket": self.socket,
            "encoding": self.encoding,
            "latest_wins": self.latest_wins,
            "rate": self.rate,
            "fields": list(self.fields),
        }

    @classmethod
    def from_json(cls, o: _Obj) -> StreamInfo:
        return cls(
            o.integer("id", 1, 255),
            o.text("name", _ID_RE),
            o.choice("socket", ("streams", "camera")),
            o.text("encoding", _ID_RE),
            o.flag("latest_wins"),
            o.number("rate", 0.0, 1e6),
            o.texts("fields"),
        )


@dataclass(frozen=True, slots=True)
class Welcome:
    """Server -> client: the answer to a hello. ``session`` changes whenever the server
    restarts (requests of an old session are refused); ``body`` summarises the server's ERS-7
    body model (its ``digest`` tells whether both sides have the same tables)."""

    session: str
    server: str
    model: str
    body: dict[str, Any]
    streams: tuple[StreamInfo, ...]
    stream_port: int
    camera_port: int
    lockstep: bool
    clock_rate: float
    expiry: float
    heartbeat: float
    lease_timeout: float
    kernel_id: str = ""
    banner: tuple[str, ...] = ()
    url: str = ""
    version: str = f"{MAJOR}.{MINOR}"

    def to_json(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "session": self.session,
            "server": self.server,
            "model": self.model,
            "body": self.body,
            "streams": [s.to_json() for s in self.streams],
            "stream_port": self.stream_port,
            "camera_port": self.camera_port,
            "lockstep": self.lockstep,
            "clock_rate": self.clock_rate,
            "expiry": self.expiry,
            "heartbeat": self.heartbeat,
            "lease_timeout": self.lease_timeout,
            "kernel_id": self.kernel_id,
            "banner": list(self.banner),
            "url": self.url,
        }

    @classmethod
    def from_json(cls, o: _Obj) -> Welcome:
        body = o.mapping("body")
        summary = _Obj(body, "welcome.body")
        summary.text("model")
        summary.text("digest")
        return cls(
            session=o.text("session", _ID_RE),
            server=o.text("server"),
            model=o.text("model"),
            body=body,
            streams=tuple(StreamInfo.from_json(s) for s in o.objects("streams")),
            stream_port=o.integer("stream_port", 1, 65535),
            camera_port=o.integer("camera_port", 1, 65535),
            lockstep=o.flag("lockstep"),
            clock_rate=o.number("clock_rate", 1e-6, 1e6),
            expiry=o.number("expiry", 0.0, 3600.0),
            heartbeat=o.number("heartbeat", 1e-3, 3600.0),
            lease_timeout=o.number("lease_timeout", 1e-3, 3600.0),
            kernel_id=o.text("kernel_id"),
            banner=o.texts("banner"),
            url=o.text("url"),
            version=o.text("version"),
        )


@dataclass(frozen=True, slots=True)
class Refused:
    """Server -> client: the hello (or a request of an unknown session) is not served.
    ``code`` is ``version``, ``malformed``, ``session``, ``auth`` or ``full`` (the server knows
    as many clients as it may); ``reason`` says what to do."""

    code: str
    reason: str
    version: str = f"{MAJOR}.{MINOR}"

    def to_json(self) -> dict[str, Any]:
        return {"code": self.code, "reason": self.reason, "version": self.version}

    @classmethod
    def from_json(cls, o: _Obj) -> Refused:
        return cls(o.choice("code", _REFUSALS), o.text("reason"), o.text("version"))


@dataclass(frozen=True, slots=True)
class Request:
    """Client -> server: one operation of :data:`OPS`. ``timeout`` (s) is how long the client
    waits: a request still queued on the server after that is dropped, never run late."""

    client: str
    session: str
    op: str
    args: dict[str, Any] = field(default_factory=dict)
    timeout: float = 2.0
    blob: bytes = b""

    def to_json(self) -> dict[str, Any]:
        return {
            "client": self.client,
            "session": self.session,
            "op": self.op,
            "args": self.args,
            "timeout": self.timeout,
        }

    @classmethod
    def from_json(cls, o: _Obj, blob: bytes) -> Request:
        name = o.text("op")
        op = OPS.get(name)
        if op is None:
            raise ProtocolError(f"request: unknown op {name[:64]!r}", _JSON_AT)
        args = o.mapping("args")
        missing = [k for k in op.required if k not in args]
        unknown = sorted(set(args) - set(op.required) - set(op.optional))
        if missing or unknown:
            raise ProtocolError(
                f"request {name}: missing {missing} / unknown {unknown[:8]} arguments", _JSON_AT
            )
        if blob and not op.blob:
            raise ProtocolError(f"request {name} carries no binary data", _JSON_AT)
        return cls(
            o.text("client", _ID_RE),
            o.text("session", _ID_RE),
            name,
            args,
            o.number("timeout", 1e-3, 3600.0),
            blob,
        )


@dataclass(frozen=True, slots=True)
class ErrorInfo:
    """Why a request failed: the driver's error class name, its message, and its attributes
    (so the client raises the same error the served robot raised)."""

    type: str
    message: str
    attrs: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"type": self.type, "message": self.message, "attrs": self.attrs}

    @classmethod
    def from_json(cls, o: _Obj) -> ErrorInfo:
        return cls(o.text("type", _ID_RE), o.text("message"), o.mapping("attrs"))


@dataclass(frozen=True, slots=True)
class Reply:
    """Server -> client: the answer to the request whose seq is the envelope's ``ref``."""

    ok: bool
    result: dict[str, Any] = field(default_factory=dict)
    error: ErrorInfo | None = None

    def to_json(self) -> dict[str, Any]:
        if self.ok:
            return {"ok": True, "result": self.result}
        assert self.error is not None
        return {"ok": False, "error": self.error.to_json()}

    @classmethod
    def from_json(cls, o: _Obj) -> Reply:
        if o.flag("ok"):
            return cls(True, o.mapping("result"))
        return cls(False, error=ErrorInfo.from_json(_Obj(o.mapping("error"), "reply.error")))


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Client -> server, every ``heartbeat`` s: this client is alive (a commander that stops
    sending them loses the lease and the robot stops walking)."""

    client: str
    session: str

    def to_json(self) -> dict[str, Any]:
        return {"client": self.client, "session": self.session}

    @classmethod
    def from_json(cls, o: _Obj) -> Heartbeat:
        return cls(o.text("client", _ID_RE), o.text("session", _ID_RE))


@dataclass(frozen=True, slots=True)
class Bye:
    """Client -> server when closing: drop my lease (and stop the walk) now."""

    client: str
    session: str

    def to_json(self) -> dict[str, Any]:
        return {"client": self.client, "session": self.session}

    @classmethod
    def from_json(cls, o: _Obj) -> Bye:
        return cls(o.text("client", _ID_RE), o.text("session", _ID_RE))


@dataclass(frozen=True, slots=True)
class Status:
    """Server -> client, the answer to a heartbeat: the served robot's state as this client
    sees it (``lease``: ``you``, ``other`` or ``free``; ``holder``: the commander's name)."""

    session: str
    connected: bool
    estop: bool
    lease: str
    holder: str = ""
    expiry: float = 0.5

    def to_json(self) -> dict[str, Any]:
        return {
            "session": self.session,
            "connected": self.connected,
            "estop": self.estop,
            "lease": self.lease,
            "holder": self.holder,
            "expiry": self.expiry,
        }

    @classmethod
    def from_json(cls, o: _Obj) -> Status:
        return cls(
            o.text("session", _ID_RE),
            o.flag("connected"),
            o.flag("estop"),
            o.choice("lease", _LEASES),
            o.text("holder"),
            o.number("expiry", 0.0, 3600.0),
        )


Control = Hello | Welcome | Refused | Request | Reply | Heartbeat | Bye | Status


# ---------------------------------------------------------------------------- bytes


def encode_control(message: Control) -> bytes:
    """The body bytes of a control message.

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) if it is not strict JSON
    (NaN, infinity) or over the size caps, :class:`~protocols.errors.WrongType` (a ``TypeError``)
    if ``message`` is not a control message or holds a value JSON cannot carry.
    """
    if not isinstance(message, Control):
        raise packing_error(TypeError("not a control message"), message)
    try:
        text = _ENCODER.encode(message.to_json()).encode("utf-8")
        blob = message.blob if isinstance(message, Request) else b""
        body = _LENGTH.pack(len(text)) + text + blob
    except ValueError as err:  # json's "Out of range float values are not JSON compliant"
        raise BadArgument(f"{type(message).__name__} is not strict JSON: {err}") from None
    except (TypeError, AttributeError) as err:  # a field JSON cannot carry, a blob not bytes
        raise packing_error(err, message) from None
    if len(text) > MAX_JSON:
        raise BadArgument(f"control JSON of {len(text)} bytes is over the {MAX_JSON}-byte cap")
    if len(body) > MAX_BODY:
        raise BadArgument(f"request of {len(body)} bytes is over the {MAX_BODY}-byte cap")
    return body


def _no_constants(name: str) -> float:  # decode_control turns it into a ProtocolError
    raise BadArgument(f"{name} is not strict JSON")


# Made once: json.dumps/loads with options build a new encoder/decoder on every call.
_ENCODER = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False, allow_nan=False)
_DECODER = json.JSONDecoder(parse_constant=_no_constants)


def decode_control(kind: type[Control], body: bytes | memoryview) -> Control:
    """Decode a control body of message class ``kind`` (:class:`ProtocolError` if malformed)."""
    view = memoryview(body)
    if len(view) < _LENGTH.size:
        raise ProtocolError("control body shorter than its 4-byte JSON length", HEADER.size)
    (length,) = _LENGTH.unpack_from(view)
    if length > MAX_JSON:
        raise ProtocolError(f"JSON length {length} is over the {MAX_JSON}-byte cap", HEADER.size)
    if length > len(view) - _LENGTH.size:
        raise ProtocolError(
            f"JSON length {length} but only {len(view) - _LENGTH.size} bytes follow", HEADER.size
        )
    blob = bytes(view[_LENGTH.size + length :])
    if blob and kind is not Request:
        raise ProtocolError(f"{len(blob)} bytes after the JSON", _JSON_AT + length)
    try:
        text = str(view[_LENGTH.size : _LENGTH.size + length], "utf-8")
        obj = _DECODER.decode(text)
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        raise ProtocolError(f"control body is not strict UTF-8 JSON: {err}", _JSON_AT) from None
    what = kind.__name__.lower()
    o = _Obj(obj, what)
    if kind is Request:
        return Request.from_json(o, blob)
    return kind.from_json(o)  # type: ignore[union-attr]
