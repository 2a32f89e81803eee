"""The emulated ERS-7 and its play room: a pure, seeded simulation stepped in robot time.

No sockets, threads or clocks: the URBI server calls :meth:`World.step` (8 ms OPEN-R frames) and
reads sensors, camera and microphones; the same seed and the same calls give the same outputs.
Device names are the URBI names of :mod:`protocols.ers7`; values are SI (radians, metres, m/s^2),
touch pads raw AD units, switches 0/1. :class:`World` is the facade: it steps and delegates to
the body's joints, gait and postures (:mod:`emulator.world.body`) and its sensors
(:mod:`emulator.world.sensing`).

Models (constants in :class:`~emulator.world.config.RoomConfig`):

* Joints move toward their targets at a constant speed: the ERS-7 maximum, or slower when given
  ``speed`` or a ``duration`` (URBI ``time:``). Unloaded joints (``motor off``) stay where they are.
* Walking and turning: speed = max speed x min(1, walk_min_period / period), i.e. a fixed stride per
  step of ``period`` seconds, capped at the maxima of :data:`protocols.ers7.WALK`. The robot
  walks only when standing with its leg motors on, and not while the experimenter holds it. Legs
  follow a trot while it moves (URBI joint readings show the gait); walls and the speaker stop it.
* Postures: ``sit()``/``stand()`` set leg targets reached in about 1 s; sitting lowers the trunk and
  raises the nose (which the camera and accelerometer see).
* Accelerometer (body axes x forward, y left, z up): the reading is gravity minus the trunk's own
  acceleration, so a robot standing still reads about (0, 0, -9.81) and a nose-up robot a negative
  accelX; walking adds the gait's bob and sway.
* Paws are pressed while the leg bears weight: all four standing, the front two sitting, none in
  the swing phase of the trot. Touch pads read small noise unless touched (the experimenter's pat
  or :meth:`World.press`).
* IR distances: rays from the nose (near, far) and the chest, against walls, floor, speaker,
  experimenter and ball, clipped to the ers7 ranges, measured every 48 ms and held in between.
* The ball (see :class:`~emulator.world.room.Room`): a slow, centred approach (closing speed under
  ~0.05 m/s, e.g. ``period`` >= 2 s) captures it between the fore limbs; a fast one knocks it away.
  A captured ball sits 0.17 m ahead of the trunk centre, under the head: with the head level it is
  out of view, with ``neck`` about -0.6 rad and ``headTilt`` about -0.27 rad (Check Ball) it fills
  the lower part of the frame.
* Camera (:mod:`emulator.world.camera`): rendered from the nose along the head axis with the ERS-7
  field of view; dim light is darker, greyer and noisier, so a fixed pink segmentation finds less.
* Microphones (:mod:`emulator.world.audio`): one each side of the head; the ear facing a source
  is louder.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from emulator.errors import ConfigError
from emulator.world.audio import RATE, Listener, Soundscape
from emulator.world.body import SIT, STAND, Body, Pose, number
from emulator.world.camera import Camera, Exposure
from emulator.world.config import RoomConfig
from emulator.world.experimenter import Experimenter
from emulator.world.geometry import quaternion
from emulator.world.room import Room
from emulator.world.sensing import Sensing, ball_xyz
from protocols import ers7
from protocols.errors import BadArgument, UnknownName

__all__ = ["SIT", "STAND", "GroundTruth", "World", "check_light", "check_seed"]

log = logging.getLogger(__name__)

_FRAME_MS = round(ers7.TIMING.frame * 1000)
# The camera's optical frame (x image right, y image down, z along the view, the convention of
# Foxglove's and ROS's camera models) in the camera columns (view, image left, image up).
_OPTICAL = np.array(((0.0, 0.0, 1.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)))


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """Where everything is at robot time ``time_ms``: each frame's origin (m) and rotation (unit
    quaternion ``x, y, z, w``) in the room's frame (:mod:`emulator.world.geometry`: the floor,
    x east, y north, z up). Frames: ``body`` (the trunk centre; x forward, y left, z up),
    ``head`` (the nod joint), ``camera`` (optical: x image right, y image down, z the view),
    ``ball`` (its centre), ``speaker`` (the tone box's centre) and ``experimenter`` (where they
    stand, on the floor). Plain floats: it crosses threads and processes as it is."""

    time_ms: int
    frames: dict[str, tuple[tuple[float, float, float], tuple[float, float, float, float]]]


def check_seed(seed: int) -> int:
    """``seed`` if a World can be seeded with it (an integer >= 0).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it is not.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
    return seed


def check_light(light: str, config: RoomConfig | None = None) -> str:
    """``light`` if it names one of the lighting presets of ``config`` (default: RoomConfig()).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it does not.
    """
    lights = (config if config is not None else RoomConfig()).lights
    if not isinstance(light, str) or light not in lights:
        raise ConfigError(f"unknown light {light!r}; known: {sorted(lights)}")
    return light


class World:
    """One ERS-7 in the play room (see the module docstring).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a bad ``seed`` or
    ``light`` (see :func:`check_seed`, :func:`check_light`). Its methods raise
    :class:`~protocols.errors.UnknownName` (a ``KeyError``) for a name that is not a device of the
    right kind, and :class:`~protocols.errors.BadArgument` (a ``ValueError``) for a bad value.
    """

    def __init__(
        self, seed: int = 0, light: str = "bright", config: RoomConfig | None = None
    ) -> None:
        self.config = cfg = config if config is not None else RoomConfig()
        root = np.random.default_rng(check_seed(seed))
        # Independent streams, so that reading the camera more or less often leaves physics alone.
        physics, people, camera, audio, sensors = root.spawn(5)
        self.room = Room(cfg, physics)
        self._sound = Soundscape(cfg, audio)
        self._camera = Camera(cfg, camera)
        self.experimenter = Experimenter(cfg, people, self._sound)
        self.light = light  # validated by the property setter

        self._time_ms = 0
        self._events: list[tuple[int, str, str]] = []
        self._after_step: list[Callable[[], None]] = []  # see on_step
        # The joints, gait and posture (which work out the pose), and the sensors reading them.
        self._body = Body(cfg)
        self._sensing = Sensing(cfg, sensors, self._body, self.room, self.experimenter)
        self._leds = {led.name: 0.0 for led in ers7.LEDS}
        self._battery = cfg.battery_start
        left = np.asarray(cfg.ear_offset)
        # The ears (head frame; the right one mirrored) and the loudspeaker (body frame).
        self._ears_and_speaker = (
            left,
            left * np.array([1.0, -1.0, 1.0]),
            np.asarray(cfg.own_speaker_offset),
        )
        # microphone's ears, their axes and the loudspeaker in the room, and the pose they are for
        self._ear_places: tuple[Pose, np.ndarray, np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------------
    # time

    @property
    def time_ms(self) -> int:
        return self._time_ms

    def step(self, dt_ms: int = _FRAME_MS) -> None:
        """Advance robot time by ``dt_ms`` in OPEN-R frames of 8 ms (a remainder is a short one)."""
        if isinstance(dt_ms, bool) or not isinstance(dt_ms, int | np.integer) or dt_ms <= 0:
            raise BadArgument(
                f"dt_ms must be a positive integer number of milliseconds, got {dt_ms!r}"
            )
        remaining = int(dt_ms)
        while remaining > 0:
            frame = min(_FRAME_MS, remaining)
            self._frame(frame / 1000.0)
            self._time_ms += frame
            remaining -= frame
        for listener in tuple(self._after_step):
            listener()

    def on_step(self, listener: Callable[[], None]) -> Callable[[], None]:
        """Call ``listener()`` after every :meth:`step` (a second firmware's servers, sharing
        this world, stream what the step made); returns the function that removes it."""
        self._after_step.append(listener)

        def remove() -> None:
            if listener in self._after_step:
                self._after_step.remove(listener)

        return remove

    def _frame(self, dt: float) -> None:
        cfg, room, body = self.config, self.room, self._body
        t = self._time_ms / 1000.0
        fwd, turn, period = body.step(t, dt, self.experimenter.patting)
        moving = fwd != 0.0 or turn != 0.0

        v_max = cfg.walk_max_forward if fwd >= 0.0 else cfg.walk_max_backward
        old_speed = room.speed
        for name, detail in room.step(t, dt, fwd * v_max, turn * cfg.turn_max):
            self._log(name, detail)
        for name, detail in self.experimenter.step(t, room):
            self._log(name, detail)

        # The trunk's own acceleration (Sensing.motion), from this frame's speeds and gait.
        activity = max(abs(fwd), abs(turn))
        step_rate = 2.0 * math.pi / period if moving else 0.0
        self._sensing.moved(
            room.speed, old_speed, dt, room.turn_rate, activity, body.phase, step_rate
        )
        drain = cfg.battery_idle_drain + cfg.battery_walk_drain * activity
        self._battery = max(self._battery - drain * dt, 0.0)

    def _log(self, name: str, detail: str) -> None:
        self._events.append((self._time_ms, name, detail))
        log.debug("%8d ms %s %s", self._time_ms, name, detail)

    # ------------------------------------------------------------------------------------------
    # actuators

    def set_joint(
        self,
        name: str,
        target_rad: float,
        *,
        duration: float | None = None,
        speed: float | None = None,
    ) -> None:
        """Move a joint toward ``target_rad`` (clamped to its safe range), at its maximum speed, at
        ``speed`` rad/s, or so as to arrive after ``duration`` s; never faster than the maximum."""
        self._body.set_joint(name, target_rad, duration=duration, speed=speed)

    def joint(self, name: str) -> float:
        """Current angle (rad); 0/1 for the ears."""
        return self._body.joint(name)

    def set_load(self, name: str, on: bool) -> None:
        self._body.set_load(name, on)

    def load(self, name: str) -> bool:
        return self._body.load(name)

    def set_led(self, name: str, value: float) -> None:
        led = ers7.device(name)
        if not isinstance(led, ers7.Led):
            raise UnknownName(f"{name!r} is not an ERS-7 LED")
        value = number(value, name, "value")
        if not math.isfinite(value):
            raise BadArgument(f"{name} value must be finite, got {value!r}")
        value = min(max(value, 0.0), 1.0)
        self._leds[name] = float(value >= 0.5) if led.kind == "biled" else value

    def led(self, name: str) -> float:
        led = ers7.device(name)
        if not isinstance(led, ers7.Led):
            raise UnknownName(f"{name!r} is not an ERS-7 LED")
        return self._leds[name]

    def walk(self, duration: float, *, period: float = 1.0) -> None:
        """Walk for ``|duration|`` s (negative: backwards), one step every ``period`` s."""
        self._body.walk(duration, period, self._time_ms / 1000.0)

    def turn(self, duration: float, *, period: float = 1.0) -> None:
        """Turn in place for ``|duration|`` s; positive is counter-clockwise."""
        self._body.turn(duration, period, self._time_ms / 1000.0)

    def stop_walk(self) -> None:
        self._body.stop_walk()

    def stop_turn(self) -> None:
        self._body.stop_turn()

    def sit(self) -> None:
        self._body.sit()

    def stand(self) -> None:
        self._body.stand()

    def play(self, samples: np.ndarray, rate: int) -> None:
        """Queue int16 samples (mono, or (n, 2) mixed down) on the robot's loudspeaker.

        Raises :class:`~protocols.errors.BadArgument` as :meth:`Soundscape.play` does.
        """
        self._sound.play(self._time_ms * RATE // 1000, samples, rate)

    @property
    def speaker_remaining(self) -> float:
        """Seconds of sound still queued on the robot's loudspeaker."""
        return self._sound.speaker_remaining(self._time_ms * RATE // 1000)

    def press(self, name: str, duration: float, value: float | None = None) -> None:
        """Emulator-only: a hand on a touch pad or switch for ``duration`` s. ``value`` defaults to
        a firm touch (well above Sony's on-threshold) or 1 for switches."""
        self._sensing.press(name, duration, value, self._time_ms)

    # ------------------------------------------------------------------------------------------
    # sensors

    def sensor(self, name: str) -> float:
        """One sensor or switch reading (see the module docstring for units)."""
        return self._sensing.sensor(name, self._time_ms)

    def read_many(self, names: tuple[str, ...]) -> list[float]:
        """Joint angles and sensor readings by name, exactly as :meth:`joint` and
        :meth:`sensor` give them one by one, from one look at each (a driver's sensor loop reads
        34 every cycle)."""
        return self._sensing.read_many(names, self._time_ms)

    def sensors(self) -> dict[str, float]:
        """All sensor and switch readings at the current robot time (one consistent snapshot)."""
        return dict(self._sensing.readings(self._time_ms))

    @property
    def battery(self) -> float:
        return self._battery

    def camera(
        self, width: int = ers7.CAMERA.width, height: int = ers7.CAMERA.height
    ) -> np.ndarray:
        """A fresh (height, width, 3) uint8 BGR frame from the head camera: :meth:`develop` of
        :meth:`expose`."""
        return self._camera.develop(self.expose(width, height))

    def expose(self, width: int = ers7.CAMERA.width, height: int = ers7.CAMERA.height) -> Exposure:
        """Take a head-camera frame now without rendering it (its noise is drawn now, as
        :meth:`camera` draws it): :meth:`develop` makes its pixels, later or never. Raises
        :class:`~protocols.errors.BadArgument` for a size that is not two integers in range."""
        for v in (width, height):
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise BadArgument(f"camera size must be integers, got {width!r}x{height!r}")
        origin, rotation = self._pose()[2]
        return self._camera.expose(
            origin, rotation, self._ball_xyz(), self._light, int(width), int(height)
        )

    def develop(self, shot: Exposure) -> np.ndarray:
        """The (height, width, 3) uint8 BGR frame of an :meth:`expose` (a new array), the pixels
        :meth:`camera` would have returned when it was taken."""
        return self._camera.develop(shot)

    def microphone(self) -> np.ndarray:
        """The latest 32 ms of sound, (512, 2) int16 (left, right), ending at :attr:`time_ms`."""
        cfg, room = self.config, self.room
        pose = self._pose()
        places = self._ear_places
        if places is None or places[0] is not pose:  # the same pose (object): the same places
            body, (p_head, r_head) = pose[:2]
            left, right, speaker = self._ears_and_speaker
            ears = np.array([p_head + r_head @ left, p_head + r_head @ right])
            side = r_head[:, 1].tolist()  # out of each side of the head
            axes = np.array([side, [-v for v in side]])
            own = body[0] + body[1] @ speaker
            for array in (ears, axes, own):  # kept while the pose is: nobody may change them
                array.setflags(write=False)
            places = self._ear_places = (pose, ears, axes, own)
        _, ears, axes, own = places
        activity = max(abs(room.speed) / cfg.walk_max_forward, abs(room.turn_rate) / cfg.turn_max)
        listener = Listener(ears, axes, own, min(activity, 1.0))
        return self._sound.record(self._time_ms * RATE // 1000, listener)

    # ------------------------------------------------------------------------------------------
    # light, placement and introspection (emulator tests and logs only)

    @property
    def light(self) -> str:
        return self._light

    @light.setter
    def light(self, name: str) -> None:
        self._light = check_light(name, self.config)

    @property
    def robot_pose(self) -> tuple[float, float, float]:
        return (self.room.x, self.room.y, self.room.heading)

    @property
    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The camera's position and rotation (columns: view direction, image left, image up)."""
        return self._pose()[2]

    def ground_truth(self) -> GroundTruth:
        """The robot's, its head's and camera's, the ball's, the speaker's and the
        experimenter's poses now (see :class:`GroundTruth`); for tools that show the room
        (``aibo record``, ``aibo view``), never for a robot's decisions."""
        body, head, camera, _ = self._pose()
        cfg = self.config
        sx, sy = cfg.speaker_position
        ex, ey = cfg.experimenter_position
        still = (0.0, 0.0, 0.0, 1.0)

        def frame(origin: np.ndarray, rotation: np.ndarray) -> tuple:
            x, y, z = (float(v) for v in origin)
            return (x, y, z), quaternion(rotation)

        return GroundTruth(
            self._time_ms,
            {
                "body": frame(*body),
                "head": frame(*head),
                "camera": frame(camera[0], camera[1] @ _OPTICAL),
                "ball": (tuple(float(v) for v in self._ball_xyz()), still),
                "speaker": ((float(sx), float(sy), cfg.speaker_size[2] / 2), still),
                "experimenter": ((float(ex), float(ey), 0.0), still),
            },
        )

    @property
    def ball_position(self) -> tuple[float, float]:
        return (self.room.ball_x, self.room.ball_y)

    @property
    def ball_captured(self) -> bool:
        return self.room.captured

    @property
    def events(self) -> list[tuple[int, str, str]]:
        """Everything notable so far, oldest first: ``(time_ms, name, detail)``. Append-only."""
        return self._events

    def place_robot(self, x: float, y: float, heading: float) -> None:
        """Emulator-only: pick the robot up and put it down here (walls still apply)."""
        self.room.place_robot(x, y, heading)
        self._sensing.forget()
        self._body.forget_pose()

    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        """Emulator-only: put the ball here (releasing it if captured), optionally rolling."""
        self.room.place_ball(x, y, vx, vy)
        self._sensing.forget()
        self._body.forget_pose()

    def _pose(self) -> Pose:
        """Trunk, head and camera frames and the pose they come from (see :meth:`Body.pose`)."""
        return self._body.pose(self.room, self._time_ms)

    def _ball_xyz(self) -> tuple[float, float, float]:
        return ball_xyz(self.room)
