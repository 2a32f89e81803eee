"""The emulated ERS-7 and its play room: a pure, seeded simulation stepped in robot time.

No sockets, threads or clocks: the URBI server calls :meth:`World.step` (8 ms OPEN-R frames) and
reads sensors, camera and microphones; the same seed and the same calls give the same outputs.
Device names are the URBI names of :mod:`protocols.ers7`; values are SI (radians, metres, m/s^2),
touch pads raw AD units, switches 0/1.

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
import struct

import numpy as np

from emulator.errors import ConfigError
from emulator.world.audio import RATE, Listener, Soundscape
from emulator.world.camera import Camera
from emulator.world.config import RoomConfig
from emulator.world.experimenter import Experimenter
from emulator.world.geometry import body_frame, cast, head_frame, rot_pitch
from emulator.world.room import Room
from protocols import ers7
from protocols.errors import BadArgument, UnknownName, WrongType

__all__ = ["SIT", "STAND", "World", "check_light", "check_seed"]

log = logging.getLogger(__name__)

_MOTORS = tuple(j for j in ers7.JOINTS if j.kind == "motor")
_EARS = tuple(j.name for j in ers7.JOINTS if j.kind == "bimotor")
_INDEX = {j.name: i for i, j in enumerate(_MOTORS)}
_LEGS = ("LF", "RF", "LH", "RH")

#: Leg postures (URBI sign convention: J1 mirrored between left and right legs).
STAND: dict[str, float] = {
    **{
        f"leg{leg}1": s * a
        for leg, s, a in (("LF", 1, 0.10), ("RF", -1, 0.10), ("LH", 1, -0.35), ("RH", -1, -0.35))
    },
    **{f"leg{leg}2": 0.15 for leg in _LEGS},
    **{"legLF3": 0.55, "legRF3": 0.55, "legLH3": 0.95, "legRH3": 0.95},
}
SIT: dict[str, float] = {
    **{
        f"leg{leg}1": s * a
        for leg, s, a in (("LF", 1, 0.55), ("RF", -1, 0.55), ("LH", 1, -1.25), ("RH", -1, -1.25))
    },
    **{f"leg{leg}2": 0.15 for leg in _LEGS},
    **{"legLF3": 0.25, "legRF3": 0.25, "legLH3": 1.95, "legRH3": 1.95},
}
_POSTURE_TIME = 1.0  # s to reach a posture
_G = 9.80665
_FRAME_MS = round(ers7.TIMING.frame * 1000)

# Trot (CMPack walk.prm): LF+RH swing together, RF+LH half a period later.
_GAIT_OFFSET = np.array([0.0, 0.5, 0.5, 0.0])
_SIDES = (1.0, -1.0, 1.0, -1.0)  # left +1, also the J1 mirror sign
_J1 = np.array([_INDEX[f"leg{leg}1"] for leg in _LEGS])
_J3 = np.array([_INDEX[f"leg{leg}3"] for leg in _LEGS])
_J1_J3 = np.concatenate([_J1, _J3])
_LEG_JOINTS = np.array([_INDEX[f"leg{leg}{k}"] for leg in _LEGS for k in (1, 2, 3)])
_IS_LEG = np.isin(np.arange(len(_MOTORS)), _LEG_JOINTS)
_HIND_KNEES = (_INDEX["legLH3"], _INDEX["legRH3"])

_IR = ("distanceNear", "distance", "distanceChest")
_ACCEL = ("accelX", "accelY", "accelZ")
_RANGE = {name: ers7.device(name).range for name in (*_IR, *_ACCEL)}
_PADS = tuple(b for b in ers7.BUTTONS if b.kind == "touch")
_PAWS = tuple(f"paw{leg}" for leg in _LEGS)
_HIND = tuple(leg[1] == "H" for leg in _LEGS)
# Names World.sensor reads (sensors and buttons, and their aliases) -> the device's own name.
_READABLE = {
    name: ers7.device(name).name
    for name in (*(d.name for d in (*ers7.SENSORS, *ers7.BUTTONS)), "distanceFar")
}
# The IR sensors measure every ~50 ms (head) and ~40 ms (chest) (reference §3.1); between
# measurements they hold their value.
_IR_PERIOD_MS = 48
_Frame = tuple[np.ndarray, np.ndarray]  # origin, rotation (columns = the frame's axes)
_MOTOR, _EAR, _SENSOR = object(), object(), object()  # World.read_many's sources
_READ_PLANS_MAX = 64  # name lists whose plans World.read_many remembers
_POSE = struct.Struct("8d")  # World._pose: the floats the frames are made of
_BALL = struct.Struct("3d")


def _number(value: float, *what: str) -> float:
    """``float(value)``, or the hierarchy's error naming ``what`` for what is not a number."""
    try:
        return float(value)
    except TypeError:
        raise WrongType(f"{' '.join(what)} must be a number, got {value!r}") from None
    except ValueError:  # a string that is not a number
        raise BadArgument(f"{' '.join(what)} must be a number, got {value!r}") from None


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
    """One ERS-7 in the play room. See the module docstring and ``notes/world_api.md``.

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
        self._sensor_rng = sensors
        self.room = Room(cfg, physics)
        self._sound = Soundscape(cfg, audio)
        self._camera = Camera(cfg, camera)
        self.experimenter = Experimenter(cfg, people, self._sound)
        self.light = light  # validated by the property setter

        self._time_ms = 0
        self._events: list[tuple[int, str, str]] = []
        self._angle = np.array([j.clamp(0.0) for j in _MOTORS])
        for name, value in STAND.items():
            self._angle[_INDEX[name]] = value
        self._target = self._angle.copy()
        self._blend = self._posture_blend()  # kept up to date as the joints move
        self._speed = np.array([j.max_speed for j in _MOTORS])
        self._max_speed = self._speed.copy()
        self._lo = np.array([j.limit[0] for j in _MOTORS])
        self._hi = np.array([j.limit[1] for j in _MOTORS])
        self._load = np.ones(len(_MOTORS), dtype=bool)
        self._legs_loaded = True  # every leg motor on: the robot can walk
        self._ears = dict.fromkeys(_EARS, 0.0)
        self._leds = {led.name: 0.0 for led in ers7.LEDS}
        self._battery = cfg.battery_start
        self._walk: tuple[float, float, float] | None = None  # (until s, +1/-1, period s)
        self._turn: tuple[float, float, float] | None = None
        self._phase = 0.0  # gait phase, cycles
        self._drive = (0.0, 0.0)  # commanded (forward, turn) fractions of the maxima this frame
        self._swing = np.zeros(4, dtype=bool)
        self._gait_was_on = False
        self._settled = False  # every joint at its target (or unloaded), no gait: nothing to step
        # _move_joints' per-frame step limits, ((dt, walking), limit, -limit), until a joint's
        # speed changes; the trot's ((forward, turn), hip amplitudes, knee lift) for one command.
        self._limits: tuple[tuple[float, bool], np.ndarray, np.ndarray] | None = None
        self._trot: tuple[tuple[float, float], np.ndarray, float] | None = None
        self._accel_motion = (0.0, 0.0, 0.0)  # the trunk's own acceleration, body axes
        self._presses: dict[str, tuple[float, float]] = {}  # name -> (until s, value)
        self._snapshot: tuple[int, dict[str, float]] | None = None
        self._read_plans: dict[tuple[str, ...], tuple[tuple[object, int | str], ...]] = {}
        self._ir_cache: tuple[int, dict[str, float]] | None = None  # (measured at ms, values)
        self._pose_cache: tuple[_Frame, _Frame, _Frame, bytes] | None = None  # see _pose
        self._pose_time = -1  # the robot time _pose_cache was last checked at
        self._ir_rays: tuple[bytes, np.ndarray] | None = None  # see _ir_distances
        left = np.asarray(cfg.ear_offset)
        # The ears (head frame; the right one mirrored) and the loudspeaker (body frame).
        self._ears_and_speaker = (
            left,
            left * np.array([1.0, -1.0, 1.0]),
            np.asarray(cfg.own_speaker_offset),
        )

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

    def _frame(self, dt: float) -> None:
        cfg, room = self.config, self.room
        t = self._time_ms / 1000.0
        fwd, turn, period = self._gait(t)
        self._drive = (fwd, turn)
        moving = fwd != 0.0 or turn != 0.0
        if moving:
            self._phase = (self._phase + dt / period) % 1.0
        self._move_joints(dt, moving)

        v_max = cfg.walk_max_forward if fwd >= 0.0 else cfg.walk_max_backward
        old_speed = room.speed
        for name, detail in room.step(t, dt, fwd * v_max, turn * cfg.turn_max):
            self._log(name, detail)
        for name, detail in self.experimenter.step(t, room):
            self._log(name, detail)

        # The trunk's own acceleration: speeding up, turning, and the gait's sway and bob (the bob
        # is walk_bob * sin(2 w), twice per step).
        activity = max(abs(fwd), abs(turn))
        w = 2.0 * math.pi * self._phase
        step_rate = 2.0 * math.pi / period if moving else 0.0
        self._accel_motion = (
            (room.speed - old_speed) / dt,
            room.speed * room.turn_rate + 0.4 * activity * math.sin(w),
            -cfg.walk_bob * activity * (2.0 * step_rate) ** 2 * math.sin(2.0 * w),
        )
        drain = cfg.battery_idle_drain + cfg.battery_walk_drain * activity
        self._battery = max(self._battery - drain * dt, 0.0)

    def _gait(self, t: float) -> tuple[float, float, float]:
        """Commanded (forward, turn) as signed fractions of the maxima, and the step period.
        Expires finished commands; zero unless standing with leg motors on and not held."""
        if self._walk is not None and t >= self._walk[0]:
            self._walk = None
        if self._turn is not None and t >= self._turn[0]:
            self._turn = None
        standing = self._blend < 0.2 and self._legs_loaded
        if not standing or self.experimenter.patting(t):
            return 0.0, 0.0, 1.0
        drive = []
        for command in (self._walk, self._turn):
            if command is None:
                drive.append(0.0)
            else:
                _, direction, period = command
                drive.append(direction * min(1.0, self.config.walk_min_period / period))
        period = (self._walk or self._turn or (0.0, 0.0, 1.0))[2]
        return drive[0], drive[1], period

    def _move_joints(self, dt: float, moving: bool) -> None:
        # Runs every 8 ms frame: numpy calls on 18 joints cost more than their maths, so as few as
        # can be (np.minimum/np.maximum rather than np.clip, whose Python wrapper costs more).
        target = self._target
        if moving:
            # The trot overrides the leg targets while the robot walks or turns.
            fwd, turn = self._drive
            shape = self._trot
            if shape is None or shape[0] != self._drive:  # the same for a whole walk or turn
                # Per leg: the hip (J1) swings side * stride * sin, the knee (J3) lifts while cos
                # is > 0.
                hip = [side * (0.3 * min(max(fwd - side * turn, -1.0), 1.0)) for side in _SIDES]
                shape = self._trot = (self._drive, np.array(hip), 0.35 * max(abs(fwd), abs(turn)))
            _, hip, knee = shape
            cycle = 2.0 * math.pi * (self._phase + _GAIT_OFFSET)
            lift = np.cos(cycle)
            target = target.copy()
            target[_J1_J3] += np.concatenate([hip * np.sin(cycle), knee * np.maximum(lift, 0.0)])
            np.minimum(np.maximum(target, self._lo, out=target), self._hi, out=target)
            self._swing = lift > 0.2
        elif self._gait_was_on:
            # The gait just ended: the legs go back to their targets at full speed.
            self._speed[_LEG_JOINTS] = self._max_speed[_LEG_JOINTS]
            self._limits = None
            self._swing[:] = False
            self._settled = False
        elif self._settled:
            return  # every joint at its target or unloaded: nothing to step (most frames)
        self._gait_was_on = moving
        limits = self._limits
        if limits is None or limits[0] != (dt, moving):  # kept until a joint's speed changes
            # Walking, the legs move at full speed.
            speed = np.where(_IS_LEG, self._max_speed, self._speed) if moving else self._speed
            limit = speed * dt
            limits = self._limits = ((dt, moving), limit, -limit)
        _, limit, neg_limit = limits
        delta = np.subtract(target, self._angle)
        np.minimum(np.maximum(delta, neg_limit, out=delta), limit, out=delta)
        delta *= self._load
        self._angle += delta
        self._blend = self._posture_blend()
        self._settled = not moving and not np.count_nonzero(delta)

    def _posture_blend(self) -> float:
        """0 standing .. 1 sitting, from the hind knees (see ``_blend``)."""
        # (Python floats: the same sums as numpy's scalars, at a fraction of their cost.)
        knee = 0.5 * (float(self._angle[_HIND_KNEES[0]]) + float(self._angle[_HIND_KNEES[1]]))
        return min(max((knee - STAND["legLH3"]) / (SIT["legLH3"] - STAND["legLH3"]), 0.0), 1.0)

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
        joint = ers7.joint(name)
        target = _number(target_rad, name, "target")
        if not math.isfinite(target):
            raise BadArgument(f"{name} target must be finite, got {target_rad!r}")
        if duration is not None and speed is not None:
            raise BadArgument("give either duration or speed, not both")
        if joint.kind == "bimotor":
            self._ears[name] = 1.0 if target >= 0.5 else 0.0
            return
        i = _INDEX[name]
        target = joint.clamp(target)
        max_speed = self._max_speed[i]
        if duration is not None:
            duration = _number(duration, "duration")
            if not 0.0 <= duration < math.inf:
                raise BadArgument(
                    f"duration must be a finite number of seconds >= 0, got {duration!r}"
                )
            distance = abs(target - self._angle[i])
            rate = (
                max_speed
                if duration == 0.0 or distance == 0.0
                else min(distance / duration, max_speed)
            )
        elif speed is not None:
            rate = _number(speed, "speed")
            if not rate > 0.0:
                raise BadArgument(f"speed must be > 0 rad/s, got {speed!r}")
            rate = min(rate, max_speed)
        else:
            rate = max_speed
        self._target[i] = target
        self._speed[i] = rate
        self._limits = None
        self._settled = False

    def joint(self, name: str) -> float:
        """Current angle (rad); 0/1 for the ears."""
        i = _INDEX.get(name)  # a motor: the usual case, without the lookups below
        if i is not None:
            return float(self._angle[i])
        joint = ers7.joint(name)
        if joint.kind == "bimotor":
            return self._ears[name]
        return float(self._angle[_INDEX[name]])

    def set_load(self, name: str, on: bool) -> None:
        joint = ers7.joint(name)
        if joint.kind == "motor":
            self._load[_INDEX[name]] = bool(on)
            self._legs_loaded = bool(self._load[_LEG_JOINTS].all())
            self._settled = False

    def load(self, name: str) -> bool:
        joint = ers7.joint(name)
        return bool(self._load[_INDEX[name]]) if joint.kind == "motor" else True

    def set_led(self, name: str, value: float) -> None:
        led = ers7.device(name)
        if not isinstance(led, ers7.Led):
            raise UnknownName(f"{name!r} is not an ERS-7 LED")
        value = _number(value, name, "value")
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
        self._walk = self._gait_command(duration, period)
        if self._walk is not None:
            self._stand_targets()

    def turn(self, duration: float, *, period: float = 1.0) -> None:
        """Turn in place for ``|duration|`` s; positive is counter-clockwise."""
        self._turn = self._gait_command(duration, period)
        if self._turn is not None:
            self._stand_targets()

    def stop_walk(self) -> None:
        self._walk = None

    def stop_turn(self) -> None:
        self._turn = None

    def sit(self) -> None:
        self._walk = self._turn = None
        self._posture(SIT)

    def stand(self) -> None:
        self._posture(STAND)

    def _gait_command(self, duration: float, period: float) -> tuple[float, float, float] | None:
        duration, period = _number(duration, "duration"), _number(period, "period")
        if math.isnan(duration):
            raise BadArgument("walk/turn duration must be a number of seconds, got NaN")
        if not (period > 0.0 and math.isfinite(period)):
            raise BadArgument(f"period must be a positive number of seconds, got {period!r}")
        if duration == 0.0:
            return None
        return (self._time_ms / 1000.0 + abs(duration), math.copysign(1.0, duration), period)

    def _stand_targets(self) -> None:
        if self._target[_INDEX["legLH3"]] != STAND["legLH3"]:
            self._posture(STAND)

    def _posture(self, posture: dict[str, float]) -> None:
        for name, value in posture.items():
            self.set_joint(name, value, duration=_POSTURE_TIME)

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
        button = ers7.device(name)
        if not isinstance(button, ers7.Button):
            raise UnknownName(f"{name!r} is not an ERS-7 touch sensor or switch")
        duration = _number(duration, "duration")
        if not 0.0 <= duration < math.inf:
            raise BadArgument(f"duration must be a finite number of seconds >= 0, got {duration!r}")
        if value is None:
            firm = min(button.on_threshold + 15.0, button.wire_range[1])
            value = 1.0 if button.kind == "switch" else firm
        lo, hi = button.wire_range
        if not lo <= _number(value, name, "value") <= hi:
            raise BadArgument(f"{name} reads {lo}..{hi}, got {value!r}")
        self._presses[name] = (self._time_ms / 1000.0 + duration, float(value))
        self._snapshot = None

    # ------------------------------------------------------------------------------------------
    # sensors

    def sensor(self, name: str) -> float:
        """One sensor or switch reading (see the module docstring for units)."""
        known = _READABLE.get(name)
        if known is not None:  # the usual case, without the lookups below
            return self._readings()[known]
        dev = ers7.device(name)
        if isinstance(dev, ers7.Joint):
            raise UnknownName(f"{name!r} is a joint: use World.joint()")
        if isinstance(dev, ers7.Led):
            raise UnknownName(f"{name!r} is an LED: use World.led()")
        return self._readings()[dev.name]

    def read_many(self, names: tuple[str, ...]) -> list[float]:
        """Joint angles and sensor readings by name, exactly as :meth:`joint` and
        :meth:`sensor` give them one by one, from one look at each (a driver's sensor loop reads
        34 every cycle)."""
        plan = self._read_plans.get(names)
        if plan is None:
            plan = tuple(self._read_plan(name) for name in names)
            if len(self._read_plans) < _READ_PLANS_MAX:
                self._read_plans[names] = plan
        angles = self._angle.tolist()
        readings = self._readings() if any(kind is _SENSOR for kind, _ in plan) else {}
        ears = self._ears
        return [
            angles[key] if kind is _MOTOR else readings[key] if kind is _SENSOR else ears[key]
            for kind, key in plan
        ]

    def _read_plan(self, name: str) -> tuple[object, int | str]:
        """Where :meth:`read_many` finds ``name``: (_MOTOR, angle index), (_EAR, name) or
        (_SENSOR, the reading's key), as :meth:`joint` and :meth:`sensor` look it up."""
        if name in _INDEX:
            return _MOTOR, _INDEX[name]
        if name in self._ears:
            return _EAR, name
        known = _READABLE.get(name)
        if known is None:
            self.sensor(name)  # raises the error a single read raises
            known = ers7.device(name).name
        return _SENSOR, known

    def sensors(self) -> dict[str, float]:
        """All sensor and switch readings at the current robot time (one consistent snapshot)."""
        return dict(self._readings())

    def _readings(self) -> dict[str, float]:
        """This robot time's snapshot (not a copy: callers must not change it)."""
        if self._snapshot is None or self._snapshot[0] != self._time_ms:
            self._snapshot = (self._time_ms, self._read_sensors())
        return self._snapshot[1]

    def _read_sensors(self) -> dict[str, float]:
        body = self._frames()[0]
        rng = self._sensor_rng
        if self._ir_cache is None or self._time_ms - self._ir_cache[0] >= _IR_PERIOD_MS:
            self._ir_cache = (self._time_ms, self._ir(rng))
        return {**self._ir_cache[1], **self._accelerometer(body, rng), **self._buttons(rng)}

    def _ir(self, rng: np.random.Generator) -> dict[str, float]:
        """Near and far IR from the nose along the camera axis, and the chest IR (forward, down),
        with noise."""
        dist = self._ir_distances()
        scale, offset = rng.normal(size=(2, 3)).tolist()
        out = {}
        for name, d, n0, n1 in zip(_IR, dist.tolist(), scale, offset, strict=True):
            lo, hi = _RANGE[name]
            d = d * (1.0 + 0.01 * n0) + 0.002 * n1
            out[name] = min(max(d, lo), hi)  # nothing in range reads the maximum
        return out

    def _ir_distances(self) -> np.ndarray:
        """What the three IR rays meet first, cast anew only when the pose or the ball moved."""
        (p_body, r_body), _, (nose, r_head), pose = self._pose()
        key = pose + _BALL.pack(*self._ball_xyz())
        if self._ir_rays is None or self._ir_rays[0] != key:
            cfg = self.config
            chest = p_body + r_body @ np.asarray(cfg.chest_ir_offset)
            chest_dir = r_body @ rot_pitch(cfg.chest_ir_pitch)[:, 0]
            origins = np.array([nose, nose, chest]).T  # rows x, y, z; one column per sensor
            dirs = np.array([r_head[:, 0], r_head[:, 0], chest_dir]).T
            dist, _ = cast(cfg, self._ball_xyz(), tuple(origins), tuple(dirs))
            self._ir_rays = (key, dist)
        return self._ir_rays[1]

    def _accelerometer(self, body: _Frame, rng: np.random.Generator) -> dict[str, float]:
        """Gravity minus the trunk's own acceleration, in body axes, with noise."""
        gravity = body[1].T @ np.array([0.0, 0.0, -_G])
        moving = max(abs(self._drive[0]), abs(self._drive[1]))
        accel = gravity - self._accel_motion + rng.normal(0.0, 0.05 + 0.3 * moving, 3)
        return {
            name: min(max(value, _RANGE[name][0]), _RANGE[name][1])
            for name, value in zip(_ACCEL, accel.tolist(), strict=True)
        }

    def _buttons(self, rng: np.random.Generator) -> dict[str, float]:
        """Paws bear weight unless sitting (hind) or swinging; pads read noise unless touched."""
        t = self._time_ms / 1000.0
        sitting = self._blend >= 0.5
        out = {
            paw: float(not swing and not (sitting and hind))
            for paw, hind, swing in zip(_PAWS, _HIND, self._swing.tolist(), strict=True)
        }
        patting = self.experimenter.patting(t)
        idle = np.abs(rng.normal(0.0, 1.0, len(_PADS))).tolist()
        for k, pad in enumerate(_PADS):
            out[pad.name] = idle[k]
            if patting and pad.name.startswith("back"):
                stroke = 6.0 * math.sin(2.0 * math.pi * 3.0 * t + k)  # three strokes a second
                out[pad.name] = min(pad.on_threshold + 12.0 + stroke, pad.wire_range[1])
        out["chinSensor"] = 0.0
        out["WIFIswitch"] = 1.0  # the wireless LAN switch is on, or we would not be talking
        for name, (until, value) in self._presses.items():
            if t < until:
                out[name] = value
        return out

    @property
    def battery(self) -> float:
        return self._battery

    def camera(
        self, width: int = ers7.CAMERA.width, height: int = ers7.CAMERA.height
    ) -> np.ndarray:
        """A fresh (height, width, 3) uint8 BGR frame from the head camera."""
        for v in (width, height):
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise BadArgument(f"camera size must be integers, got {width!r}x{height!r}")
        origin, rotation = self._pose()[2]
        return self._camera.render(
            origin, rotation, self._ball_xyz(), self._light, int(width), int(height)
        )

    def microphone(self) -> np.ndarray:
        """The latest 32 ms of sound, (512, 2) int16 (left, right), ending at :attr:`time_ms`."""
        cfg, room = self.config, self.room
        body, (p_head, r_head) = self._frames()
        left, right, speaker = self._ears_and_speaker
        ears = np.array([p_head + r_head @ left, p_head + r_head @ right])
        axes = np.array([r_head[:, 1], -r_head[:, 1]])  # out of each side of the head
        own = body[0] + body[1] @ speaker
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
        self._snapshot = self._ir_cache = self._pose_cache = None

    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        """Emulator-only: put the ball here (releasing it if captured), optionally rolling."""
        self.room.place_ball(x, y, vx, vy)
        self._snapshot = self._ir_cache = self._pose_cache = None

    # --- pose

    def _frames(self) -> tuple[_Frame, _Frame]:
        """Trunk and head frames (camera, microphones and sensors share them)."""
        return self._pose()[:2]

    def _pose(self) -> tuple[_Frame, _Frame, _Frame, bytes]:
        """Trunk, head and camera frames and the exact pose they come from (packed floats),
        computed anew only when the pose changes: a robot standing still keeps them."""
        if self._pose_time == self._time_ms and self._pose_cache is not None:
            return self._pose_cache  # only stepping moves the robot (placing it clears this)
        self._pose_time = self._time_ms
        cfg, a, i = self.config, self._angle, _INDEX
        blend = self._blend
        height = cfg.stand_height + (cfg.sit_height - cfg.stand_height) * blend
        bob = max(abs(self._drive[0]), abs(self._drive[1])) * math.sin(4.0 * math.pi * self._phase)
        height += cfg.walk_bob * bob  # the trunk bobs twice per step walking
        room, pitch = self.room, cfg.sit_pitch * blend  # sitting lowers it, nose up
        joints = (a[i["neck"]], a[i["headPan"]], a[i["headTilt"]])
        key = _POSE.pack(room.x, room.y, room.heading, height, pitch, *joints)
        if self._pose_cache is None or self._pose_cache[3] != key:
            body = body_frame(room.x, room.y, room.heading, height, pitch)
            head = head_frame(cfg, body, *joints)
            frames = (body, head, self._camera_frame(head))
            for frame in frames:  # kept for many cycles: nobody may change them in place
                for array in frame:
                    array.setflags(write=False)
            self._pose_cache = (*frames, key)
        return self._pose_cache

    def _camera_frame(self, head: _Frame) -> _Frame:
        """The camera in the nose (also where the head IR sensors are), looking along the head."""
        return head[0] + head[1] @ np.asarray(self.config.camera_offset), head[1]

    def _ball_xyz(self) -> tuple[float, float, float]:
        return (self.room.ball_x, self.room.ball_y, self.config.ball_radius)
