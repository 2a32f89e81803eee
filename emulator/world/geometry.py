"""The room's geometry: pose maths and ray casting.

Frames: the world is the room floor, origin in the south-west corner, x east, y north, z up,
headings counter-clockwise from +x. The robot's body frame has x forward, y left, z up, origin at
the trunk centre. A positive pitch raises the nose. All pose maths of the emulator lives here
(camera, ears, IR sensors and loudspeaker all hang off :func:`head_frame` / :func:`body_frame`);
rays are cast against the walls, the floor and the solids (:class:`Box`, :class:`Cylinder`,
:class:`Sphere`) with :func:`cast`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from emulator.world.config import RoomConfig, Vec3

__all__ = [
    "Box",
    "Cylinder",
    "Solid",
    "Sphere",
    "Surface",
    "Vec3",
    "body_frame",
    "cast",
    "closer",
    "head_frame",
    "offsets",
    "quaternion",
    "room_hit",
    "rot_pitch",
    "rot_z",
    "scenery",
    "solids",
    "wall_exit",
]


def rot_z(a: float) -> np.ndarray:
    """Yaw by ``a`` (counter-clockwise seen from above)."""
    c, s = math.cos(a), math.sin(a)
    # (a flat tuple reshaped: the same C-ordered matrix as nested lists give, in half the time)
    return np.array((c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)).reshape(3, 3)


def rot_pitch(a: float) -> np.ndarray:
    """Pitch about the frame's y (left) axis; positive raises the nose (+x towards +z)."""
    c, s = math.cos(a), math.sin(a)
    return np.array((c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c)).reshape(3, 3)


def _rotation(
    make: Callable[[float], np.ndarray], memo: dict[float | tuple[float], np.ndarray], a: float
) -> np.ndarray:
    """``make(a)``, read-only, remembered: the head joints and the heading mostly keep their
    angles from one pose to the next. (A zero is keyed with its sign, whose rotation differs.)"""
    key: float | tuple[float] = a if a != 0.0 else (math.copysign(1.0, a),)
    r = memo.get(key)
    if r is None:
        if len(memo) >= _ROTATIONS_KEPT:
            memo.clear()
        r = memo[key] = make(a)
        r.setflags(write=False)
    return r


_ROTATIONS_KEPT = 64  # per kind: a few head angles and headings
_ROT_Z: dict[float | tuple[float], np.ndarray] = {}
_ROT_PITCH: dict[float | tuple[float], np.ndarray] = {}


def body_frame(
    x: float, y: float, heading: float, height: float, pitch: float
) -> tuple[np.ndarray, np.ndarray]:
    """The trunk's origin and rotation (columns = body axes in the world)."""
    return np.array([x, y, height]), _rotation(rot_z, _ROT_Z, heading) @ _rotation(
        rot_pitch, _ROT_PITCH, pitch
    )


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
    neck_base, neck_up = offsets(cfg)[:2]
    r_neck = r_body @ _rotation(rot_pitch, _ROT_PITCH, neck)
    origin = p_body + r_body @ neck_base + r_neck @ neck_up
    pan, tilt = _rotation(rot_z, _ROT_Z, head_pan), _rotation(rot_pitch, _ROT_PITCH, head_tilt)
    return origin, r_neck @ pan @ tilt


def quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)`` (``w >= 0``) of the rotation matrix ``r``
    (Shepperd's method: the largest of the four squares is taken first, so it stays accurate
    for every angle)."""
    m = np.asarray(r, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > max(m[0, 0], m[1, 1], m[2, 2]):
        s = 2.0 * math.sqrt(1.0 + trace)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 + m[0, 0] - m[1, 1] - m[2, 2], 0.0))
        q = (s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] >= m[2, 2]:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] + m[1, 1] - m[2, 2], 0.0))
        q = ((m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 - m[0, 0] - m[1, 1] + m[2, 2], 0.0))
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s)
    norm = math.copysign(math.sqrt(sum(v * v for v in q)), q[3] or 1.0)
    x, y, z, w = (float(v / norm) for v in q)
    return (x, y, z, w)


def offsets(cfg: RoomConfig) -> tuple[np.ndarray, ...]:
    """``cfg``'s fixed body vectors as read-only arrays, made once (the pose needs them every
    cycle the robot moves): the neck base, the neck (up its axis), the camera in the head."""
    global _last_offsets
    last = _last_offsets  # one read: emulators in other threads may replace it meanwhile
    if last is None or last[0] is not cfg:
        vectors = (
            np.asarray(cfg.neck_base),
            np.array([0.0, 0.0, cfg.neck_length]),
            np.asarray(cfg.camera_offset),
        )
        for v in vectors:
            v.setflags(write=False)
        last = _last_offsets = (cfg, vectors)
    return last[1]


_last_offsets: tuple[RoomConfig, tuple[np.ndarray, ...]] | None = None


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
_BACKGROUND_ID, _FLOOR_ID, _WALL_ID = (int(s) for s in (_BACKGROUND, _FLOOR, _WALL))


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
    shape = np.broadcast(*origin, *direction).shape
    if math.prod(shape) > _FEW_RAYS or np.result_type(*origin, *direction) != np.float64:
        t, surface = room_hit(cfg, origin, direction)
        for solid in solids(cfg, ball):
            closer(t, surface, solid.hit(origin, direction, dir_sq), solid.surface)
        return t, surface
    # A few rays (the IR sensors' three, every 48 ms): the room in plain floats, by the same IEEE
    # operations as room_hit (a dozen numpy calls on three elements cost far more).
    rays = list(zip(*(_floats(v, shape) for v in (*origin, *direction)), strict=True))
    hits = [_room_hit_ray(cfg, *ray) for ray in rays]
    t = np.array([hit[0] for hit in hits]).reshape(shape)
    surface = np.array([hit[1] for hit in hits], np.uint8).reshape(shape)
    # Then, in plain floats too, which objects they could reach before the room: most reach none,
    # and a hit test costs far more than the check (once per ray: the near and far IR sensors
    # cast the same one).
    segments = dict.fromkeys(
        (ray[:3], ray[3:], hit[0]) for ray, hit in zip(rays, hits, strict=True)
    )
    for solid in solids(cfg, ball):
        lo, hi = solid.bounds
        grown = tuple((a - _SLACK, b + _SLACK) for a, b in zip(lo, hi, strict=True))
        if any(_meets_box(grown, *seg) for seg in segments):
            closer(t, surface, solid.hit(origin, direction, dir_sq), solid.surface)
    return t, surface


_FEW_RAYS = 8
# m and relative: a segment that misses the box grown by this misses the object, even allowing
# for rounding in its hit test (float32 rays included).
_SLACK = 1e-3


def _floats(v: np.ndarray | float, shape: tuple[int, ...]) -> list[float]:
    """A ray coordinate as one float per ray (np.broadcast_to only when it must)."""
    if isinstance(v, np.ndarray) and v.shape == shape:
        return v.ravel().tolist()
    return np.broadcast_to(v, shape).ravel().tolist()


def _room_hit_ray(
    cfg: RoomConfig, ox: float, oy: float, oz: float, dx: float, dy: float, dz: float
) -> tuple[float, int]:
    """:func:`room_hit` of one float64 ray, bit for bit: ``(t, surface)``."""
    size = cfg.size
    # wall_exit's steps: the exit through the x walls, through the y walls, the nearer, its height.
    z = _divide(1.0, dx)
    t = _maximum(z * (size - ox), z * -ox)
    z = _divide(1.0, dy)
    t = _minimum(t, _maximum(z * (size - oy), z * -oy))
    z = t * dz + oz
    surface = _WALL_ID
    if z >= cfg.wall_height:
        t, surface = math.inf, _BACKGROUND_ID
    if z <= 0.0:
        t, surface = _divide(-oz, dz), _FLOOR_ID
    return t, surface


def _divide(a: float, b: float) -> float:
    """``a / b`` as numpy divides float64: a zero divisor gives inf or nan, not an error."""
    if b == 0.0:
        with np.errstate(divide="ignore", invalid="ignore"):
            return float(np.float64(a) / np.float64(b))
    return a / b


def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats: nan if either is."""
    return a if a >= b or a != a else b


def _minimum(a: float, b: float) -> float:
    """``np.minimum`` of two floats: nan if either is."""
    return a if a <= b or a != a else b


def _meets_box(grown: tuple[tuple[float, float], ...], o: Vec3, d: Vec3, end: float) -> bool:
    """Whether the segment ``o + s * d``, ``0 <= s <= end``, meets the box ``grown`` (its
    (lo, hi) per axis, grown by ``_SLACK``); True when unsure (infinite or undefined values),
    since True only means "run the exact test"."""
    if not math.isfinite(end):
        return True
    lo_s, hi_s = 0.0, end * (1.0 + _SLACK) + _SLACK
    for (lo, hi), oa, da in zip(grown, o, d, strict=True):
        if abs(da) < 1e-12:
            if not lo <= oa <= hi:
                return False
            continue
        s0, s1 = (lo - oa) / da, (hi - oa) / da
        if s0 > s1:
            s0, s1 = s1, s0
        # (comparisons rather than max() and min(): the same choices, at a fraction of the cost)
        if s0 > lo_s:
            lo_s = s0
        if s1 < hi_s:
            hi_s = s1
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
