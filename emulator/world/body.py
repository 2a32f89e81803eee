"""The emulated ERS-7's body: joints moving toward their targets, the trot gait and the postures.

:class:`Body` holds the joint state and works out where the trunk, the head and the camera are
for the robot's planar pose in the :class:`~emulator.world.room.Room`. The models are described
in :mod:`emulator.world.simulation`, whose :class:`~emulator.world.simulation.World` steps the body
and checks the arguments it is given.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

import numpy as np

from emulator.world.config import RoomConfig
from emulator.world.geometry import body_frame, head_frame, offsets
from emulator.world.room import Room
from protocols import ers7
from protocols.errors import BadArgument, WrongType

__all__ = ["INDEX", "LEGS", "SIT", "STAND", "Body", "Frame", "Pose", "number"]

_MOTORS = tuple(j for j in ers7.JOINTS if j.kind == "motor")
_EARS = tuple(j.name for j in ers7.JOINTS if j.kind == "bimotor")
#: A motor's URBI name -> its index in :attr:`Body.angle`.
INDEX = {j.name: i for i, j in enumerate(_MOTORS)}
#: The legs, in the order of the sensors' paws and the trot's phases.
LEGS = ("LF", "RF", "LH", "RH")

#: Leg postures (URBI sign convention: J1 mirrored between left and right legs).
STAND: dict[str, float] = {
    **{
        f"leg{leg}1": s * a
        for leg, s, a in (("LF", 1, 0.10), ("RF", -1, 0.10), ("LH", 1, -0.35), ("RH", -1, -0.35))
    },
    **{f"leg{leg}2": 0.15 for leg in LEGS},
    **{"legLF3": 0.55, "legRF3": 0.55, "legLH3": 0.95, "legRH3": 0.95},
}
SIT: dict[str, float] = {
    **{
        f"leg{leg}1": s * a
        for leg, s, a in (("LF", 1, 0.55), ("RF", -1, 0.55), ("LH", 1, -1.25), ("RH", -1, -1.25))
    },
    **{f"leg{leg}2": 0.15 for leg in LEGS},
    **{"legLF3": 0.25, "legRF3": 0.25, "legLH3": 1.95, "legRH3": 1.95},
}
_POSTURE_TIME = 1.0  # s to reach a posture

# Trot (CMPack walk.prm): LF+RH swing together, RF+LH half a period later.
_GAIT_OFFSET = (0.0, 0.5, 0.5, 0.0)
_SIDES = (1.0, -1.0, 1.0, -1.0)  # left +1, also the J1 mirror sign
_J1 = tuple(INDEX[f"leg{leg}1"] for leg in LEGS)
_J3 = tuple(INDEX[f"leg{leg}3"] for leg in LEGS)
_LEG_JOINTS = tuple(INDEX[f"leg{leg}{k}"] for leg in LEGS for k in (1, 2, 3))
_IS_LEG = tuple(i in _LEG_JOINTS for i in range(len(_MOTORS)))
_HIND_KNEES = (INDEX["legLH3"], INDEX["legRH3"])

#: A frame: its origin and its rotation (columns = the frame's axes).
Frame = tuple[np.ndarray, np.ndarray]
#: Trunk, head and camera frames and the exact pose they come from (packed floats).
Pose = tuple[Frame, Frame, Frame, bytes]
_POSE = struct.Struct("8d")  # Body.pose: the floats the frames are made of
_Step = tuple[float, float, float]  # a joint's step limit, its negation, and its load (1.0/0.0)


def number(value: float, *what: str) -> float:
    """``float(value)``, or the hierarchy's error naming ``what`` for what is not a number.

    Raises :class:`~protocols.errors.WrongType` if ``value`` is not a number, and
    :class:`~protocols.errors.BadArgument` if it is a string that does not spell one.
    """
    try:
        return float(value)
    except TypeError:
        raise WrongType(f"{' '.join(what)} must be a number, got {value!r}") from None
    except ValueError:  # a string that is not a number
        raise BadArgument(f"{' '.join(what)} must be a number, got {value!r}") from None


class Body:
    """The joints, the gait and the posture of one ERS-7, and where its trunk, head and camera are.

    Its methods take and check the arguments of the :class:`~emulator.world.simulation.World`
    methods of the same names, and raise what those raise. ``angle`` (by :data:`INDEX`), ``ears``,
    ``blend``, ``drive``, ``phase`` and ``swing`` are read by the sensors: nobody else changes them.
    """

    def __init__(self, cfg: RoomConfig) -> None:
        self.cfg = cfg
        # Per-joint state as lists of Python floats: _move_joints runs every 8 ms frame, and on 18
        # joints plain float arithmetic (the same IEEE operations numpy does) costs less than
        # numpy's per-call overhead.
        self.angle = [j.clamp(0.0) for j in _MOTORS]
        for name, value in STAND.items():
            self.angle[INDEX[name]] = value
        self._target = self.angle.copy()
        self.blend = self._posture_blend()  # 0 standing .. 1 sitting, kept up to date
        self._speed = [j.max_speed for j in _MOTORS]
        self._max_speed = self._speed.copy()
        self._lo = [j.limit[0] for j in _MOTORS]
        self._hi = [j.limit[1] for j in _MOTORS]
        self._load = [1.0] * len(_MOTORS)  # 1.0 motor on, 0.0 off: what a step is multiplied by
        self._legs_loaded = True  # every leg motor on: the robot can walk
        self.ears = dict.fromkeys(_EARS, 0.0)
        self._walk: tuple[float, float, float] | None = None  # (until s, +1/-1, period s)
        self._turn: tuple[float, float, float] | None = None
        self.phase = 0.0  # gait phase, cycles
        self.drive = (0.0, 0.0)  # commanded (forward, turn) fractions of the maxima this frame
        self.swing = (False,) * 4  # per leg (LEGS), in the swing phase of the trot
        self._gait_was_on = False
        self._settled = False  # every joint at its target (or unloaded), no gait: nothing to step
        # _move_joints' per-frame step limits, ((dt, walking), per joint (limit, -limit, load)),
        # until a joint's speed or load changes; the trot's ((forward, turn), hip amplitudes, knee
        # lift) for one command.
        self._limits: tuple[tuple[float, bool], tuple[_Step, ...]] | None = None
        self._trot: tuple[tuple[float, float], tuple[float, ...], float] | None = None
        self._pose_cache: Pose | None = None  # see pose
        self._pose_time = -1  # the robot time _pose_cache was last checked at

    # ------------------------------------------------------------------------------------------
    # stepping

    def step(
        self, t: float, dt: float, held: Callable[[float], bool]
    ) -> tuple[float, float, float]:
        """One frame of ``dt`` s at robot time ``t``: the gait's phase and the joints move.

        ``held(t)`` says whether the experimenter holds the robot (it then does not walk).
        Returns the commanded (forward, turn), signed fractions of the maxima, and the step period.
        """
        fwd, turn, period = self._gait(t, held)
        self.drive = (fwd, turn)
        moving = fwd != 0.0 or turn != 0.0
        if moving:
            self.phase = (self.phase + dt / period) % 1.0
        self._move_joints(dt, moving)
        return fwd, turn, period

    def _gait(self, t: float, held: Callable[[float], bool]) -> tuple[float, float, float]:
        """Commanded (forward, turn) as signed fractions of the maxima, and the step period.
        Expires finished commands; zero unless standing with leg motors on and not held."""
        walk, turn = self._walk, self._turn
        if walk is not None and t >= walk[0]:
            walk = self._walk = None
        if turn is not None and t >= turn[0]:
            turn = self._turn = None
        # (no command: no drive, whoever holds the robot; held() only asks)
        if (walk is None and turn is None) or not (self.blend < 0.2 and self._legs_loaded):
            return 0.0, 0.0, 1.0
        if held(t):
            return 0.0, 0.0, 1.0
        shortest = self.cfg.walk_min_period
        forward = 0.0 if walk is None else walk[1] * min(1.0, shortest / walk[2])
        turning = 0.0 if turn is None else turn[1] * min(1.0, shortest / turn[2])
        return forward, turning, (walk or turn or (0.0, 0.0, 1.0))[2]

    def _move_joints(self, dt: float, moving: bool) -> None:
        # Runs every 8 ms frame, in plain floats: the same IEEE operations, element by element, as
        # numpy's on the 18 joints (whose per-call overhead costs more than the maths). The
        # trot's sines and cosines stay numpy's own (its sin/cos need not round as libm's do).
        target = self._target
        if moving:
            # The trot overrides the leg targets while the robot walks or turns.
            fwd, turn = self.drive
            shape = self._trot
            if shape is None or shape[0] != self.drive:  # the same for a whole walk or turn
                # Per leg: the hip (J1) swings side * stride * sin, the knee (J3) lifts while cos
                # is > 0.
                hip = tuple(
                    side * (0.3 * min(max(fwd - side * turn, -1.0), 1.0)) for side in _SIDES
                )
                shape = self._trot = (self.drive, hip, 0.35 * max(abs(fwd), abs(turn)))
            _, hip, knee = shape
            phase, two_pi = self.phase, 2.0 * math.pi
            cycle = np.array([two_pi * (phase + offset) for offset in _GAIT_OFFSET])
            lift = np.cos(cycle).tolist()
            sway = np.sin(cycle).tolist()
            target = target.copy()
            lo, hi = self._lo, self._hi
            for k in range(4):
                j1, j3 = _J1[k], _J3[k]
                # target + offset, then clamped into the joint's range (np.maximum, np.minimum;
                # the other targets are in range already: set_joint clamps to the same limits)
                v = target[j1] + hip[k] * sway[k]
                if v < lo[j1]:
                    v = lo[j1]
                if v > hi[j1]:
                    v = hi[j1]
                target[j1] = v
                c = lift[k]
                v = target[j3] + knee * (c if c >= 0.0 else 0.0)
                if v < lo[j3]:
                    v = lo[j3]
                if v > hi[j3]:
                    v = hi[j3]
                target[j3] = v
            self.swing = tuple(c > 0.2 for c in lift)
        elif self._gait_was_on:
            # The gait just ended: the legs go back to their targets at full speed.
            for j in _LEG_JOINTS:
                self._speed[j] = self._max_speed[j]
            self._limits = None
            self.swing = (False,) * 4
            self._settled = False
        elif self._settled:
            return  # every joint at its target or unloaded: nothing to step (most frames)
        self._gait_was_on = moving
        limits = self._limits
        if limits is None or limits[0] != (dt, moving):  # until a joint's speed or load changes
            # Walking, the legs move at full speed.
            speed = self._speed
            if moving:
                pairs = zip(self._max_speed, speed, _IS_LEG, strict=True)
                speed = [m if leg else s for m, s, leg in pairs]
            steps = tuple((s * dt, -(s * dt), on) for s, on in zip(speed, self._load, strict=True))
            limits = self._limits = ((dt, moving), steps)
        # Each joint: delta = target - angle, clamped into [-limit, limit] (as np.maximum then
        # np.minimum did: limit >= 0), times the load (1.0 or 0.0), added to the angle.
        if moving:  # (one comprehension: the legs always move, so never settled)
            self.angle = [
                now + (cap if (d := goal - now) > cap else neg if d < neg else d) * on
                for goal, now, (cap, neg, on) in zip(target, self.angle, limits[1], strict=True)
            ]
            still = False
        else:
            angle = self.angle
            still = True
            for j, (goal, now, (cap, neg, on)) in enumerate(
                zip(target, angle, limits[1], strict=True)
            ):
                delta = goal - now
                if delta < neg:
                    delta = neg
                if delta > cap:
                    delta = cap
                delta *= on
                if delta != 0.0:
                    still = False
                angle[j] = now + delta
        self.blend = self._posture_blend()
        self._settled = not moving and still

    def _posture_blend(self) -> float:
        """0 standing .. 1 sitting, from the hind knees (see ``blend``)."""
        # (Python floats: the same sums as numpy's scalars, at a fraction of their cost.)
        knee = 0.5 * (self.angle[_HIND_KNEES[0]] + self.angle[_HIND_KNEES[1]])
        return min(max((knee - STAND["legLH3"]) / (SIT["legLH3"] - STAND["legLH3"]), 0.0), 1.0)

    # ------------------------------------------------------------------------------------------
    # joints, gait and postures

    def set_joint(
        self,
        name: str,
        target_rad: float,
        *,
        duration: float | None = None,
        speed: float | None = None,
    ) -> None:
        """See :meth:`World.set_joint <emulator.world.simulation.World.set_joint>`.

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a joint, and
        :class:`~protocols.errors.BadArgument` for a target, duration or speed out of range.
        """
        joint = ers7.joint(name)
        target = number(target_rad, name, "target")
        if not math.isfinite(target):
            raise BadArgument(f"{name} target must be finite, got {target_rad!r}")
        if duration is not None and speed is not None:
            raise BadArgument("give either duration or speed, not both")
        if joint.kind == "bimotor":
            self.ears[name] = 1.0 if target >= 0.5 else 0.0
            return
        i = INDEX[name]
        target = joint.clamp(target)
        max_speed = self._max_speed[i]
        if duration is not None:
            duration = number(duration, "duration")
            if not 0.0 <= duration < math.inf:
                raise BadArgument(
                    f"duration must be a finite number of seconds >= 0, got {duration!r}"
                )
            distance = abs(target - self.angle[i])
            rate = (
                max_speed
                if duration == 0.0 or distance == 0.0
                else min(distance / duration, max_speed)
            )
        elif speed is not None:
            rate = number(speed, "speed")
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
        """Current angle (rad); 0/1 for the ears.

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a joint.
        """
        i = INDEX.get(name)  # a motor: the usual case, without the lookups below
        if i is not None:
            return self.angle[i]
        joint = ers7.joint(name)
        if joint.kind == "bimotor":
            return self.ears[name]
        return self.angle[INDEX[name]]

    def set_load(self, name: str, on: bool) -> None:
        """Turn a joint's motor on or off (the ears have none to turn off).

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a joint.
        """
        joint = ers7.joint(name)
        if joint.kind == "motor":
            self._load[INDEX[name]] = 1.0 if on else 0.0
            self._legs_loaded = all(self._load[j] for j in _LEG_JOINTS)
            self._limits = None
            self._settled = False

    def load(self, name: str) -> bool:
        """Whether a joint's motor is on (always for the ears).

        Raises :class:`~protocols.errors.UnknownName` if ``name`` is not a joint.
        """
        joint = ers7.joint(name)
        return bool(self._load[INDEX[name]]) if joint.kind == "motor" else True

    def walk(self, duration: float, period: float, t: float) -> None:
        """Walk for ``|duration|`` s from robot time ``t`` (negative: backwards), one step every
        ``period`` s.

        Raises :class:`~protocols.errors.BadArgument` for a NaN duration or a period that is not
        a positive number of seconds.
        """
        self._walk = self._gait_command(duration, period, t)
        if self._walk is not None:
            self._stand_targets()

    def turn(self, duration: float, period: float, t: float) -> None:
        """Turn in place for ``|duration|`` s from robot time ``t``; positive is counter-clockwise.

        Raises :class:`~protocols.errors.BadArgument` as :meth:`walk` does.
        """
        self._turn = self._gait_command(duration, period, t)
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

    def _gait_command(
        self, duration: float, period: float, t: float
    ) -> tuple[float, float, float] | None:
        duration, period = number(duration, "duration"), number(period, "period")
        if math.isnan(duration):
            raise BadArgument("walk/turn duration must be a number of seconds, got NaN")
        if not (period > 0.0 and math.isfinite(period)):
            raise BadArgument(f"period must be a positive number of seconds, got {period!r}")
        if duration == 0.0:
            return None
        return (t + abs(duration), math.copysign(1.0, duration), period)

    def _stand_targets(self) -> None:
        if self._target[INDEX["legLH3"]] != STAND["legLH3"]:
            self._posture(STAND)

    def _posture(self, posture: dict[str, float]) -> None:
        for name, value in posture.items():
            self.set_joint(name, value, duration=_POSTURE_TIME)

    # ------------------------------------------------------------------------------------------
    # pose

    def pose(self, room: Room, time_ms: int) -> Pose:
        """Trunk, head and camera frames for the robot at ``room``'s planar pose at robot time
        ``time_ms``, and the exact pose they come from (packed floats), computed anew only when
        the pose changes: a robot standing still keeps them (see :meth:`forget_pose`)."""
        if self._pose_time == time_ms and self._pose_cache is not None:
            return self._pose_cache  # only stepping moves the robot (placing it forgets this)
        self._pose_time = time_ms
        cfg, a, i = self.cfg, self.angle, INDEX
        blend = self.blend
        height = cfg.stand_height + (cfg.sit_height - cfg.stand_height) * blend
        bob = max(abs(self.drive[0]), abs(self.drive[1])) * math.sin(4.0 * math.pi * self.phase)
        height += cfg.walk_bob * bob  # the trunk bobs twice per step walking
        pitch = cfg.sit_pitch * blend  # sitting lowers it, nose up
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

    def forget_pose(self) -> None:
        """The robot was moved without a step: :meth:`pose` works it out anew."""
        self._pose_cache = None

    def _camera_frame(self, head: Frame) -> Frame:
        """The camera in the nose (also where the head IR sensors are), looking along the head."""
        return head[0] + head[1] @ offsets(self.cfg)[2], head[1]
