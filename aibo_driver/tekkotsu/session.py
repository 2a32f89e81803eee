"""The Tekkotsu client session, sans-I/O: each server's bytes in, the driver's events out, and
commands as bytes. The codecs are :mod:`protocols.tekkotsu`'s; the unit conversions
:mod:`aibo_driver.tekkotsu.units`'.

A Tekkotsu robot has one server per port, so :meth:`TekkotsuSession.feed` is told which stream
the bytes came from. It gives the events the URBI session gives (:class:`SensorFrame`,
:class:`CameraFrame`, :class:`AudioData`, :class:`Battery`, :class:`Fault`,
:class:`BannerDone`) and two of its own that the connection consumes: :class:`GuiReply` (a
ControllerGUI message) and :class:`RobotEStop` (the e-stop server's state).

Time: robot time is WorldState's and RawCam's ``time`` (ms) / 1000. Microphone frames carry no
time: the first is stamped with the newest WorldState time (the robot sends both each cycle,
WorldState first) and each next one a buffer later. In real time, when that count falls more
than ``_MIC_SLACK`` cycles behind the WorldState time (frames a slow link made the robot
drop), it starts again from it, so dropped frames show as an audio gap. In
lockstep nothing is dropped and a long advance delivers its cycles in bursts, so the count
alone is the time.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from aibo_driver.errors import InvalidCommand
from aibo_driver.tekkotsu import units
from aibo_driver.types import CameraFrame, SensorFrame, cycle_seq
from aibo_driver.urbi.session import AudioData, BannerDone, Fault
from protocols import ers7
from protocols.errors import ProtocolError
from protocols.tekkotsu.commands import (
    WALK_FORWARD,
    WALK_ROTATE,
    WALK_STRAFE,
    EStopDecoder,
    EStopRequest,
    EStopState,
    HeadCommand,
    WalkCommand,
    encode_command,
    encode_estop,
)
from protocols.tekkotsu.gui import (
    GuiCommand,
    GuiDecoder,
    Refresh,
    encode_gui,
    select,
    set_value,
)
from protocols.tekkotsu.image import (
    BLANK,
    BLANK_FILL,
    ENCODE_SINGLE_CHANNEL,
    JPEG_COLOR,
    JPEG_GRAYSCALE,
    RAW_IMAGE,
    Channel,
    CloseConnection,
    ImageDecoder,
    ImagePacket,
)
from protocols.tekkotsu.sound import MicDecoder, MicFrame, SpeakerFrame, encode_sound
from protocols.tekkotsu.worldstate import WorldState, WorldState2005, WorldStateDecoder

__all__ = [
    "ADVANCE_KEY",
    "CAMERA",
    "ESTOP",
    "GUI",
    "MICROPHONE",
    "STREAMS",
    "WORLD_STATE",
    "GuiReply",
    "RobotEStop",
    "TekkotsuSession",
]

log = logging.getLogger(__name__)

# The streams (protocols.tekkotsu.ports names) the session decodes.
WORLD_STATE, CAMERA, MICROPHONE, GUI, ESTOP = (
    "world_state", "rawcam", "microphone", "controller_gui", "estop",
)  # fmt: skip
STREAMS = (WORLD_STATE, CAMERA, MICROPHONE, GUI, ESTOP)
#: The emulator-only setting that runs a lockstep emulator's clock (emulator/tekkotsu).
ADVANCE_KEY = "emulator.advance"
_MIC_SLACK = 8  # cycles the counted microphone time may lag WorldState's (real time)
_SPEAKER_SAMPLES = 1024  # per speaker frame: 64 ms of 16 kHz mono
_CYCLE = ers7.TIMING.cycle
# Tekkotsu's full-range levels (ers7.TEKKOTSU_YCBCR) -> URBI's studio range (ers7.URBI_YCBCR)
_STUDIO_Y, _STUDIO_C = (
    np.array([ers7.URBI_YCBCR.from_full(v, v, v)[i] for v in range(256)], np.uint8) for i in (0, 1)
)


@dataclass(frozen=True, slots=True)
class GuiReply:
    """A message from the ControllerGUI (a menu refresh, ``hello``, ``push``...)."""

    message: object


@dataclass(frozen=True, slots=True)
class RobotEStop:
    """The e-stop server's state: ``stopped`` True while the robot holds its motors."""

    stopped: bool


class TekkotsuSession:
    """One connection's protocol state; ``layout`` is the WorldState layout (``"4.0"`` or
    ``"2005"``), ``lockstep`` whether the robot runs only when advanced. Raises
    :class:`~protocols.errors.BadArgument` for another layout."""

    def __init__(self, layout: str = "4.0", lockstep: bool = False) -> None:
        self.lockstep = lockstep
        self._decoders = {
            WORLD_STATE: WorldStateDecoder(layout),
            CAMERA: ImageDecoder(),
            MICROPHONE: MicDecoder(),
            GUI: GuiDecoder(),
            ESTOP: EStopDecoder(),
        }
        self._handlers = {
            WORLD_STATE: self._world_state,
            CAMERA: self._camera,
            MICROPHONE: self._mic,
            GUI: self._gui,
            ESTOP: self._estop,
        }
        self.latest_time = 0.0  # robot time of the newest WorldState (s)
        self.sensor_packets = 0  # WorldState packets decoded (a lockstep advance counts them)
        self.mic_frames = 0
        self.battery: float | None = None
        self.robot_estop: bool | None = None  # None until the e-stop server said
        self.ready = False
        self.menu: Refresh | None = None
        self.packet: WorldState | WorldState2005 | None = None  # the newest WorldState
        self._mic_time: float | None = None

    # ---- input

    def feed(self, stream: str, data: bytes, received: float) -> list[object]:
        """Decode ``data`` (any split) of one stream into events; never raises on bad bytes."""
        decoder, handle = self._decoders[stream], self._handlers[stream]
        decoder.feed(data)
        events: list[object] = []
        while True:
            try:
                message = decoder.next_message()
            except ProtocolError as err:  # the decoder has resynchronised already
                events.append(Fault(f"{stream}: malformed bytes: {err}"))
                continue
            if message is None:
                return events
            try:
                event = handle(message, received)
            except _BadPayload as err:
                event = Fault(f"{stream}: {err}")
            if isinstance(event, list):
                events.extend(event)
            elif event is not None:
                events.append(event)

    def _world_state(self, packet: WorldState | WorldState2005, received: float) -> SensorFrame:
        try:
            joints, touch, switches, distances, accel, battery = units.sensor_values(packet)
        except ValueError as err:
            raise _BadPayload(str(err)) from None
        t = packet.time_ms / 1000.0
        self.latest_time = max(self.latest_time, t)
        self.sensor_packets += 1
        self.packet = packet
        self.battery = battery
        return SensorFrame(
            robot_time=t,
            seq=cycle_seq(t),
            joints=joints,
            touch=touch,
            buttons=switches,
            distances=distances,
            accel=accel,  # type: ignore[arg-type]  # three values, by units' table
            battery=battery,
            received=received,
        )

    def _camera(self, message: object, received: float) -> CameraFrame | None:
        if isinstance(message, CloseConnection):
            log.info("the camera server closes the stream")
            return None
        if not isinstance(message, ImagePacket):
            return None  # "#POS" sensor text: WorldState carries the same
        t = message.time_ms / 1000.0
        channels = message.channels
        if len(channels) == 1 and channels[0].format == JPEG_COLOR:
            c = channels[0]
            if c.data[:2] != b"\xff\xd8" or b"\xff\xd9" not in c.data[-16:]:
                raise _BadPayload("corrupt JPEG (no start or end marker)")
            return CameraFrame(t, cycle_seq(t), c.width, c.height, "jpeg", c.data, received)
        planes = [_plane(c) for c in channels]
        y = planes[0]
        if message.encoding == ENCODE_SINGLE_CHANNEL or len(planes) == 1:
            u = v = np.full_like(y, BLANK_FILL)
        else:
            u, v = (_upsample(p, y.shape) for p in planes[1:3])
        # U = Cb, V = Cr, in Tekkotsu's full range: CameraFrame's raw frames are URBI's studio range
        data = np.stack((_STUDIO_Y[y], _STUDIO_C[u], _STUDIO_C[v]), axis=2).tobytes()
        height, width = y.shape
        return CameraFrame(t, cycle_seq(t), width, height, "YCbCr", data, received)

    def _mic(self, frame: MicFrame, received: float) -> AudioData:
        if frame.bits != 16 or len(frame.data) % (4 if frame.stereo else 2):
            raise _BadPayload(f"expected 16-bit PCM, got {frame.bits} bits, {len(frame.data)} B")
        channels = 2 if frame.stereo else 1
        samples = np.frombuffer(frame.data, "<i2").reshape(-1, channels)
        if channels == 1:
            samples = np.repeat(samples, 2, axis=1)
        now = self.latest_time
        t = self._mic_time
        if t is None or (not self.lockstep and t < now - _MIC_SLACK * _CYCLE):
            t = now
        self._mic_time = t + samples.shape[0] / frame.rate if frame.rate else t + _CYCLE
        self.mic_frames += 1
        return AudioData(t, samples, frame.rate, received)

    def _gui(self, message: object, received: float) -> object:
        if isinstance(message, Refresh) and not self.ready:
            self.ready, self.menu = True, message
            lines = [f"Tekkotsu ControllerGUI menu {message.title!r}"] + [
                f"{item.name}: {' '.join(item.description)}" for item in message.items
            ]
            return [BannerDone("Tekkotsu", tuple(lines)), GuiReply(message)]
        if isinstance(message, Refresh):
            self.menu = message
        return GuiReply(message)

    def _estop(self, state: EStopState, received: float) -> RobotEStop:
        self.robot_estop = state.stopped
        return RobotEStop(state.stopped)

    # ---- output (SI values already clamped by safety; -1..1 made by units)

    @staticmethod
    def walk(f: float, r: float) -> bytes:
        """The walk server's commands for fractions ``f`` (forward) and ``r`` (rotate); strafe
        is always 0. Sending them again is the watchdog's heartbeat."""
        return b"".join(
            encode_command(WalkCommand(code, value))
            for code, value in ((WALK_FORWARD, f), (WALK_STRAFE, 0.0), (WALK_ROTATE, r))
        )

    @staticmethod
    def head(targets: dict[str, float]) -> bytes:
        """Head joint targets (rad) as head-server commands.

        Raises :class:`~aibo_driver.errors.InvalidCommand` if a target is not a head joint.
        """
        return b"".join(
            encode_command(HeadCommand(*units.head_value(name, angle)))
            for name, angle in targets.items()
        )

    @staticmethod
    def estop_request(request: str) -> bytes:
        """``start`` (motors on, e-stop off), ``stop`` (e-stop on) or ``refresh``."""
        return encode_estop(EStopRequest(request))  # type: ignore[arg-type]

    @staticmethod
    def gui(verb: str, argument: str | None = None) -> bytes:
        return encode_gui(GuiCommand(verb, argument))

    @staticmethod
    def start_behaviour(name: str) -> bytes:
        """``!select "-name"``: start a behaviour (not toggle it) by its menu name."""
        return encode_gui(select(f"-{name}"))

    @staticmethod
    def camera_settings(fmt: str, resolution: int, fps: float | None) -> bytes:
        """RawCam settings for ``jpeg`` (one colour JPEG) or ``YCbCr`` (raw Y, U, V planes) at
        URBI's resolution code, ``fps`` frames a second at most (None: every camera frame).

        Raises :class:`~aibo_driver.errors.InvalidCommand` for another format or resolution.
        """
        if fmt not in ("jpeg", "YCbCr"):
            raise InvalidCommand(f"camera format must be jpeg or YCbCr: {fmt!r}")
        skip = units.camera_skip(resolution)
        interval = 0 if fps is None else round(1000.0 / fps)
        settings = (
            ("vision.rawcam.y_skip", skip),
            ("vision.rawcam.uv_skip", skip),
            ("vision.rawcam.encoding", "color"),
            ("vision.rawcam.compression", "jpeg" if fmt == "jpeg" else "none"),
            ("vision.rawcam.interval", interval),
        )
        return b"".join(encode_gui(set_value(key, str(value))) for key, value in settings)

    @staticmethod
    def advance(ms: int) -> bytes:
        """A lockstep emulator's ``!set emulator.advance=MS``."""
        return encode_gui(set_value(ADVANCE_KEY, str(ms)))

    @staticmethod
    def speaker(mono: np.ndarray, rate: int) -> bytes:
        """int16 mono samples as speaker frames (16-bit PCM)."""
        data = np.ascontiguousarray(mono, dtype="<i2").tobytes()
        step = 2 * _SPEAKER_SAMPLES
        return b"".join(
            encode_sound(SpeakerFrame(rate, 16, data[i : i + step]))
            for i in range(0, len(data), step)
        )


class _BadPayload(Exception):
    pass


def _plane(channel: Channel) -> np.ndarray:
    """One image channel as an (h, w) uint8 array."""
    shape = (channel.height, channel.width)
    if channel.format == RAW_IMAGE:
        return np.frombuffer(channel.data, np.uint8).reshape(shape)
    if channel.format == BLANK:
        return np.full(shape, BLANK_FILL, np.uint8)
    if channel.format == JPEG_GRAYSCALE:
        import cv2  # only a grayscale-JPEG stream pays for OpenCV here

        plane = cv2.imdecode(np.frombuffer(channel.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        if plane is None or plane.shape != shape:
            raise _BadPayload(f"a {channel.width}x{channel.height} grayscale JPEG does not decode")
        return plane
    raise _BadPayload(f"a {channel.format} channel is not a camera image")


def _upsample(plane: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A U or V plane at the Y plane's size (a whole number of times smaller, or the same)."""
    if plane.shape == shape:
        return plane
    fy, fx = shape[0] // plane.shape[0], shape[1] // plane.shape[1]
    if (plane.shape[0] * fy, plane.shape[1] * fx) != shape:
        raise _BadPayload(f"a {plane.shape} colour plane for a {shape} image")
    return np.repeat(np.repeat(plane, fy, axis=0), fx, axis=1)
