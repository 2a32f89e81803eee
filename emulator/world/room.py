"""The play room: physical constants, body geometry, ray casting and planar physics.

Frames: the world is the room floor, origin in the south-west corner, x east, y north, z up,
headings counter-clockwise from +x. The robot's body frame has x forward, y left, z up, origin at
the trunk centre. A positive pitch raises the nose. All pose maths of the emulator lives here
(camera, ears, IR sensors and loudspeaker all hang off :func:`head_frame` / :func:`body_frame`).

The robot's footprint for collisions is its trunk rectangle plus the nose; a captured ball sits in
front of the chest between the fore limbs and is carried as part of the footprint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from emulator.errors import ConfigError
from protocols import ers7

__all__ = [
    "Box",
    "Cylinder",
    "Lighting",
    "Room",
    "RoomConfig",
    "Solid",
    "Sphere",
    "Surface",
    "body_frame",
    "cast",
    "closer",
    "head_frame",
    "room_hit",
    "rot_pitch",
    "rot_z",
    "scenery",
    "solids",
    "wall_exit",
]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Lighting:
    """How the room is lit, as the camera sees it."""

    gain: float  # brightness multiplier on every surface
    saturation: float  # 1 = full colour, 0 = grey (dim light washes colours out)
    noise: float  # sensor noise, standard deviation in 8-bit units per channel


@dataclass(frozen=True)
class RoomConfig:
    """Every physical constant of the emulated room, in SI units. Override any with keywords.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a room the robot cannot
    live in (too small, a start outside it, a tone outside the mic's band, no lights).
    """

    # --- the room: the paper's 4 ft x 4 ft play pen with low walls
    size: float = 1.22
    wall_height: float = 0.30

    # --- the ERS-7 body (approximate: Tekkotsu's ERS-7 kinematics for the head chain, trunk sizes
    # from the 180 x 319 mm outline; body frame, metres)
    body_front: float = 0.13  # chest and fore paws; a captured ball rests against it
    body_rear: float = -0.13
    body_half_width: float = 0.08
    nose_reach: float = 0.20  # head tip ahead of the trunk centre, for wall bumps
    stand_height: float = 0.11  # trunk centre above the floor, standing
    sit_height: float = 0.085
    sit_pitch: float = 0.45  # nose up when sitting (rad)
    neck_base: Vec3 = (0.0675, 0.0, 0.0195)  # neck tilt joint
    neck_length: float = 0.080  # neck tilt -> pan/nod joints
    camera_offset: Vec3 = (0.0811, 0.0, -0.0146)  # in the head (nod) frame
    ear_offset: Vec3 = (-0.01, 0.045, 0.03)  # left ear in the head frame; the right one is mirrored
    chest_ir_offset: Vec3 = (0.11, 0.0, -0.02)
    chest_ir_pitch: float = -0.35  # the chest IR looks forward and down
    own_speaker_offset: Vec3 = (0.10, 0.0, -0.03)  # the robot's loudspeaker, body frame
    walk_bob: float = 0.004  # trunk bob amplitude while walking (m), twice per step

    # --- walking: the ERS-7 walk model (ers7.WALK); fields so that tests can change them
    walk_max_forward: float = ers7.WALK.max_forward
    walk_max_backward: float = ers7.WALK.max_backward
    turn_max: float = ers7.WALK.max_turn
    walk_min_period: float = ers7.WALK.min_period

    # --- the pink ball (the Aibo toy ball is about 8 cm across)
    ball_radius: float = 0.04
    ball_deceleration: float = 0.20  # rolling friction on the floor, m/s^2
    ball_max_speed: float = 1.5
    ball_wall_restitution: float = 0.6
    push_restitution: float = 0.5  # a bump sends the ball off at (1 + e) x the closing speed...
    push_spread: float = 1.0  # ...plus a random sideways kick of this many times the closing speed
    mouth_half_width: float = 0.04  # caught only if it meets the chest this centred (between paws)
    capture_soft_speed: float = (
        0.05  # closing speed (m/s) below which a centred ball is always caught
    )
    capture_hard_speed: float = (
        0.12  # ... and above which it is caught with the minimum probability
    )
    capture_min_probability: float = 0.05
    # a captured ball rolls out at rate (1/s) x (speed / max speed)^2, summed over walk and turn
    loss_rate_walk: float = 0.3
    loss_rate_turn: float = 0.6
    loss_rate_backward: float = 4.0  # walking backwards leaves the ball behind almost at once
    recapture_delay: float = 0.5  # s after a loss before the same ball can be caught again

    # --- where things are (world frame)
    robot_start: Vec3 = (0.30, 0.30, math.pi / 4)  # x, y, heading
    ball_start: tuple[float, float] = (0.70, 0.60)
    reset_noise: float = 0.05  # m, standard deviation of the experimenter's placement
    reset_heading_noise: float = 0.3  # rad
    speaker_position: tuple[float, float] = (0.15, 1.07)  # tone speaker box centre, on the floor
    speaker_size: Vec3 = (0.12, 0.10, 0.18)  # x, y, z extents
    experimenter_position: tuple[float, float] = (1.47, 0.30)  # outside the east wall
    experimenter_radius: float = 0.18
    experimenter_height: float = 1.75
    near_distance: float = (
        0.20  # front of the robot within this of the speaker / experimenter's spot
    )

    # --- sound (amplitudes in int16 LSB at 1 m)
    tone_hz: float = 2000.0
    tone_level: float = 1200.0
    clap_level: float = 9000.0
    whistle_level: float = 2500.0
    whistle_band: tuple[float, float] = (2800.0, 3600.0)
    own_speaker_level: float = 0.03  # fraction of the played samples heard at 1 m
    mic_noise: float = 40.0  # background noise, standard deviation
    motor_noise: float = 150.0  # extra noise at full walking/turning speed
    wall_reflectance: float = 0.3  # amplitude of one echo per wall (image source)
    ear_directivity: float = 0.65  # ear gain = d + (1 - d) cos(angle to the ear's axis)
    speed_of_sound: float = 343.0

    # --- the experimenter's script
    clap_interval: float = 30.0  # mean s between random claps (Poisson); math.inf: none
    whistle_interval: float = 45.0
    # Once the ball has been to the sound the experimenter calls the robot over, clapping at
    # this mean interval instead of clap_interval until the pat (math.inf: no calling).
    call_interval: float = 3.0
    pat_duration: float = 1.0
    # A ball lying still this long wedged where the robot cannot reach it (a corner, or between
    # the speaker box and a wall) the experimenter picks up and puts down this far toward the
    # middle of the room (math.inf: never). A lab protocol, like the reset after a pat; it
    # changes no physics.
    free_ball_after: float = 30.0
    free_ball_distance: float = 0.3

    # --- battery (fraction per second)
    battery_start: float = 1.0
    battery_idle_drain: float = 1.0 / 7200.0
    battery_walk_drain: float = 1.0 / 3000.0

    # --- light
    lights: dict[str, Lighting] = field(
        default_factory=lambda: {
            "bright": Lighting(gain=1.0, saturation=1.0, noise=3.0),
            "dim": Lighting(gain=0.6, saturation=0.7, noise=7.0),
        }
    )

    def __post_init__(self) -> None:
        try:
            self._check()
        except (TypeError, ValueError, IndexError, AttributeError) as err:
            if isinstance(err, ConfigError):
                raise
            raise ConfigError(f"RoomConfig has a value of the wrong type or shape: {err}") from None

    def _check(self) -> None:
        if not self.size > 2 * self.nose_reach:
            raise ConfigError(f"room size {self.size} m is too small for the robot")
        for name in ("robot_start", "ball_start", "speaker_position"):
            x, y = getattr(self, name)[:2]
            if not (0.0 < x < self.size and 0.0 < y < self.size):
                raise ConfigError(f"{name} {getattr(self, name)} is outside the room")
        if not 0.0 < self.tone_hz < 8000.0:
            raise ConfigError(f"tone_hz {self.tone_hz} must be within the 16 kHz mic's band")
        if not self.lights:
            raise ConfigError("at least one lighting preset is needed")
        if not (self.free_ball_after > 0.0 and self.free_ball_distance > 0.0):
            raise ConfigError(f"free_ball_after ({self.free_ball_after} s) and free_ball_distance "
                              f"({self.free_ball_distance} m) must be > 0")

    @property
    def capture_offset(self) -> float:
        """Body-frame x of a captured ball's centre."""
        return self.body_front + self.ball_radius


# ------------------------------------------------------------------------------------------------
# Pose maths


def rot_z(a: float) -> np.ndarray:
    """Yaw by ``a`` (counter-clockwise seen from above)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_pitch(a: float) -> np.ndarray:
    """Pitch about the frame's y (left) axis; positive raises the nose (+x towards +z)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


def body_frame(
    x: float, y: float, heading: float, height: float, pitch: float
) -> tuple[np.ndarray, np.ndarray]:
    """The trunk's origin and rotation (columns = body axes in the world)."""
    return np.array([x, y, height]), rot_z(heading) @ rot_pitch(pitch)


def head_frame(
    cfg: RoomConfig,
    body: tuple[np.ndarray, np.ndarray],
    neck: float,
    head_pan: float,
    head_tilt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The head (nod joint) origin and rotation. ``neck`` and ``headTilt`` pitch (negative = down),
    ``headPan`` yaws (positive = left), as the URBI joints do."""
    p_body, r_body = body
    r_neck = r_body @ rot_pitch(neck)
    origin = (
        p_body + r_body @ np.asarray(cfg.neck_base) + r_neck @ np.array([0.0, 0.0, cfg.neck_length])
    )
    return origin, r_neck @ rot_z(head_pan) @ rot_pitch(head_tilt)


# ------------------------------------------------------------------------------------------------
# Ray casting (vectorised: origins and directions may be scalars or arrays that broadcast)


class Surface(IntEnum):
    """What a ray hit. The camera refines these into its palette."""

    BACKGROUND = 0  # above the walls: the lab
    FLOOR = 1
    WALL = 2
    SPEAKER = 3
    PERSON = 4
    BALL = 5


def wall_exit(
    cfg: RoomConfig,
    origin: tuple,
    direction: tuple,
    t: np.ndarray,
    z: np.ndarray,
    scratch: np.ndarray,
) -> None:
    """Where rays ``origin + t * direction`` would leave the room through walls of endless height:
    the distance into ``t`` and the height there into ``z`` (``scratch`` is overwritten). The three
    arrays are shaped like the rays; :func:`room_hit` and the camera both classify from ``z``."""
    ox, oy, oz = origin
    dx, dy, dz = direction
    size = cfg.size
    with np.errstate(divide="ignore", invalid="ignore"):
        # The exit through the x walls and the y walls (the other slab bound is behind the origin),
        # in place: the camera calls this for every pixel of every frame.
        np.divide(1.0, dx, out=z)
        np.multiply(z, size - ox, out=t)
        np.multiply(z, -ox, out=z)
        np.maximum(t, z, out=t)
        np.divide(1.0, dy, out=z)
        np.multiply(z, size - oy, out=scratch)
        np.multiply(z, -oy, out=z)
        np.maximum(scratch, z, out=scratch)
        np.minimum(t, scratch, out=t)
        np.multiply(t, dz, out=z)
        z += oz


def room_hit(cfg: RoomConfig, origin: tuple, direction: tuple) -> tuple[np.ndarray, np.ndarray]:
    """First hit on the floor or the (low) walls along rays ``origin + t * direction``, ``t > 0``.

    ``origin`` and ``direction`` are (x, y, z) triples of scalars or arrays that broadcast; the
    origin must be inside the room. Returns ``(t, surface)``, ``t = inf`` for rays over the walls.
    """
    shape, dtype = np.broadcast(*origin, *direction).shape, np.result_type(*origin, *direction)
    t, z, scratch = np.empty(shape, dtype), np.empty(shape, dtype), np.empty(shape, dtype)
    wall_exit(cfg, origin, direction, t, z, scratch)
    surface = np.empty(shape, np.uint8)
    surface.fill(_WALL)
    over = z >= cfg.wall_height
    np.copyto(t, np.inf, where=over)
    np.copyto(surface, _BACKGROUND, where=over)
    floor = z <= 0.0  # a ray that meets the wall below the floor met the floor first
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(-origin[2], direction[2], out=t, where=floor)
    np.copyto(surface, _FLOOR, where=floor)
    return t, surface


# The room's surfaces as uint8 scalars (an IntEnum member costs a lookup on every use).
_BACKGROUND, _FLOOR, _WALL = (
    np.uint8(s) for s in (Surface.BACKGROUND, Surface.FLOOR, Surface.WALL)
)


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box (the speaker)."""

    lo: Vec3
    hi: Vec3
    surface: Surface = Surface.SPEAKER

    @property
    def bounds(self) -> tuple[Vec3, Vec3]:
        return self.lo, self.hi

    def hit(self, origin: tuple, direction: tuple, dir_sq: object = None) -> np.ndarray:
        """Entry distance along each ray, ``inf`` for a miss (slab test)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            t_near = t_far = None
            for o, d, lo, hi in zip(origin, direction, self.lo, self.hi, strict=True):
                inv = 1.0 / d
                a, b = (lo - o) * inv, (hi - o) * inv
                near, far = np.minimum(a, b), np.maximum(a, b)
                t_near = near if t_near is None else np.maximum(t_near, near)
                t_far = far if t_far is None else np.minimum(t_far, far)
            np.copyto(t_near, np.inf, where=(t_near > t_far) | (t_near <= 0.0))
        return t_near


@dataclass(frozen=True, slots=True)
class Cylinder:
    """An upright cylinder standing on the floor (the experimenter)."""

    x: float
    y: float
    radius: float
    height: float
    surface: Surface = Surface.PERSON

    @property
    def bounds(self) -> tuple[Vec3, Vec3]:
        r = self.radius
        return (self.x - r, self.y - r, 0.0), (self.x + r, self.y + r, self.height)

    def hit(self, origin: tuple, direction: tuple, dir_sq: object = None) -> np.ndarray:
        ox, oy, oz = origin
        dx, dy, dz = direction
        px, py = ox - self.x, oy - self.y
        with np.errstate(divide="ignore", invalid="ignore"):
            a = dx * dx + dy * dy
            b = dx * px + dy * py
            disc = b * b - a * (px * px + py * py - self.radius**2)
            t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
            z = oz + t * dz
            np.copyto(t, np.inf, where=~((disc > 0.0) & (t > 0.0) & (z > 0.0) & (z < self.height)))
        return t


@dataclass(frozen=True, slots=True)
class Sphere:
    """The ball. Seen from inside (the head pressed onto it) its far side is hit."""

    centre: Vec3
    radius: float
    surface: Surface = Surface.BALL

    @property
    def bounds(self) -> tuple[Vec3, Vec3]:
        r = self.radius
        return tuple(c - r for c in self.centre), tuple(c + r for c in self.centre)  # type: ignore[return-value]

    def hit(self, origin: tuple, direction: tuple, dir_sq: np.ndarray | float = 1.0) -> np.ndarray:
        ox, oy, oz = (o - c for o, c in zip(origin, self.centre, strict=True))
        dx, dy, dz = direction
        b = dx * ox + dy * oy + dz * oz
        disc = b * b - dir_sq * (ox * ox + oy * oy + oz * oz - self.radius**2)
        root = np.sqrt(np.maximum(disc, 0.0))
        t = (-b - root) / dir_sq
        behind = t <= 0.0
        if behind.any():  # the far side, for rays from inside the ball (rare: skip the sums)
            np.copyto(t, (root - b) / dir_sq, where=behind)
            behind = t <= 0.0
        behind |= disc <= 0.0
        np.copyto(t, np.inf, where=behind)
        return t


Solid = Box | Cylinder | Sphere


def scenery(cfg: RoomConfig) -> tuple[Box, Cylinder]:
    """The objects that never move: the speaker box and the experimenter."""
    sx, sy = cfg.speaker_position
    hx, hy, hz = cfg.speaker_size
    ex, ey = cfg.experimenter_position
    return (
        Box((sx - hx / 2, sy - hy / 2, 0.0), (sx + hx / 2, sy + hy / 2, hz)),
        Cylinder(ex, ey, cfg.experimenter_radius, cfg.experimenter_height),
    )


def solids(cfg: RoomConfig, ball: Vec3) -> tuple[Solid, ...]:
    """The objects in (and by) the room, the ball at ``ball``."""
    global _last_scenery
    last = _last_scenery  # one read: emulators in other threads may replace it meanwhile
    if last is None or last[0] is not cfg:  # the IR cast asks every 48 ms
        last = _last_scenery = (cfg, scenery(cfg))
    return (*last[1], Sphere(ball, cfg.ball_radius))


_last_scenery: tuple[RoomConfig, tuple[Box, Cylinder]] | None = None


def cast(
    cfg: RoomConfig, ball: Vec3, origin: tuple, direction: tuple, dir_sq: np.ndarray | float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """First hit along rays ``origin + t * direction`` among the room and its objects.

    ``dir_sq`` is ``|direction|^2`` (1 for unit rays). Returns ``(t, surface)``, ``t = inf`` where
    only the background is hit. The camera does the same per object inside its image footprint.
    """
    t, surface = room_hit(cfg, origin, direction)
    # A few rays (the IR sensors' three) first check in plain floats which objects they could
    # reach before the room: most reach none, and a hit test costs far more than the check.
    segments = _segments(origin, direction, t) if t.size <= _FEW_RAYS else None
    for solid in solids(cfg, ball):
        if segments is None or any(_meets_box(solid.bounds, *seg) for seg in segments):
            closer(t, surface, solid.hit(origin, direction, dir_sq), solid.surface)
    return t, surface


_FEW_RAYS = 8
# m and relative: a segment that misses the box grown by this misses the object, even allowing
# for rounding in its hit test (float32 rays included).
_SLACK = 1e-3


def _segments(origin: tuple, direction: tuple, t: np.ndarray) -> list[tuple[Vec3, Vec3, float]]:
    """Each ray as (origin, direction, where it meets the room in units of direction)."""
    columns = [
        (v if isinstance(v, np.ndarray) and v.shape == t.shape else np.broadcast_to(v, t.shape))
        .ravel()
        .tolist()
        for v in (*origin, *direction, t)
    ]
    return [
        ((ox, oy, oz), (dx, dy, dz), end)
        for ox, oy, oz, dx, dy, dz, end in zip(*columns, strict=True)
    ]


def _meets_box(bounds: tuple[Vec3, Vec3], o: Vec3, d: Vec3, end: float) -> bool:
    """Whether the segment ``o + s * d``, ``0 <= s <= end``, meets the box (slightly grown); True
    when unsure (infinite or undefined values), since True only means "run the exact test"."""
    if not math.isfinite(end):
        return True
    lo_s, hi_s = 0.0, end * (1.0 + _SLACK) + _SLACK
    for oa, da, lo, hi in zip(o, d, bounds[0], bounds[1], strict=True):
        lo, hi = lo - _SLACK, hi + _SLACK
        if abs(da) < 1e-12:
            if not lo <= oa <= hi:
                return False
            continue
        s0, s1 = (lo - oa) / da, (hi - oa) / da
        if s0 > s1:
            s0, s1 = s1, s0
        lo_s, hi_s = max(lo_s, s0), min(hi_s, s1)
        if lo_s > hi_s:
            return False
    return True


def closer(t: np.ndarray, surface: np.ndarray, t_new: np.ndarray, what: Surface) -> None:
    """Merge a solid's hits into ``(t, surface)`` where it is nearer (in place)."""
    nearer = t_new < t
    np.copyto(t, t_new, where=nearer)
    np.copyto(surface, np.uint8(what), where=nearer)


# ------------------------------------------------------------------------------------------------
# Planar physics


class Room:
    """The robot's planar pose and the ball, stepped in robot time.

    ``step`` takes the commanded forward speed and turn rate and returns the events it produced as
    ``(name, detail)`` pairs. The realised speeds (after walls) are ``speed`` and ``turn_rate``.
    """

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.x, self.y, self.heading = cfg.robot_start
        self.ball_x, self.ball_y = cfg.ball_start
        self.ball_vx = self.ball_vy = 0.0
        self.captured = False
        self.speed = 0.0  # realised forward speed, m/s
        self.turn_rate = 0.0  # realised yaw rate, rad/s
        self._capture_blocked_until = -math.inf
        self._time = 0.0
        # The speaker box's centre and half sizes on the floor, the experimenter's spot, and the
        # footprint without and with a captured ball (all checked every frame: worked out once).
        sx, sy = cfg.speaker_position
        self._speaker = (sx, sy, 0.5 * cfg.speaker_size[0], 0.5 * cfg.speaker_size[1])
        ex, ey = cfg.experimenter_position
        self._spot = (min(max(ex, 0.0), cfg.size), min(max(ey, 0.0), cfg.size))
        self._outlines = (self._outline(), self._outline(with_ball=True))
        # Squared distance of a ball centre from the trunk centre beyond which it cannot touch the
        # trunk (its corners' distance plus the radius, and a margin for rounding).
        corner = math.hypot(max(-cfg.body_rear, cfg.body_front), cfg.body_half_width)
        self._touch_reach = (corner + cfg.ball_radius + 1e-6) ** 2
        self._wedged: tuple[tuple[float, float, float] | None, bool] = (None, False)  # last asked
        # Farthest point of the footprint from the trunk centre (a captured ball adds its own).
        self._reach = max(math.hypot(px, py) + r for px, py, r in self._outlines[0])

    # --- placement (the experimenter's hands, and tests)

    def place_robot(self, x: float, y: float, heading: float) -> None:
        self.x, self.y, self.heading = float(x), float(y), _wrap(float(heading))
        self._resolve_collisions()

    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        r = self.cfg.ball_radius
        self.captured = False
        self.ball_x = min(max(float(x), r), self.cfg.size - r)
        self.ball_y = min(max(float(y), r), self.cfg.size - r)
        self.ball_vx, self.ball_vy = float(vx), float(vy)

    def reset(self) -> None:
        """Put robot and ball back near their start positions, as the experimenter does."""
        cfg, rng = self.cfg, self._rng
        x, y, h = cfg.robot_start
        n = rng.normal(size=5)
        self.place_robot(
            x + cfg.reset_noise * n[0],
            y + cfg.reset_noise * n[1],
            h + cfg.reset_heading_noise * n[2],
        )
        bx, by = cfg.ball_start
        self.place_ball(bx + cfg.reset_noise * n[3], by + cfg.reset_noise * n[4])
        self.speed = self.turn_rate = 0.0

    # --- queries

    def ball_wedged(self, margin: float = 0.02) -> bool:
        """The free ball touches two obstacles (walls, the speaker box) at once: out of reach."""
        if self.captured:
            return False
        cfg = self.cfg
        x, y = self.ball_x, self.ball_y
        if self._wedged[0] == (x, y, margin):  # asked every frame, mostly of a ball lying still
            return self._wedged[1]
        reach = cfg.ball_radius + margin
        size = cfg.size
        touching = (x < reach) + (x > size - reach) + (y < reach) + (y > size - reach)
        if self.speaker_distance(x, y) < reach:
            touching += 1
        self._wedged = ((x, y, margin), touching >= 2)
        return touching >= 2

    def to_body(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.heading), math.sin(self.heading)
        rx, ry = x - self.x, y - self.y
        return c * rx + s * ry, -s * rx + c * ry

    def to_world(self, bx: float, by: float) -> tuple[float, float]:
        c, s = math.cos(self.heading), math.sin(self.heading)
        return self.x + c * bx - s * by, self.y + s * bx + c * by

    def front(self) -> tuple[float, float]:
        """Where a captured ball sits: the robot's 'front' for nearness."""
        return self.to_world(self.cfg.capture_offset, 0.0)

    def speaker_distance(self, x: float, y: float) -> float:
        """How far the floor point (x, y) is from the speaker box's outline (0 inside it)."""
        sx, sy, hx, hy = self._speaker
        return math.hypot(max(abs(x - sx) - hx, 0.0), max(abs(y - sy) - hy, 0.0))

    def near_speaker(self) -> bool:
        return self.nearness()[0]

    def experimenter_spot(self) -> tuple[float, float]:
        """The point in the room closest to the experimenter: where the robot brings the ball."""
        return self._spot

    def near_experimenter(self) -> bool:
        return self.nearness()[1]

    def nearness(self) -> tuple[bool, bool]:
        """Whether the robot's front is near the speaker and near the experimenter's spot (both
        from one :meth:`front`: the experimenter asks every frame)."""
        fx, fy = self.front()
        sx, sy = self._spot
        near = self.cfg.near_distance
        return self.speaker_distance(fx, fy) < near, math.hypot(fx - sx, fy - sy) < near

    # --- stepping

    def step(self, t: float, dt: float, speed: float, turn_rate: float) -> list[tuple[str, str]]:
        self._time = t
        events: list[tuple[str, str]] = []
        x0, y0, h0 = self.x, self.y, self.heading
        self.heading = _wrap(h0 + turn_rate * dt)
        mid = h0 + 0.5 * turn_rate * dt
        self.x += speed * math.cos(mid) * dt
        self.y += speed * math.sin(mid) * dt
        self._resolve_collisions()
        self.speed = ((self.x - x0) * math.cos(mid) + (self.y - y0) * math.sin(mid)) / dt
        self.turn_rate = _wrap(self.heading - h0) / dt
        if self.captured:
            self._carry_ball(dt, events)
        else:
            self._roll_ball(dt)
            self._touch_ball(events)
        return events

    def _outline(self, with_ball: bool = False) -> tuple[tuple[float, float, float], ...]:
        """Body-frame points (x, y, radius) that must stay clear of walls and the speaker."""
        c = self.cfg
        f, r, w = c.body_front, c.body_rear, c.body_half_width
        pts = [(f, w, 0.0), (f, -w, 0.0), (r, w, 0.0), (r, -w, 0.0), (0.0, w, 0.0), (0.0, -w, 0.0)]
        pts.append((c.nose_reach, 0.0, 0.02))
        if with_ball:
            pts.append((c.capture_offset, 0.0, c.ball_radius))
        return tuple(pts)

    def _resolve_collisions(self) -> None:
        cfg = self.cfg
        sx, sy, hx, hy = self._speaker
        # Most of the time the robot is clear of everything: check its bounding circle first.
        reach = self._reach + (cfg.ball_radius if self.captured else 0.0)
        clear_of_walls = reach < min(self.x, self.y, cfg.size - self.x, cfg.size - self.y)
        clear_of_speaker = max(abs(self.x - sx) - hx, abs(self.y - sy) - hy) > reach
        if clear_of_walls and clear_of_speaker:
            if self.captured:
                self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
            return
        # Pressed against something (pure floats: this runs every frame while the robot pushes
        # against a wall, and max() calls cost more than the comparisons).
        outline, size = self._outlines[self.captured], cfg.size
        c, s = math.cos(self.heading), math.sin(self.heading)
        for _ in range(2):  # a push off one obstacle can press into another; twice settles it
            lo_x = hi_x = lo_y = hi_y = 0.0
            x, y = self.x, self.y
            for bx, by, rad in outline:
                px, py = x + c * bx - s * by, y + s * bx + c * by  # to_world()
                # How far each wall must push this point back in.
                if rad - px > lo_x:
                    lo_x = rad - px
                if px + rad - size > hi_x:
                    hi_x = px + rad - size
                if rad - py > lo_y:
                    lo_y = rad - py
                if py + rad - size > hi_y:
                    hi_y = py + rad - size
                # Speaker box: push out along the axis of least penetration.
                pen_x = hx + rad - abs(px - sx)
                pen_y = hy + rad - abs(py - sy)
                if pen_x > 0.0 and pen_y > 0.0:
                    if pen_x < pen_y:
                        lo_x, hi_x = (
                            (max(lo_x, pen_x), hi_x) if px > sx else (lo_x, max(hi_x, pen_x))
                        )
                    else:
                        lo_y, hi_y = (
                            (max(lo_y, pen_y), hi_y) if py > sy else (lo_y, max(hi_y, pen_y))
                        )
            if lo_x == hi_x and lo_y == hi_y:
                break  # no push: a second pass from the same place would find none either
            self.x += lo_x - hi_x
            self.y += lo_y - hi_y
        if self.captured:
            self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)

    def _roll_ball(self, dt: float) -> None:
        cfg = self.cfg
        v = math.hypot(self.ball_vx, self.ball_vy)
        if v > 0.0:
            scale = max(v - cfg.ball_deceleration * dt, 0.0) / v
            scale = min(scale, cfg.ball_max_speed / v)
            self.ball_vx *= scale
            self.ball_vy *= scale
        self.ball_x += self.ball_vx * dt
        self.ball_y += self.ball_vy * dt
        r, e = cfg.ball_radius, cfg.ball_wall_restitution
        if self.ball_x < r or self.ball_x > cfg.size - r:
            self.ball_x = min(max(self.ball_x, r), cfg.size - r)
            self.ball_vx = -e * self.ball_vx
        if self.ball_y < r or self.ball_y > cfg.size - r:
            self.ball_y = min(max(self.ball_y, r), cfg.size - r)
            self.ball_vy = -e * self.ball_vy
        # Speaker box: circle against the box, reflect the normal component.
        sx, sy, hx, hy = self._speaker
        qx = min(max(self.ball_x, sx - hx), sx + hx)
        qy = min(max(self.ball_y, sy - hy), sy + hy)
        dx, dy = self.ball_x - qx, self.ball_y - qy
        d = math.hypot(dx, dy)
        if 0.0 < d < r:
            nx, ny = dx / d, dy / d
            self.ball_x, self.ball_y = qx + nx * r, qy + ny * r
            vn = self.ball_vx * nx + self.ball_vy * ny
            if vn < 0.0:
                self.ball_vx -= (1.0 + e) * vn * nx
                self.ball_vy -= (1.0 + e) * vn * ny

    def _touch_ball(self, events: list[tuple[str, str]]) -> None:
        """Ball on the trunk: caught between the fore limbs if slow and centred, else pushed."""
        cfg, rng = self.cfg, self._rng
        r = cfg.ball_radius
        gx, gy = self.ball_x - self.x, self.ball_y - self.y
        if gx * gx + gy * gy > self._touch_reach:
            return  # beyond the trunk's corners by more than the ball's radius (most frames)
        px, py = self.to_body(self.ball_x, self.ball_y)
        qx = min(max(px, cfg.body_rear), cfg.body_front)
        qy = min(max(py, -cfg.body_half_width), cfg.body_half_width)
        dx, dy = px - qx, py - qy
        d = math.hypot(dx, dy)
        if d >= r:
            return
        nx, ny = (dx / d, dy / d) if d > 1e-9 else (1.0, 0.0)
        # Velocities in the body frame: the trunk's at the contact point and the ball's.
        c, s = math.cos(self.heading), math.sin(self.heading)
        rvx, rvy = self.speed - self.turn_rate * qy, self.turn_rate * qx
        bvx, bvy = c * self.ball_vx + s * self.ball_vy, -s * self.ball_vx + c * self.ball_vy
        closing = (rvx - bvx) * nx + (rvy - bvy) * ny
        in_mouth = px > cfg.body_front and abs(py) < cfg.mouth_half_width
        can_catch = in_mouth and closing > -0.01 and self._time >= self._capture_blocked_until
        if can_catch and rng.random() < self._capture_probability(closing):
            self.captured = True
            self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
            events.append(("ball_captured", f"{closing:.3f} m/s"))
            return
        # Not caught: separate the ball and, if the trunk was closing on it, knock it away.
        sep_x, sep_y = self.to_world(qx + nx * r, qy + ny * r)
        self.ball_x, self.ball_y = sep_x, sep_y
        self._roll_ball(0.0)  # keep it inside the walls and out of the speaker
        if abs(self.ball_x - sep_x) + abs(self.ball_y - sep_y) > 1e-9:
            # Pinned against a wall or the speaker: the ball stops the robot instead.
            self.x += self.ball_x - sep_x
            self.y += self.ball_y - sep_y
            self.speed = 0.0
            self.ball_vx = self.ball_vy = 0.0
            self._resolve_collisions()
            return
        if closing > 0.0:
            kick = rng.normal(0.0, cfg.push_spread * closing)
            bvx += (1.0 + cfg.push_restitution) * closing * nx - ny * kick
            bvy += (1.0 + cfg.push_restitution) * closing * ny + nx * kick
            self.ball_vx, self.ball_vy = c * bvx - s * bvy, s * bvx + c * bvy
            if closing > 0.01:
                events.append(("ball_pushed", f"{closing:.3f} m/s"))

    def _capture_probability(self, closing: float) -> float:
        cfg = self.cfg
        if closing <= cfg.capture_soft_speed:
            return 1.0
        frac = (closing - cfg.capture_soft_speed) / (
            cfg.capture_hard_speed - cfg.capture_soft_speed
        )
        return max(1.0 - frac * (1.0 - cfg.capture_min_probability), cfg.capture_min_probability)

    def _carry_ball(self, dt: float, events: list[tuple[str, str]]) -> None:
        """A captured ball moves with the robot; it rolls out faster when walking or turning."""
        cfg, rng = self.cfg, self._rng
        self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
        fwd = self.speed / cfg.walk_max_forward
        rate = cfg.loss_rate_walk * max(fwd, 0.0) ** 2
        rate += cfg.loss_rate_turn * (self.turn_rate / cfg.turn_max) ** 2
        if self.speed < -1e-3:
            rate += cfg.loss_rate_backward
        if rng.random() >= rate * dt:
            return
        self.captured = False
        self._capture_blocked_until = self._time + cfg.recapture_delay
        # It rolls out sideways, to the outside of a turn (random side when going straight), a bit
        # ahead of the robot.
        side = (
            -math.copysign(1.0, self.turn_rate)
            if abs(self.turn_rate) > 0.05
            else rng.choice((-1.0, 1.0))
        )
        lateral = side * rng.uniform(0.15, 0.35)
        forward = max(self.speed, 0.0) + rng.uniform(0.0, 0.1)
        c, s = math.cos(self.heading), math.sin(self.heading)
        vx, vy = forward, lateral + self.turn_rate * cfg.capture_offset
        self.ball_vx, self.ball_vy = c * vx - s * vy, s * vx + c * vy
        events.append(("ball_lost", "left" if side > 0 else "right"))


def _wrap(a: float) -> float:
    """Angle into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
