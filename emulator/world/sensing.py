"""The emulated ERS-7's sensors and switches: IR distances, accelerometer, paws and touch pads.

:class:`Sensing` reads them from the :class:`~emulator.world.body.Body`, the
:class:`~emulator.world.room.Room` and the :class:`~emulator.world.experimenter.Experimenter` as
one snapshot per robot time, with the noise of its own random stream. The models are described in
:mod:`emulator.world.simulation`.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from emulator.world.body import INDEX, LEGS, Body, Frame, number
from emulator.world.config import RoomConfig
from emulator.world.experimenter import Experimenter
from emulator.world.geometry import cast, rot_pitch
from emulator.world.room import Room
from protocols import ers7
from protocols.errors import BadArgument, UnknownName

__all__ = ["Sensing", "ball_xyz"]

_G = 9.80665
_IR = ("distanceNear", "distance", "distanceChest")
_ACCEL = ("accelX", "accelY", "accelZ")
_RANGE = {name: ers7.device(name).range for name in (*_IR, *_ACCEL)}
_PADS = tuple(b for b in ers7.BUTTONS if b.kind == "touch")
_PAWS = tuple(f"paw{leg}" for leg in LEGS)
_HIND = tuple(leg[1] == "H" for leg in LEGS)
# Names Sensing.sensor reads (sensors and buttons, and their aliases) -> the device's own name.
_READABLE = {
    name: ers7.device(name).name
    for name in (*(d.name for d in (*ers7.SENSORS, *ers7.BUTTONS)), "distanceFar")
}
# The IR sensors measure every ~50 ms (head) and ~40 ms (chest) (reference §3.1); between
# measurements they hold their value.
_IR_PERIOD_MS = 48
_MOTOR, _EAR, _SENSOR = object(), object(), object()  # Sensing.read_many's sources
_READ_PLANS_MAX = 64  # name lists whose plans Sensing.read_many remembers
_BALL = struct.Struct("3d")  # with the packed pose, what the IR rays depend on
_GRAVITY = np.array([0.0, 0.0, -_G])  # world frame
_GRAVITY.setflags(write=False)


def ball_xyz(room: Room) -> tuple[float, float, float]:
    """The ball's centre in the room (it rests on the floor)."""
    return (room.ball_x, room.ball_y, room.cfg.ball_radius)


class Sensing:
    """The readings of the sensors and switches, one consistent snapshot per robot time.

    Its methods take the current robot time ``time_ms`` and raise what the
    :class:`~emulator.world.simulation.World` methods of the same names raise. ``motion`` is the
    trunk's own acceleration (body axes), from what the world gives :meth:`moved` every frame.
    """

    def __init__(
        self,
        cfg: RoomConfig,
        rng: np.random.Generator,
        body: Body,
        room: Room,
        experimenter: Experimenter,
    ) -> None:
        self.cfg = cfg
        self._rng = rng
        self._body = body
        self._room = room
        self._experimenter = experimenter
        self._motion: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
        self._motion_terms: tuple[float, ...] = ()  # see moved
        self._presses: dict[str, tuple[float, float]] = {}  # name -> (until s, value)
        self._snapshot: tuple[int, dict[str, float]] | None = None
        self._read_plans: dict[tuple[str, ...], tuple[tuple[object, int | str], ...]] = {}
        self._ir_cache: tuple[int, dict[str, float]] | None = None  # (measured at ms, values)
        self._ir_rays: tuple[bytes, np.ndarray] | None = None  # see _ir_distances
        # The chest IR's place and direction in the body frame (the direction as the same column
        # view of its rotation that was always multiplied), made once.
        self._chest_ir = (np.asarray(cfg.chest_ir_offset), rot_pitch(cfg.chest_ir_pitch)[:, 0])

    @property
    def motion(self) -> tuple[float, float, float]:
        """The trunk's own acceleration (body axes, m/s^2) in the last frame: speeding up,
        turning, and the gait's sway and bob (the bob is walk_bob * sin(2 w), twice per step)."""
        if self._motion is None:  # worked out when read (every 32 ms), not every 8 ms frame
            speed, old_speed, dt, turn_rate, activity, phase, step_rate = self._motion_terms
            w = 2.0 * math.pi * phase
            self._motion = (
                (speed - old_speed) / dt,
                speed * turn_rate + 0.4 * activity * math.sin(w),
                -self.cfg.walk_bob * activity * (2.0 * step_rate) ** 2 * math.sin(2.0 * w),
            )
        return self._motion

    def moved(
        self,
        speed: float,
        old_speed: float,
        dt: float,
        turn_rate: float,
        activity: float,
        phase: float,
        step_rate: float,
    ) -> None:
        """A frame of ``dt`` s: the realised forward speed (m/s) before and after it, the yaw rate
        (rad/s), the gait's activity (0..1), phase (cycles) and step rate (rad/s): what
        :attr:`motion` is worked out from."""
        self._motion_terms = (speed, old_speed, dt, turn_rate, activity, phase, step_rate)
        self._motion = None

    def press(self, name: str, duration: float, value: float | None, time_ms: int) -> None:
        """See :meth:`World.press <emulator.world.simulation.World.press>`.

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a touch sensor or switch,
        and :class:`~protocols.errors.BadArgument` for a duration or value out of range.
        """
        button = ers7.device(name)
        if not isinstance(button, ers7.Button):
            raise UnknownName(f"{name!r} is not an ERS-7 touch sensor or switch")
        duration = number(duration, "duration")
        if not 0.0 <= duration < math.inf:
            raise BadArgument(f"duration must be a finite number of seconds >= 0, got {duration!r}")
        if value is None:
            firm = min(button.on_threshold + 15.0, button.wire_range[1])
            value = 1.0 if button.kind == "switch" else firm
        lo, hi = button.wire_range
        if not lo <= number(value, name, "value") <= hi:
            raise BadArgument(f"{name} reads {lo}..{hi}, got {value!r}")
        self._presses[name] = (time_ms / 1000.0 + duration, float(value))
        self._snapshot = None

    def forget(self) -> None:
        """The robot or the ball was moved without a step: measure everything anew."""
        self._snapshot = self._ir_cache = None

    def sensor(self, name: str, time_ms: int) -> float:
        """One sensor or switch reading.

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a sensor or switch.
        """
        known = _READABLE.get(name)
        if known is not None:  # the usual case, without the lookups below
            return self.readings(time_ms)[known]
        dev = ers7.device(name)
        if isinstance(dev, ers7.Joint):
            raise UnknownName(f"{name!r} is a joint: use World.joint()")
        if isinstance(dev, ers7.Led):
            raise UnknownName(f"{name!r} is an LED: use World.led()")
        return self.readings(time_ms)[dev.name]

    def read_many(self, names: tuple[str, ...], time_ms: int) -> list[float]:
        """Joint angles and sensor readings by name, as :meth:`Body.joint` and :meth:`sensor`
        give them one by one.

        Raises :class:`~protocols.errors.UnknownName` for a name that is neither.
        """
        plan = self._read_plans.get(names)
        if plan is None:
            plan = tuple(self._read_plan(name, time_ms) for name in names)
            if len(self._read_plans) < _READ_PLANS_MAX:
                self._read_plans[names] = plan
        body = self._body
        angles = body.angle
        readings = self.readings(time_ms) if any(kind is _SENSOR for kind, _ in plan) else {}
        ears = body.ears
        return [
            angles[key] if kind is _MOTOR else readings[key] if kind is _SENSOR else ears[key]
            for kind, key in plan
        ]

    def _read_plan(self, name: str, time_ms: int) -> tuple[object, int | str]:
        """Where :meth:`read_many` finds ``name``: (_MOTOR, angle index), (_EAR, name) or
        (_SENSOR, the reading's key), as :meth:`Body.joint` and :meth:`sensor` look it up."""
        if name in INDEX:
            return _MOTOR, INDEX[name]
        if name in self._body.ears:
            return _EAR, name
        known = _READABLE.get(name)
        if known is None:
            self.sensor(name, time_ms)  # raises the error a single read raises
            known = ers7.device(name).name
        return _SENSOR, known

    def readings(self, time_ms: int) -> dict[str, float]:
        """This robot time's snapshot (not a copy: callers must not change it)."""
        if self._snapshot is None or self._snapshot[0] != time_ms:
            self._snapshot = (time_ms, self._read_sensors(time_ms))
        return self._snapshot[1]

    def _read_sensors(self, time_ms: int) -> dict[str, float]:
        body = self._body.pose(self._room, time_ms)[0]
        rng = self._rng
        if self._ir_cache is None or time_ms - self._ir_cache[0] >= _IR_PERIOD_MS:
            self._ir_cache = (time_ms, self._ir(rng, time_ms))
        return {
            **self._ir_cache[1],
            **self._accelerometer(body, rng),
            **self._buttons(rng, time_ms),
        }

    def _ir(self, rng: np.random.Generator, time_ms: int) -> dict[str, float]:
        """Near and far IR from the nose along the camera axis, and the chest IR (forward, down),
        with noise."""
        dist = self._ir_distances(time_ms)
        scale, offset = rng.normal(size=(2, 3)).tolist()
        out = {}
        for name, d, n0, n1 in zip(_IR, dist.tolist(), scale, offset, strict=True):
            lo, hi = _RANGE[name]
            d = d * (1.0 + 0.01 * n0) + 0.002 * n1
            out[name] = min(max(d, lo), hi)  # nothing in range reads the maximum
        return out

    def _ir_distances(self, time_ms: int) -> np.ndarray:
        """What the three IR rays meet first, cast anew only when the pose or the ball moved."""
        (p_body, r_body), _, (nose, r_head), pose = self._body.pose(self._room, time_ms)
        ball = ball_xyz(self._room)
        key = pose + _BALL.pack(*ball)
        if self._ir_rays is None or self._ir_rays[0] != key:
            cfg = self.cfg
            offset, axis = self._chest_ir
            chest = p_body + r_body @ offset
            chest_dir = r_body @ axis
            origins = np.array([nose, nose, chest]).T  # rows x, y, z; one column per sensor
            dirs = np.array([r_head[:, 0], r_head[:, 0], chest_dir]).T
            dist, _ = cast(cfg, ball, tuple(origins), tuple(dirs))
            self._ir_rays = (key, dist)
        return self._ir_rays[1]

    def _accelerometer(self, body: Frame, rng: np.random.Generator) -> dict[str, float]:
        """Gravity minus the trunk's own acceleration, in body axes, with noise."""
        gravity = (body[1].T @ _GRAVITY).tolist()
        drive = self._body.drive
        moving = max(abs(drive[0]), abs(drive[1]))
        noise = rng.normal(0.0, 0.05 + 0.3 * moving, 3).tolist()
        out = {}
        # gravity - motion + noise in plain floats: numpy's elementwise sums, without converting
        # the motion to an array every 32 ms
        for name, g, m, n in zip(_ACCEL, gravity, self.motion, noise, strict=True):
            lo, hi = _RANGE[name]
            out[name] = min(max(float((g - m) + n), lo), hi)
        return out

    def _buttons(self, rng: np.random.Generator, time_ms: int) -> dict[str, float]:
        """Paws bear weight unless sitting (hind) or swinging; pads read noise unless touched."""
        t = time_ms / 1000.0
        body = self._body
        sitting = body.blend >= 0.5
        out = {
            paw: float(not swing and not (sitting and hind))
            for paw, hind, swing in zip(_PAWS, _HIND, body.swing, strict=True)
        }
        patting = self._experimenter.patting(t)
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
