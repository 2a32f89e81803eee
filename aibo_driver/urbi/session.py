"""The URBI client session, sans-I/O: bytes in, typed driver events out, commands as bytes.

What it knows about a real URBI for Aibo 1.0 server (aibo-remote-interfaces.md §1):

* On connect the server sends banner lines tagged ``start`` and then ``*** ID: U<n>`` tagged
  ``ident``; both are skipped (the kernel version is checked, the id kept).
* Unsolicited messages (CLIENT.INI's battery monitor ``[t:power] *** Battery at 87.0 %``) may
  arrive at any time; a battery figure is used, anything else is counted and ignored.
* Replies are matched by the driver's own tags (``drv...``), never by order. Untagged replies
  (``notag``, or the tagless ``[%08d]`` prefix of later kernels) are never ours.
* Sensors, camera and microphone are read by background ``loop``s. Joints and sensors travel as
  one list expression per work cycle when the kernel evaluates lists, else one tag per device.

Time: robot time in seconds is the message prefix (milliseconds) / 1000.
"""

from __future__ import annotations

import functools
import itertools
import logging
import operator
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from aibo_driver.errors import CorruptFrame, InvalidCommand, ProtocolVersionError
from aibo_driver.types import CameraFrame, SensorFrame, cycle_seq
from protocols import ers7
from protocols.errors import ProtocolError
from protocols.urbi import (
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    SystemMessage,
    UrbiDecoder,
    commands,
)

__all__ = [
    "SENSOR_ORDER",
    "AudioData",
    "BannerDone",
    "Battery",
    "CameraFormat",
    "Exposed",
    "Fault",
    "Reply",
    "RobotErrorEvent",
    "Tags",
    "Unsolicited",
    "UrbiSession",
    "WalkPlan",
    "walk_plan",
]

log = logging.getLogger(__name__)

_REQUEST_PREFIX = "drvR"  # requests: drvR1, drvR2... (replies go to the asking connection)
_PER_DEVICE_PREFIX = "drvs"  # fallback sensor tags drvs0..drvsN when lists are unsupported
_WALK_CACHE_MAX = 256
_STATEMENT_CACHE_MAX = 256  # a brain's advances ask for one or two expressions
_STOP_WALK = commands.call("robot.stopwalk") + commands.call("robot.stopturn")


@dataclass(frozen=True, slots=True)
class Tags:
    """The tags the driver puts on one connection's loops and commands.

    URBI tags are global to the kernel (``stop t`` stops ``t`` on every connection), so after
    the banner each tag gets the connection's kernel id as a suffix: a second client (``aibo
    status`` next to a running brain) never stops the first one's streams or motions.
    """

    sensors: str = "drvS"
    camera: str = "drvC"
    audio: str = "drvA"
    battery: str = "drvB"
    joints: str = "drvJ"  # `stop` on it cancels every joint motion this connection started
    walk: str = "drvW"
    misc: str = "drvK"  # LEDs, speaker, motors: errors are counted, replies never awaited

    @classmethod
    def for_connection(cls, kernel_id: str) -> Tags:
        suffix = re.sub(r"[^A-Za-z0-9]", "", kernel_id)[:32]
        if not suffix:
            return cls()
        base = cls()
        return cls(*(f"{getattr(base, f)}_{suffix}" for f in cls.__slots__))

    @property
    def streams(self) -> tuple[str, ...]:
        return (self.sensors, self.camera, self.audio, self.battery)


TOUCH = ("headSensor", "backSensorF", "backSensorM", "backSensorR")
BUTTONS = ("pawLF", "pawLH", "pawRF", "pawRH", "chinSensor", "WIFIswitch")
DISTANCES = ("distanceNear", "distance", "distanceChest")
ACCEL = ("accelX", "accelY", "accelZ")
#: The devices of one sensor frame, in the order the sensor loop reads them.
SENSOR_ORDER: tuple[str, ...] = (*ers7.URBI_JOINT_ORDER, *TOUCH, *BUTTONS, *DISTANCES, *ACCEL)
# A frame's groups of SENSOR_ORDER: each one's slice of the values, its devices' names and SI
# factors, looked up once, so that a frame (31 a second) costs one multiplication a device.
_Group = tuple[slice, tuple[str, ...], tuple[float, ...]]


def _groups(*names: tuple[str, ...]) -> list[_Group]:
    out, start = [], 0
    for group in names:
        factors = tuple(ers7.si_per_wire(n) for n in group)
        out.append((slice(start, start + len(group)), group, factors))
        start += len(group)
    return out


_JOINTS, _TOUCH, _BUTTONS, _DISTANCES, _ACCEL = _groups(
    ers7.URBI_JOINT_ORDER, TOUCH, BUTTONS, DISTANCES, ACCEL
)
_FLOAT_ONLY = {float}
_HALF = 0.5  # a button reads pressed at >= 0.5 (_HALF.__le__(v))

_BATTERY_RE = re.compile(r"Battery at ([0-9.]+) ?%")
_VERSION_RE = re.compile(r"URBI Kernel version (\d+)\.(\d+)")
CameraFormat = str  # "jpeg" | "YCbCr"
_FORMAT_CODE = {name: code for code, name in ers7.CAMERA.formats.items()}


# ------------------------------------------------------------------------------------- events


@dataclass(frozen=True, slots=True)
class BannerDone:
    """The ``ident`` line arrived: the session is ready. ``kernel_id`` is the ``U...`` id."""

    kernel_id: str
    banner: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Reply:
    """A message carrying the tag of a request."""

    tag: str
    message: Message


@dataclass(frozen=True, slots=True)
class AudioData:
    robot_time: float
    samples: np.ndarray  # (n, 2) int16
    rate: int
    received: float


@dataclass(frozen=True, slots=True)
class Exposed:
    """The robot took a camera frame at ``robot_time`` and holds it (``emulator.expose()``, the
    camera loop of a driver that fetches frames): ``emulator.frame(ms)`` sends it."""

    robot_time: float


@dataclass(frozen=True, slots=True)
class Battery:
    level: float  # 0..1


@dataclass(frozen=True, slots=True)
class RobotErrorEvent:
    """An ``!!!`` error on one of the driver's command or stream tags."""

    tag: str
    text: str


@dataclass(frozen=True, slots=True)
class Fault:
    """Bytes or a payload the driver could not use (the decoder has resynchronised)."""

    text: str


@dataclass(frozen=True, slots=True)
class Unsolicited:
    message: Message


Event = (
    BannerDone | Reply | SensorFrame | CameraFrame | Exposed | AudioData | Battery | RobotErrorEvent
    | Fault | Unsolicited
)  # fmt: skip


# ------------------------------------------------------------------------------------ session


class UrbiSession:
    """One URBI connection's protocol state: feed it received bytes, send what it builds."""

    def __init__(self) -> None:
        self._decoder = UrbiDecoder()
        self._request_ids = itertools.count(1)
        self.banner: list[str] = []
        self.kernel_id = ""
        self.tags = Tags()
        self.ready = False
        self.latest_time = 0.0  # robot time of the newest message (s)
        self.per_device = False  # sensors as one tag per device (kernel without lists)
        self._partial: dict[int, float] = {}
        self._partial_time = 0.0
        self.battery: float | None = None
        self.kernel_version: tuple[int, int] | None = None
        self._walks: dict[tuple[WalkPlan, int, str], bytes] = {}  # walk_commands' results
        self._statements: dict[str, bytes] = {}  # request(): an expression's untagged bytes
        self._streams = self._stream_routes()  # rebuilt when the banner renames the tags
        # frames=fetch: the camera loop takes frames (emulator.expose()) and sends none.
        self.fetch_frames = False

    def check_version(self, url: str) -> None:
        """Check the kernel version the banner named.

        Raises :class:`~aibo_driver.errors.ProtocolVersionError` unless the banner names an URBI
        1.x kernel (or none).
        """
        if self.kernel_version is not None and self.kernel_version[0] != 1:
            major, minor = self.kernel_version
            raise ProtocolVersionError(url, f"the banner names kernel {major}.{minor}, not 1.x")

    # ---- input

    def feed(self, data: bytes, received: float) -> list[Event]:
        """Decode ``data`` (any split of the stream) into events; never raises on bad bytes."""
        self._decoder.feed(data)
        events: list[Event] = []
        while True:
            try:
                msg = self._decoder.next_message()
            except ProtocolError as err:  # the decoder has resynchronised already
                events.append(Fault(f"malformed reply: {err}"))
                continue
            if msg is None:
                return events
            if msg.time_ms / 1000.0 > self.latest_time:
                self.latest_time = msg.time_ms / 1000.0
            event = self._dispatch(msg, received)
            if event is not None:
                events.append(event)

    def _dispatch(self, msg: Message, received: float) -> Event | None:
        tag = msg.tag or ""
        streams = self._streams
        if streams[0] is not self.tags:
            streams = self._streams = self._stream_routes()
        route = streams[1].get(tag)
        if route is not None and not isinstance(msg, ErrorMessage):  # the bulk: straight there
            try:
                return route(msg, received)
            except _BadPayload as err:
                return Fault(f"{tag}: {err}")
        if tag == "start" or tag == "ident":
            return self._banner(msg)
        if tag.startswith(_REQUEST_PREFIX):
            return Reply(tag, msg)
        if isinstance(msg, ErrorMessage) and tag.startswith("drv"):
            return RobotErrorEvent(tag, msg.text)
        try:
            tags = self.tags
            if tag == tags.camera:
                return self._camera(msg, received)
            if tag == tags.audio:
                return self._audio(msg, received)
            if tag == tags.sensors:
                return self._sensors(msg, received)
            if tag.startswith(_PER_DEVICE_PREFIX):
                return self._sensor_part(msg, tag, received)
            if tag == tags.battery and isinstance(msg, NumberMessage):
                return self._set_battery(msg.value)
        except _BadPayload as err:
            return Fault(f"{tag}: {err}")
        if isinstance(msg, SystemMessage):
            found = _BATTERY_RE.search(msg.text)
            if found:
                return self._set_battery(float(found.group(1)) / 100.0)
        return Unsolicited(msg)

    def _stream_routes(self) -> tuple[Tags, dict[str, Callable[[Message, float], Event]]]:
        """The handlers of this connection's sensor, camera and audio tags (their messages
        but errors, which are RobotErrorEvents): the tail of :meth:`_dispatch` would reach
        the same handler, as no stream tag is ``start``, ``ident`` or a request's."""
        tags = self.tags
        return tags, {tags.camera: self._camera, tags.audio: self._audio,
                      tags.sensors: self._sensors}

    def _banner(self, msg: Message) -> Event | None:
        text = getattr(msg, "text", None) or str(getattr(msg, "value", ""))
        if msg.tag == "start":
            self.banner.append(text)
            found = _VERSION_RE.search(text)
            if found:
                self.kernel_version = (int(found.group(1)), int(found.group(2)))
            return None
        self.kernel_id = text.split("ID:", 1)[-1].strip()
        self.tags = Tags.for_connection(self.kernel_id)
        self.ready = True
        return BannerDone(self.kernel_id, tuple(self.banner))

    def _set_battery(self, level: float) -> Battery:
        self.battery = min(max(level, 0.0), 1.0)
        return Battery(self.battery)

    def _camera(self, msg: Message, received: float) -> CameraFrame | Exposed:
        if self.fetch_frames and isinstance(msg, NumberMessage):
            return Exposed(msg.value / 1000.0)  # emulator.expose() answers the frame's time
        return self._image(msg, msg.time_ms / 1000.0, received)

    def _image(self, msg: Message, t: float, received: float) -> CameraFrame:
        if not isinstance(msg, ImageMessage) or msg.format not in _FORMAT_CODE:
            raise _BadPayload(f"expected a jpeg or YCbCr image, got {_describe(msg)}")
        if msg.format == "YCbCr" and len(msg.data) != msg.width * msg.height * 3:
            raise _BadPayload(f"YCbCr image of {len(msg.data)} bytes for {msg.width}x{msg.height}")
        # A JPEG starts with SOI and ends with EOI (maybe padded): a cheap check that catches a
        # truncated image whose BIN size swallowed the bytes after it.
        if msg.format == "jpeg" and (
            msg.data[:2] != b"\xff\xd8" or b"\xff\xd9" not in msg.data[-16:]
        ):
            raise _BadPayload("corrupt JPEG (no start or end marker)")
        return CameraFrame(t, cycle_seq(t), msg.width, msg.height, msg.format, msg.data, received)

    @staticmethod
    def frame_request(robot_time: float) -> str:
        """The expression that fetches the frame taken at ``robot_time`` (s) (``frames=fetch``);
        its reply goes to :meth:`fetched_frame`."""
        return f"emulator.frame({round(robot_time * 1000.0)})"

    def fetched_frame(self, msg: Message, robot_time: float, received: float) -> CameraFrame:
        """The frame taken at ``robot_time`` from the reply to :meth:`frame_request` (the reply
        is stamped with the kernel's time, the frame with the time it was taken).

        Raises :class:`~aibo_driver.errors.CorruptFrame` if the reply is not a usable image.
        """
        try:
            return self._image(msg, robot_time, received)
        except _BadPayload as err:
            raise CorruptFrame(f"camera frame at {robot_time:.3f} s: {err}") from None

    def _audio(self, msg: Message, received: float) -> AudioData:
        ok = (
            isinstance(msg, SoundMessage)
            and msg.format == "raw"
            and msg.bits == 16
            and msg.sample_format == 1
            and msg.channels in (1, 2)
            and len(msg.data) % (2 * msg.channels) == 0
        )
        if not ok:
            raise _BadPayload(f"expected raw signed 16-bit sound, got {_describe(msg)}")
        samples = np.frombuffer(msg.data, "<i2").reshape(-1, msg.channels)
        if msg.channels == 1:
            samples = np.repeat(samples, 2, axis=1)
        return AudioData(msg.time_ms / 1000.0, samples, msg.rate, received)

    def _sensors(self, msg: Message, received: float) -> SensorFrame:
        if not isinstance(msg, ListMessage) or len(msg.items) != len(SENSOR_ORDER):
            raise _BadPayload(f"expected a list of {len(SENSOR_ORDER)} numbers: {_describe(msg)}")
        if set(map(type, msg.items)) != _FLOAT_ONLY:  # the list parser gives float, str, tuple
            raise _BadPayload("sensor list holds a non-number")
        return self._frame(msg.time_ms / 1000.0, msg.items, received)

    def _sensor_part(self, msg: Message, tag: str, received: float) -> SensorFrame | None:
        index = tag[len(_PER_DEVICE_PREFIX) :]
        if not index.isdigit() or int(index) >= len(SENSOR_ORDER):
            raise _BadPayload("unknown sensor tag")
        if not isinstance(msg, NumberMessage):
            raise _BadPayload(f"expected a number, got {_describe(msg)}")
        i = int(index)
        if i == 0:
            self._partial = {}
            self._partial_time = msg.time_ms / 1000.0
        self._partial[i] = msg.value
        if i != len(SENSOR_ORDER) - 1:
            return None
        values, self._partial = self._partial, {}
        if len(values) != len(SENSOR_ORDER):
            raise _BadPayload(f"sensor cycle incomplete ({len(values)} of {len(SENSOR_ORDER)})")
        return self._frame(self._partial_time, [values[k] for k in range(len(values))], received)

    def _frame(self, t: float, values, received: float) -> SensorFrame:
        """A frame from the SENSOR_ORDER values (wire units): each as ``ers7.to_si`` gives it."""
        if len(values) != len(SENSOR_ORDER):  # invariant: both callers check the count first
            raise ValueError(f"{len(values)} sensor values, expected {len(SENSOR_ORDER)}")
        return SensorFrame(
            robot_time=t,
            seq=cycle_seq(t),
            joints=_si_dict(_JOINTS, values),
            touch=_si_dict(_TOUCH, values),
            buttons=dict(zip(BUTTONS, map(_HALF.__le__, values[_BUTTONS[0]]), strict=True)),
            distances=_si_dict(_DISTANCES, values),
            accel=tuple(map(operator.mul, values[_ACCEL[0]], _ACCEL[2])),
            battery=self.battery,
            received=received,
        )

    # ---- output

    def request(self, expr: str) -> tuple[str, bytes]:
        """A tagged statement whose reply will come back as a :class:`Reply` with that tag."""
        tag = f"{_REQUEST_PREFIX}{next(self._request_ids)}"
        body = self._statements.get(expr)
        if body is None:  # checked once (CommandError as commands.statement raises it)
            body = commands.statement(expr)
            if len(self._statements) < _STATEMENT_CACHE_MAX:
                self._statements[expr] = body
        # commands.statement(expr, tag) is `tag: ` before the same bytes; our tags are valid
        return tag, tag.encode("ascii") + b": " + body

    def ping(self) -> tuple[str, bytes]:
        tag = f"{_REQUEST_PREFIX}{next(self._request_ids)}"
        return tag, commands.ping(tag)

    def start_sensors(self, lists: bool) -> bytes:
        """The sensor loop: one list per cycle, or (no lists) one tagged read per device."""
        self.per_device = not lists
        reads = [f"{name}.val" for name in SENSOR_ORDER]
        if lists:
            body = f"{self.tags.sensors}: [{', '.join(reads)}]; noop"
        else:
            parts = [f"{_PER_DEVICE_PREFIX}{i}: {r}" for i, r in enumerate(reads)]
            body = "; ".join(parts) + "; noop"
        return commands.loop(self.tags.sensors, body)

    @staticmethod
    def camera_settings(fmt: CameraFormat, resolution: int) -> bytes:
        """Camera format and resolution, then two noops so that they take effect (liburbi's
        syncGetImage does the same).

        Raises :class:`~aibo_driver.errors.InvalidCommand` (a ``ValueError``) for a format other
        than jpeg or YCbCr or a resolution not in ``ers7.CAMERA.resolutions``.
        """
        if fmt not in _FORMAT_CODE or resolution not in ers7.CAMERA.resolutions:
            raise InvalidCommand(
                f"unsupported camera format {fmt!r} / resolution {resolution!r}; use one of "
                f"{sorted(_FORMAT_CODE)} and {sorted(ers7.CAMERA.resolutions)}"
            )
        return b"".join(
            (
                commands.assign("camera.format", _FORMAT_CODE[fmt]),
                commands.assign("camera.resolution", resolution),
                commands.statement("noop"),
                commands.statement("noop"),
            )
        )

    def start_camera_loop(self, fps: float | None = None) -> bytes:
        """One image per work cycle, or ``fps`` images per second (``every``); with
        :attr:`fetch_frames` the loop only takes them (:class:`Exposed` events)."""
        tag = self.tags.camera
        take = "emulator.expose()" if self.fetch_frames else "camera.val"
        if fps is None:
            return commands.loop(tag, f"{tag}: {take}; noop")
        return commands.every(tag, round(1000.0 / fps), f"{tag}: {take}")

    def start_audio(self) -> bytes:
        return commands.loop(self.tags.audio, f"{self.tags.audio}: micro.val; noop")

    def start_battery(self, period_ms: int = 2000) -> bytes:
        return commands.every(self.tags.battery, period_ms, f"{self.tags.battery}: power()")

    def stop_streams(self) -> bytes:
        return b"".join(commands.stop(tag) for tag in self.tags.streams)

    # ---- motion commands (SI values already clamped by safety; wire units made here)

    def walk_commands(self, plan: WalkPlan, duration: float) -> bytes:
        """(Re)start walking/turning for ``duration`` s: the robot stops by itself afterwards.

        motion.u's incremental walk keeps its phase across calls, so stopping and restarting
        does not jerk; a running walk is always stopped first so at most one walk is alive.
        """
        ms = max(1, round(duration * 1000))
        key = (plan, ms, self.tags.walk)  # a brain renews the same walk many times a second
        cached = self._walks.get(key)
        if cached is not None:
            return cached
        out = [self.stop_walk_commands()]
        tag = self.tags.walk
        if plan.walk_dir:
            out.append(commands.assign("robot.walkspeed", round(plan.walk_period * 1000)))
            out.append(commands.call("robot.walk", plan.walk_dir * ms, tag=tag, terminator=","))
        if plan.turn_dir:
            out.append(commands.assign("robot.turnspeed", round(plan.turn_period * 1000)))
            out.append(commands.call("robot.turn", plan.turn_dir * ms, tag=tag, terminator=","))
        if len(self._walks) >= _WALK_CACHE_MAX:
            self._walks.clear()
        self._walks[key] = data = b"".join(out)
        return data

    @staticmethod
    def stop_walk_commands() -> bytes:
        return _STOP_WALK

    def joint_commands(self, targets: dict[str, float], duration: float | None) -> bytes:
        """Joint targets (SI) as background assignments (``,``) in degrees, ``time:`` in ms."""
        time_ms = None if duration is None else max(0, round(duration * 1000))
        return b"".join(
            commands.assign(
                name,
                round(ers7.to_wire(name, value), 4),
                time_ms=time_ms,
                tag=self.tags.joints,
                terminator=",",
            )
            for name, value in targets.items()
        )

    def stop_motion_commands(self) -> bytes:
        """Stop walking, turning and every joint motion this connection started."""
        return self.stop_walk_commands() + commands.stop(self.tags.joints)

    def estop_commands(self) -> bytes:
        """Stop every motion, then cut motor power."""
        return self.stop_motion_commands() + commands.motor(False)

    def motor_commands(self, on: bool) -> bytes:
        return commands.motor(on, tag=self.tags.misc)

    def led_commands(self, name: str, value: float) -> bytes:
        return commands.assign(name, value, tag=self.tags.misc)

    def speaker_commands(self, stereo: np.ndarray, chunk_bytes: int = 15360) -> list[bytes]:
        """(n, 2) int16 at 16 kHz -> uploads of at most liburbi's 15360 bytes each.

        The kernel's receive queue holds 32 KiB, so one big BIN would never fit; the speaker's
        ``queue`` blend plays the chunks one after the other.
        """
        data = np.ascontiguousarray(stereo, dtype="<i2").tobytes()
        step = chunk_bytes - chunk_bytes % 4  # whole stereo frames
        return [
            commands.upload(
                "speaker", data[i : i + step], channels=2, rate=16000, bits=16, tag=self.tags.misc
            )
            for i in range(0, len(data), step)
        ]


# --------------------------------------------------------------------------- motion commands

# motion.u's walk: the speed model (:data:`protocols.ers7.WALK`) maps m/s and rad/s onto step
# periods; this is the one place the driver does so.
MAX_PERIOD = 10.0  # s; slower requests than v_max * min_period / MAX_PERIOD stand still
_PERIOD_STEP = 0.01  # periods are rounded to 10 ms so that tiny speed changes do not restart


@dataclass(frozen=True, slots=True)
class WalkPlan:
    """motion.u settings for one (forward, turn) request: direction -1/0/1 and step period (s)."""

    walk_dir: int
    walk_period: float
    turn_dir: int
    turn_period: float

    @property
    def forward(self) -> float:
        """The forward speed (m/s) this plan realises under the speed model."""
        if not self.walk_dir:
            return 0.0
        walk = ers7.WALK
        return self.walk_dir * walk.max_speed(self.walk_dir) * walk.min_period / self.walk_period

    @property
    def turn(self) -> float:
        """The turn rate (rad/s, counter-clockwise positive) this plan realises."""
        if not self.turn_dir:
            return 0.0
        return self.turn_dir * ers7.WALK.max_turn * ers7.WALK.min_period / self.turn_period


def _period(speed: float, vmax: float) -> tuple[int, float]:
    min_period = ers7.WALK.min_period
    if speed == 0.0:
        return 0, min_period
    period = min_period * vmax / min(abs(speed), vmax)
    period = round(period / _PERIOD_STEP) * _PERIOD_STEP
    if period > MAX_PERIOD:
        return 0, min_period
    return (1 if speed > 0 else -1), max(period, min_period)


@functools.lru_cache(maxsize=256)  # pure; a brain asks for the same few speeds again and again
def walk_plan(forward: float, turn: float) -> WalkPlan:
    """The speed model: forward (m/s, + ahead) and turn (rad/s, + counter-clockwise) -> plan."""
    walk_dir, walk_period = _period(forward, ers7.WALK.max_speed(forward))
    turn_dir, turn_period = _period(turn, ers7.WALK.max_turn)
    return WalkPlan(walk_dir, walk_period, turn_dir, turn_period)


class _BadPayload(Exception):
    pass


def _si_dict(group: _Group, values) -> dict[str, float]:
    """{name: SI value} of one group of a frame's wire values."""
    where, names, factors = group
    return dict(zip(names, map(operator.mul, values[where], factors), strict=True))  # v * f


def _describe(msg: Message) -> str:
    name = type(msg).__name__
    if isinstance(msg, ImageMessage):
        return f"{name}({msg.format} {msg.width}x{msg.height}, {len(msg.data)} bytes)"
    if isinstance(msg, SoundMessage):
        return f"{name}({msg.format} {msg.channels}ch {msg.rate}Hz {msg.bits}bit)"
    text = repr(msg)
    return text if len(text) < 120 else text[:117] + "..."
