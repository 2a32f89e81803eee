"""What Tekkotsu on the emulated ERS-7 does with the World: sans-I/O, no sockets or clocks.

:class:`TekkotsuRobot` holds the state Tekkotsu's servers share (which behaviours run, the
e-stop, the walk and head commands, the RawCam settings) and turns the World into the packets of
:mod:`protocols.tekkotsu` (every byte is the codec's). The servers (:mod:`.servers`) call it;
:meth:`TekkotsuRobot.after_step` runs after every 32 ms step of the World, whoever steps it.

Facts: ``aibo-remote-interfaces.md`` sections 2.3-2.8b. Choices the reference leaves open are
marked [INF] here and in ``emulator/tekkotsu/__init__.py``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from emulator.world.camera import encode_jpeg
from emulator.world.simulation import World
from protocols import ers7
from protocols.errors import BadArgument, UnknownName
from protocols.tekkotsu import body
from protocols.tekkotsu.commands import (
    HEAD_NOD,
    HEAD_PAN,
    HEAD_TILT,
    WALK_FORWARD,
    WALK_MAX_FORWARD,
    WALK_MAX_TURN,
    WALK_ROTATE,
    WALK_STRAFE,
    WALK_WATCHDOG,
    HeadCommand,
    WalkCommand,
)
from protocols.tekkotsu.image import (
    COMPRESSION_JPEG,
    COMPRESSION_NONE,
    ENCODE_COLOR,
    ENCODE_SINGLE_CHANNEL,
    JPEG_COLOR,
    JPEG_GRAYSCALE,
    RAW_IMAGE,
    Channel,
    ImagePacket,
)
from protocols.tekkotsu.sound import MicFrame
from protocols.tekkotsu.worldstate import LAYOUT_4, WorldState, WorldState2005, layout_for_version

__all__ = [
    "BEHAVIOURS",
    "CAMERA_FRAME_MS",
    "ESTOP",
    "HEAD",
    "MICROPHONE",
    "RAWCAM",
    "SPEAKER",
    "WALK",
    "WORLD_STATE",
    "CamSettings",
    "TekkotsuRobot",
]

log = logging.getLogger(__name__)

# The ControllerGUI's names of the behaviours that own the servers (issue 19, PYRO's !select).
WALK = "Walk Remote Control"
HEAD = "Head Remote Control"
ESTOP = "EStop Remote Control"
WORLD_STATE = "World State Serializer"
RAWCAM = "Raw Cam Server"
MICROPHONE = "Microphone Server"
SPEAKER = "Speaker Server"
#: Behaviour name -> the port-table name (protocols.tekkotsu.ports) of the server it runs.
BEHAVIOURS: dict[str, str] = {
    WALK: "walk",
    HEAD: "head",
    ESTOP: "estop",
    WORLD_STATE: "world_state",
    RAWCAM: "rawcam",
    MICROPHONE: "microphone",
    SPEAKER: "speaker",
}
#: Robot ms between camera frames: the ERS-7's ~30 fps (ers7.CAMERA.fps).
CAMERA_FRAME_MS = 1000.0 / ers7.CAMERA.fps
_MODEL = "ERS-7"
_OPENR_FRAME_MS = round(ers7.TIMING.frame * 1000)
_IR = frozenset(("distanceNear", "distance", "distanceChest"))
_HEAD_JOINTS = {  # NECK {tilt, pan, nod}: Tekkotsu outputs 12..14, by ers7 name
    HEAD_TILT: body.OUTPUT_NAMES[12],
    HEAD_PAN: body.OUTPUT_NAMES[13],
    HEAD_NOD: body.OUTPUT_NAMES[14],
}
_LEDS = frozenset(led.name for led in ers7.LEDS)
_BUTTON_SCALE = {"headSensor": body.HEAD_BUTTON_SCALE} | {
    name: body.BACK_BUTTON_SCALE for name in ("backSensorF", "backSensorM", "backSensorR")
}


@dataclass(slots=True)
class CamSettings:
    """RawCam's settings (``vision.rawcam.*``; the old ``vision.rawcam_interval`` too).

    The shipped Tekkotsu defaults are y_skip 2, uv_skip 3 (one 104x80 colour JPEG); the
    emulator starts at y_skip 1, uv_skip 1 (the camera's 208x160) as issue 19 asks [INF]. A skip
    counts layers down from the top (0 = 416x320, 1 = 208x160 ... 5 = 13x10).
    """

    y_skip: int = 1
    uv_skip: int = 1
    compression: str = "jpeg"  # or "none"
    compress_quality: int = 85
    encoding: str = "color"  # or "grayscale" (one Y channel)
    interval: int = 0  # ms at least between two frames (0: every camera frame)

    def set(self, key: str, value: str) -> None:
        """Apply ``key=value`` (the key without ``vision.rawcam.``).

        Raises :class:`~protocols.errors.UnknownName` for an unknown key and
        :class:`~protocols.errors.BadArgument` for a value it does not take.
        """
        layers = len(ers7.CAMERA.tekkotsu_layers)
        if key in ("y_skip", "uv_skip"):
            setattr(self, key, _int(value, key, 0, layers - 1))
        elif key == "compress_quality":
            self.compress_quality = _int(value, key, 0, 100)
        elif key == "interval":
            self.interval = _int(value, key, 0, 1 << 31)
        elif key == "compression":
            self.compression = _choice(value, key, ("none", "jpeg"))
        elif key == "encoding":
            self.encoding = _choice(value, key, ("color", "grayscale"))
        else:
            raise UnknownName(f"unknown RawCam setting {key!r}")

    def layer(self, skip: int) -> tuple[int, int, int]:
        """(layer index, width, height) of a skip."""
        index = len(ers7.CAMERA.tekkotsu_layers) - 1 - skip
        return (index, *ers7.CAMERA.tekkotsu_layers[index])


def _int(text: str, key: str, low: int, high: int) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise BadArgument(f"{key} must be an integer, got {text!r}") from None
    if not low <= value <= high:
        raise BadArgument(f"{key} must be {low}..{high}, got {value}")
    return value


def _choice(text: str, key: str, choices: tuple[str, ...]) -> str:
    value = text.strip().lower()
    if value not in choices:
        raise BadArgument(f"{key} must be one of {choices}, got {text!r}")
    return value


class TekkotsuRobot:
    """Tekkotsu's side of one emulated ERS-7, over a World (see the module docstring).

    ``layout`` is the WorldState layout the serializer writes (``"4.0"`` or ``"2005"``, see
    :func:`~protocols.tekkotsu.worldstate.layout_for_version`); ``running`` the behaviours
    started at boot (the e-stop starts engaged, as on the robot [INF]).

    Raises :class:`~protocols.errors.BadArgument` for an unknown layout and
    :class:`~protocols.errors.UnknownName` for an unknown behaviour.
    """

    def __init__(self, world: World, *, layout: str = LAYOUT_4, running=()) -> None:
        self.world = world
        self.layout = layout_for_version(layout)
        self.running: set[str] = set()
        for name in running:
            if name not in BEHAVIOURS:
                raise UnknownName(f"no Tekkotsu behaviour {name!r}; see {list(BEHAVIOURS)}")
            self.running.add(name)
        self.estopped = True
        self.cam = CamSettings()
        self.walk_velocity = {WALK_FORWARD: 0.0, WALK_STRAFE: 0.0, WALK_ROTATE: 0.0}
        self.last_walk_ms: int | None = None  # robot time of the last walk command
        self.camera_frames = 0
        self._next_camera_ms = 0.0
        self._last_sent_ms: float | None = None
        self._render: tuple[tuple[int, int, int], np.ndarray] | None = None  # (time, w, h), BGR
        self._names = body.OUTPUT_NAMES[: body.NUM_PID_JOINTS] + tuple(
            n for n in body.OUTPUT_NAMES[body.NUM_PID_JOINTS :] if n not in _LEDS and n != "ABmod"
        )  # the joints (0..17) and the ears (45, 46), read in one look
        self._sensor_names = body.SENSOR_NAMES[:6]  # IR and acceleration; then the power slots

    # -- the robot's clock -------------------------------------------------------------------

    def after_step(self) -> None:
        """After each step of the World: the walk's 3 s watchdog (in robot time)."""
        if self.last_walk_ms is None:
            return
        if self.world.time_ms - self.last_walk_ms >= WALK_WATCHDOG * 1000:
            self.last_walk_ms = None
            if any(self.walk_velocity.values()):
                log.info("walk: no command for %.0f s, the legs stop", WALK_WATCHDOG)
            self.walk_velocity = dict.fromkeys(self.walk_velocity, 0.0)
            self._stop_legs()

    # -- behaviours, e-stop ------------------------------------------------------------------

    def start(self, name: str) -> None:
        self.running.add(name)

    def stop(self, name: str) -> None:
        self.running.discard(name)
        if name == WALK:
            self.walk_velocity = dict.fromkeys(self.walk_velocity, 0.0)
            self.last_walk_ms = None
            self._stop_legs()

    def set_estop(self, stopped: bool) -> bool:
        """Engage (True) or release the e-stop; returns whether its state changed. Engaging it
        stops the legs and holds the head where it is; releasing it resumes the last walk."""
        if stopped == self.estopped:
            return False
        self.estopped = stopped
        if stopped:
            self._stop_legs()
            for joint in _HEAD_JOINTS.values():
                self.world.set_joint(joint, self.world.joint(joint))
        else:
            self._apply_walk()
        return True

    # -- walk and head -----------------------------------------------------------------------

    def walk(self, command: WalkCommand) -> None:
        """A walk command: a velocity (-1..1 of Tekkotsu's maxima) or an option button. Every
        command restarts the watchdog. Strafing is kept but not walked: the World's walk has no
        sideways step [INF]."""
        self.last_walk_ms = self.world.time_ms
        if command.code in self.walk_velocity:
            value = command.value
            if not math.isfinite(value):
                log.warning("walk: ignoring a non-finite %r command", command.code)
            else:
                self.walk_velocity[command.code] = min(max(value, -1.0), 1.0)
        self._apply_walk()

    def _apply_walk(self) -> None:
        if self.estopped or self.last_walk_ms is None:
            return
        world, cfg = self.world, self.world.config
        # The World stops by itself when the watchdog would: walk() and turn() take a duration.
        left = max(WALK_WATCHDOG - (world.time_ms - self.last_walk_ms) / 1000.0, 0.001)
        forward = self.walk_velocity[WALK_FORWARD] * WALK_MAX_FORWARD  # m/s
        rotate = self.walk_velocity[WALK_ROTATE] * WALK_MAX_TURN  # rad/s
        v_max = cfg.walk_max_forward if forward >= 0 else cfg.walk_max_backward
        for speed, top, go, halt in (
            (forward, v_max, world.walk, world.stop_walk),
            (rotate, cfg.turn_max, world.turn, world.stop_turn),
        ):
            fraction = min(abs(speed) / top, 1.0)
            if fraction == 0.0:
                halt()
            else:  # speed = max x min(1, min_period / period)
                go(math.copysign(left, speed), period=cfg.walk_min_period / fraction)

    def _stop_legs(self) -> None:
        self.world.stop_walk()
        self.world.stop_turn()

    def head(self, command: HeadCommand) -> None:
        """A head command: the joint goes to ``|v|`` times its range end on ``v``'s side."""
        if self.estopped or not math.isfinite(command.value):
            return
        joint = _HEAD_JOINTS[command.code]
        value = min(max(command.value, -1.0), 1.0)
        low, high = ers7.joint(joint).limit
        self.world.set_joint(joint, abs(value) * (high if value > 0 else low))

    # -- speaker -----------------------------------------------------------------------------

    def play(self, data: bytes, rate: int, bits: int) -> None:
        """Speaker samples (PCM LE, 8 bit unsigned or 16 bit signed) onto the loudspeaker.

        Raises :class:`~protocols.errors.BadArgument` for another sample size or a rate the
        World refuses.
        """
        if bits == 16:
            samples = np.frombuffer(data[: len(data) // 2 * 2], dtype="<i2").astype(np.int16)
        elif bits == 8:
            samples = ((np.frombuffer(data, dtype=np.uint8).astype(np.int16) - 128) << 8).astype(
                np.int16
            )
        else:
            raise BadArgument(f"speaker frames carry 8 or 16 bit samples, got {bits}")
        if samples.size:
            self.world.play(samples, rate)

    # -- the packets -------------------------------------------------------------------------

    def world_state(self) -> WorldState | WorldState2005:
        """The WorldState packet of the World's current time, in :attr:`layout`. The World has
        no PWM or power model beyond the charge: duties and the other power sensors are 0."""
        world = self.world
        joints = dict(zip(self._names, world.read_many(self._names), strict=True))
        readings = world.sensors()
        outputs = tuple(
            joints[n] if n in joints else 0.0 if n == "ABmod" else world.led(n)
            for n in body.OUTPUT_NAMES
        )
        sensors = (
            *(readings[n] * 1000.0 if n in _IR else readings[n] for n in self._sensor_names),
            *(world.battery, 0.0, 0.0, 0.0, 0.0),  # PowerRemain, then the unmodelled ones
        )
        buttons = tuple(readings[n] / _BUTTON_SCALE.get(n, 1) for n in body.BUTTON_NAMES)
        duties = (0.0,) * body.NUM_PID_JOINTS
        if self.layout == LAYOUT_4:
            frame = world.time_ms // _OPENR_FRAME_MS
            return WorldState(_MODEL, world.time_ms, frame, outputs, sensors, buttons, duties)
        return WorldState2005(
            world.time_ms, outputs[: body.NUM_PID_JOINTS], sensors, buttons, duties
        )

    def mic_frame(self) -> MicFrame:
        """The latest 32 ms of sound: 2048 bytes of 16 kHz 16 bit stereo (left, right)."""
        mic = ers7.MICROPHONE
        data = np.asarray(self.world.microphone(), dtype="<i2").tobytes()
        return MicFrame(mic.rate, mic.bits, mic.channels == 2, data)

    def camera_due(self) -> bool:
        """Whether a RawCam frame is due at the World's time: the camera's ~30 fps, no sooner
        than ``interval`` ms after the last frame sent. Counts it as taken when due."""
        now = self.world.time_ms
        if now < self._next_camera_ms:
            return False
        while self._next_camera_ms <= now:  # keep the camera's own schedule, not the cycle's
            self._next_camera_ms += CAMERA_FRAME_MS
        last = self._last_sent_ms
        if self.cam.interval and last is not None and now - last < self.cam.interval:
            return False
        self._last_sent_ms = now
        return True

    def image(self) -> ImagePacket:
        """A RawCam packet of the camera at the World's time, in the current settings; the
        header's size is the larger transmitted layer's (2.8b)."""
        cam, world = self.cam, self.world
        self.camera_frames += 1
        y_layer, yw, yh = cam.layer(cam.y_skip)
        uv_layer, uw, uh = cam.layer(cam.uv_skip)
        jpeg = cam.compression == "jpeg"
        compression = COMPRESSION_JPEG if jpeg else COMPRESSION_NONE
        stamp = (world.time_ms, self.camera_frames)
        if cam.encoding == "grayscale":
            y = self._ycrcb(yw, yh, yw, yh)[:, :, 0]
            channel = self._plane(y, y_layer, 0, jpeg)
            return ImagePacket(ENCODE_SINGLE_CHANNEL, compression, yw, yh, *stamp, (channel,))
        if jpeg and 0 <= cam.uv_skip - cam.y_skip <= 1:
            # One colour JPEG at the Y layer: U and V come from it (the stock 104x80 case).
            data = encode_jpeg(self._bgr(yw, yh), cam.compress_quality)
            channel = Channel(yw, yh, y_layer, 0, JPEG_COLOR, data)
            return ImagePacket(ENCODE_COLOR, compression, yw, yh, *stamp, (channel,))
        width, height = max(yw, uw), max(yh, uh)
        ycrcb_y, ycrcb_uv = self._ycrcb(yw, yh, width, height), self._ycrcb(uw, uh, width, height)
        channels = (
            self._plane(ycrcb_y[:, :, 0], y_layer, 0, jpeg),
            self._plane(ycrcb_uv[:, :, 2], uv_layer, 1, jpeg),  # U = Cb [INF]
            self._plane(ycrcb_uv[:, :, 1], uv_layer, 2, jpeg),  # V = Cr
        )
        return ImagePacket(ENCODE_COLOR, compression, width, height, *stamp, channels)

    def _plane(self, plane: np.ndarray, layer: int, channel_id: int, jpeg: bool) -> Channel:
        height, width = plane.shape
        if not jpeg:
            return Channel(width, height, layer, channel_id, RAW_IMAGE, plane.tobytes())
        quality = [cv2.IMWRITE_JPEG_QUALITY, self.cam.compress_quality]
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(plane), quality)
        if not ok:  # pragma: no cover - OpenCV fails only on invalid input
            raise RuntimeError("OpenCV failed to encode a camera channel")
        return Channel(width, height, layer, channel_id, JPEG_GRAYSCALE, buf.tobytes())

    def _bgr(self, width: int, height: int) -> np.ndarray:
        """The camera frame at this size, rendered once per robot time."""
        key = (self.world.time_ms, width, height)
        if self._render is None or self._render[0] != key:
            self._render = (key, self.world.camera(width, height))
        return self._render[1]

    def _ycrcb(self, width: int, height: int, full_w: int, full_h: int) -> np.ndarray:
        """A layer as YCrCb in Tekkotsu's full range (``ers7.TEKKOTSU_YCBCR``, OpenCV's JPEG
        formula): the frame rendered at the larger layer, smaller ones scaled down from it (one
        picture per packet, as the filter bank makes its layers)."""
        bgr = self._bgr(full_w, full_h)
        if (width, height) != (full_w, full_h):
            bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
