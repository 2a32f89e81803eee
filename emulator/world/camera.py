"""The ERS-7 camera: ray-cast frames of the room, and the two URBI image encodings.

Rendering is vectorised over pixels: each size keeps its camera-frame ray directions and scratch
arrays, one matrix product turns the rays into world rays, and a small colour table (palette label
x brightness level, the lighting already applied) turns brightness-table indices into BGR in one
lookup. The bare room (walls, carpet tiles, the lab beyond) is classified in place, only in the rows
that can see more than a wall; the objects (speaker, experimenter, ball) are ray cast only inside
their image footprints. Every pixel comes out as a full :func:`emulator.world.geometry.cast` of the
frame would make it (``tests/emulator/test_fast_paths.py`` checks). Sensor noise comes from a
pre-drawn bank read at a random offset each frame. A robot standing still sees the same scene frame
after frame, so the last noise-free frame is kept and only its noise is drawn anew.

:class:`RasterCamera` renders the same scene by rasterising it instead (planes by homography,
convex solids by hull), within golden fidelity bounds of this ray caster but not bit for bit; it is
kept for comparison and is not the default (its docstring says why).

Dim light lowers brightness and saturation and raises noise, so a fixed colour segmentation finds
fewer pink pixels on the same ball at the same distance (the effect behind the paper's Fig. 8).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from emulator.errors import ConfigError
from emulator.world import raster
from emulator.world.config import Lighting, RoomConfig, Vec3
from emulator.world.geometry import Solid, Sphere, Surface, closer, scenery, wall_exit
from protocols import ers7
from protocols.errors import BadArgument

__all__ = ["MAX_SIZE", "Camera", "Exposure", "RasterCamera", "encode_jpeg", "to_ycbcr"]

#: The largest frame rendered: Tekkotsu's reconstructed double layer.
MAX_SIZE = ers7.CAMERA.tekkotsu_layers[-1]

# Palette (BGR albedo in bright light). Index = label used by the renderer.
_BACKGROUND, _FLOOR, _FLOOR_ALT, _SHADOW, _WALL = 0, 1, 2, 3, 4
_SPEAKER, _LEGS, _SHIRT, _HEAD, _BALL = 5, 6, 7, 8, 9
_PALETTE = np.array(
    [
        (150, 140, 130),  # lab beyond the walls
        (150, 175, 190),  # beige carpet
        (140, 163, 178),  # carpet tiles, alternate
        (85, 100, 110),  # the ball's shadow
        (215, 220, 220),  # white walls
        (45, 42, 40),  # black speaker box
        (70, 55, 50),  # experimenter's trousers
        (170, 95, 40),  # experimenter's blue shirt
        (130, 160, 205),  # skin
        (180, 90, 255),  # the pink ball
    ],
    dtype=np.float64,
)
_SURFACE_LABEL = np.array([_BACKGROUND, _FLOOR, _WALL, _SPEAKER, _LEGS, _BALL], dtype=np.uint8)
assert len(_SURFACE_LABEL) == len(Surface)
assert _FLOOR_ALT == _FLOOR + 1  # the bare room's levels add 1 to the floor's label on alt tiles

_LEVELS = 128  # brightness steps in the colour table
_SHADE_MAX = 1.25  # brightest shade the table holds (a lit ball top)
_TILE = 0.15  # carpet tile size, m
_SHIRT_FROM, _HEAD_FROM = 0.85, 1.45  # m: the experimenter's shirt and head start this high
_LIGHT_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])  # ceiling lamp
_BANK = MAX_SIZE[0] * MAX_SIZE[1] * 3 + 65536  # noise values per bank
_NEAR = 1e-3  # m: the near plane for footprints of objects reaching behind the camera
_TAN_HALF_FOV = (math.tan(ers7.CAMERA.fov[0] / 2), math.tan(ers7.CAMERA.fov[1] / 2))
_SEC_HALF_FOV = tuple(math.sqrt(1.0 + t * t) for t in _TAN_HALF_FOV)

Rect = tuple[slice, slice]  # rows, columns


def _bounding(rects: Iterable[Rect]) -> Rect:
    """The smallest rectangle holding all of ``rects``."""
    rows, cols = zip(*rects, strict=True)
    return (
        slice(min(r.start for r in rows), max(r.stop for r in rows)),
        slice(min(c.start for c in cols), max(c.stop for c in cols)),
    )


def _shift(rect: Rect, region: Rect) -> Rect:
    """``rect`` relative to ``region``'s top-left corner."""
    r, c = region[0].start, region[1].start
    return slice(rect[0].start - r, rect[0].stop - r), slice(rect[1].start - c, rect[1].stop - c)


def _scene_key(
    origin: np.ndarray, rotation: np.ndarray, ball: Vec3, light: str, width: int, height: int
) -> tuple:
    """Everything a noise-free frame depends on, compared exactly: the pose's values as bytes
    (a pose that differs in the last bit renders anew) and the ball's repr (its numbers' types
    matter too: the ball's hit test computes with them)."""
    o = np.ascontiguousarray(origin, dtype=np.float64)
    r = np.ascontiguousarray(rotation, dtype=np.float64)
    return (o.tobytes(), r.tobytes(), repr(ball), light, width, height)


def _may_see(bounds: tuple[Vec3, Vec3], origin: Vec3, axes: list[list[float]]) -> bool:
    """False if a box is surely out of view: its bounding sphere lies behind the near plane or
    beyond a side of the view (a cheap test that spares most boxes :meth:`Camera._footprint`)."""
    (x0, y0, z0), (x1, y1, z1) = bounds
    ox, oy, oz = origin
    px, py, pz = 0.5 * (x0 + x1) - ox, 0.5 * (y0 + y1) - oy, 0.5 * (z0 + z1) - oz
    radius = 0.5 * math.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2) * 1.001 + 1e-9
    (ax, bx, cx), (ay, by, cy), (az, bz, cz) = axes  # columns: forward, left, up
    fwd = ax * px + ay * py + az * pz
    tx, ty = _TAN_HALF_FOV
    return (
        fwd + radius > _NEAR
        and abs(bx * px + by * py + bz * pz) - tx * fwd <= radius * _SEC_HALF_FOV[0]
        and abs(cx * px + cy * py + cz * pz) - ty * fwd <= radius * _SEC_HALF_FOV[1]
    )


def _pixel_rect(points: list[Vec3], width: int, height: int) -> Rect | None:
    """The pixels (rows, columns) around camera-frame points in front of the camera, with a pixel
    to spare each side (rounding never loses one); None if that is outside the frame."""
    su = width / 2 / _TAN_HALF_FOV[0]
    sv = height / 2 / _TAN_HALF_FOV[1]
    cols = [width / 2 - su * py / px for px, py, _ in points]
    rows = [height / 2 - sv * pz / px for px, _, pz in points]
    c0, c1 = max(math.floor(min(cols)) - 1, 0), min(math.ceil(max(cols)) + 1, width)
    r0, r1 = max(math.floor(min(rows)) - 1, 0), min(math.ceil(max(rows)) + 1, height)
    if c0 >= c1 or r0 >= r1:
        return None
    return (slice(r0, r1), slice(c0, c1))


class _Rays:
    """Per frame size: camera-frame ray directions (3, H*W) and, per pixel (H, W), their squared
    lengths, the vignetting factor and the brightness level it gives; plus the arrays a frame is
    rendered in, reused from frame to frame (numpy's allocations would cost as much as the maths).
    """

    def __init__(self, width: int, height: int) -> None:
        u = (np.arange(width) + 0.5) / width * 2.0 - 1.0  # -1 (left) .. 1 (right)
        v = (np.arange(height) + 0.5) / height * 2.0 - 1.0  # -1 (top) .. 1 (bottom)
        uu, vv = np.meshgrid(u, v)
        y = -uu * _TAN_HALF_FOV[0]
        z = -vv * _TAN_HALF_FOV[1]
        dirs = np.stack([np.ones_like(y), y, z]).reshape(3, -1).astype(np.float32)
        self.dirs = np.ascontiguousarray(dirs)
        self.dir_sq = (dirs**2).sum(axis=0).astype(np.float32).reshape(height, width)
        # cos^4 falloff, softened: the ERS-7 image is visibly darker in the corners.
        self.vignette = (1.0 - 0.5 * (1.0 - 1.0 / self.dir_sq**2)).astype(np.float32)
        # Brightness-table index = label * _LEVELS + this (int16: the indices stay below 1280).
        self.level = (self.vignette * ((_LEVELS - 1) / _SHADE_MAX)).astype(np.int16)
        self.wall_level = self.level + np.int16(_WALL * _LEVELS)
        shape = (height, width)
        self.d = np.empty((3, width * height), np.float32)  # world ray directions
        self.exit = np.empty(shape, np.float32)  # distance to the walls' line (wall_exit)
        self.floor_t = np.empty(shape, np.float32)  # distance to the floor's plane
        self.scratch = np.empty(shape, np.float32)
        self.over = np.empty(shape, bool)  # over the walls: the background
        self.sees_over = False  # whether `over` was worked out for this frame (else none is)
        self.floor = np.empty(shape, bool)  # on the floor
        self.tiles = np.empty((2, *shape), np.int16)
        self.levels = np.empty(shape, np.int16)
        self.bgra = np.empty(shape, np.uint32)


@dataclass(frozen=True, slots=True)
class Exposure:
    """One frame taken and not yet rendered (:meth:`Camera.expose`): the camera pose, the ball,
    the light, the size and the frame's sensor noise (an offset into the light's bank)."""

    origin: np.ndarray
    rotation: np.ndarray
    ball: Vec3
    light: str
    width: int
    height: int
    noise_offset: int


class Camera:
    """Renders BGR frames of the room from a camera pose. Caches per frame size and lighting."""

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        self._cfg = cfg
        self._rng = rng
        self._scenery = scenery(cfg)
        self._rays: dict[tuple[int, int], _Rays] = {}
        self._tables: dict[str, np.ndarray] = {}
        self._noise: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        # The last frame before noise, and what it was rendered from (see _scene_key).
        self._last: tuple[tuple, np.ndarray] | None = None

    def render(
        self,
        origin: np.ndarray,
        rotation: np.ndarray,
        ball: tuple[float, float, float],
        light: str,
        width: int,
        height: int,
    ) -> np.ndarray:
        """One (height, width, 3) uint8 BGR frame seen from ``origin`` looking along
        ``rotation[:, 0]`` (``rotation[:, 2]`` is the image's up): :meth:`develop` of
        :meth:`expose`."""
        return self.develop(self.expose(origin, rotation, ball, light, width, height))

    def expose(
        self,
        origin: np.ndarray,
        rotation: np.ndarray,
        ball: tuple[float, float, float],
        light: str,
        width: int,
        height: int,
    ) -> Exposure:
        """Take a frame without rendering it: the scene and this frame's sensor noise, drawn now
        (what :meth:`render` draws), so that :meth:`develop` makes the same pixels whenever it
        runs, or never. Raises :class:`~emulator.errors.ConfigError` for an unknown light and
        :class:`~protocols.errors.BadArgument` for a size outside 1x1..MAX_SIZE."""
        self._table(light)  # validates the light name first
        self._rays_for(width, height)  # and the size
        offset = self._draw_noise(light, width * height * 3)
        # The world never changes a pose's arrays in place, and the ball's numbers stay as they
        # are (their types are part of the scene: see _scene_key).
        return Exposure(origin, rotation, ball, light, width, height, offset)

    def develop(self, shot: Exposure) -> np.ndarray:
        """The (height, width, 3) uint8 BGR frame of an exposure (a new array)."""
        origin, rotation, ball, light = shot.origin, shot.rotation, shot.ball, shot.light
        width, height = shot.width, shot.height
        key = _scene_key(origin, rotation, ball, light, width, height)
        if self._last is not None and self._last[0] == key:
            return self._add_noise(self._last[1], light, shot.noise_offset)
        bgr = self._render_scene(self._table(light), origin, rotation, ball, width, height)
        self._last = (key, bgr)  # never handed out: _add_noise returns a new array
        return self._add_noise(bgr, light, shot.noise_offset)

    def labels(
        self, origin: np.ndarray, rotation: np.ndarray, ball: Vec3, width: int, height: int
    ) -> np.ndarray:
        """The palette label of every pixel, (height, width) uint8 (what the fidelity tests
        compare between renderers)."""
        level = self._scene_levels(origin, rotation, ball, width, height)
        return (level // _LEVELS).astype(np.uint8)

    def noise_free(
        self,
        origin: np.ndarray,
        rotation: np.ndarray,
        ball: Vec3,
        light: str,
        width: int,
        height: int,
    ) -> np.ndarray:
        """The frame :meth:`render` makes, before sensor noise (a new array)."""
        return self._render_scene(self._table(light), origin, rotation, ball, width, height)

    def _render_scene(
        self,
        table: np.ndarray,
        origin: np.ndarray,
        rotation: np.ndarray,
        ball: Vec3,
        width: int,
        height: int,
    ) -> np.ndarray:
        """The frame before sensor noise (a new array)."""
        level = self._scene_levels(origin, rotation, ball, width, height)
        bgra = self._rays[width, height].bgra
        np.take(table, level, out=bgra, mode="wrap")  # every level is in range (wrap: fastest)
        return cv2.cvtColor(bgra.view(np.uint8).reshape(height, width, 4), cv2.COLOR_BGRA2BGR)

    def _scene_levels(
        self, origin: np.ndarray, rotation: np.ndarray, ball: Vec3, width: int, height: int
    ) -> np.ndarray:
        """Brightness-table indices of every pixel (the size's reused ``levels`` array)."""
        rays, o = self._view(origin, width, height)
        axes = rotation.tolist()
        objects = self._objects(ball)
        rects = self._footprints(objects, o, axes, width, height)
        r = 0.9 * self._cfg.ball_radius  # the ball's shadow on the carpet (maybe without it)
        disc = ((ball[0] - r, ball[1] - r, 0.0), (ball[0] + r, ball[1] + r, 0.0))
        shadow = self._footprint(disc, o, axes, width, height) if _may_see(disc, o, axes) else None
        # Where objects (or the shadow) may show, the smallest rectangle holding every footprint
        # (they may overlap) is traced exactly, from the rays and room distances _room_levels
        # leaves there.
        shown = [*rects.values(), *([shadow] if shadow is not None else [])]
        region = _bounding(shown) if shown else None
        level = self._room_levels(rays, o, rotation, axes, region)
        d = rays.d.reshape(3, height, width)
        if region is not None:
            local = {s: _shift(r, region) for s, r in rects.items()}
            if shadow is not None:
                shadow = _shift(shadow, region)
            rd = d[(slice(None), *region)]
            t, surface = self._trace(rays, region, o, rd, objects, local)
            self._object_levels(level[region], rays, region, t, surface, local, shadow, o, rd, ball)
        return level

    def trace(
        self, origin: np.ndarray, rotation: np.ndarray, ball: Vec3, width: int, height: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance and :class:`Surface` seen by each pixel, (height, width) each."""
        rays, o = self._view(origin, width, height)
        axes = rotation.tolist()
        objects = self._objects(ball)
        rects = self._footprints(objects, o, axes, width, height)
        whole = (slice(0, height), slice(0, width))
        self._room_levels(rays, o, rotation, axes, whole)
        return self._trace(rays, whole, o, rays.d.reshape(3, height, width), objects, rects)

    def _view(self, origin: np.ndarray, width: int, height: int) -> tuple[_Rays, Vec3]:
        """This size's rays and scratch arrays, and the origin as floats."""
        o = (float(origin[0]), float(origin[1]), float(origin[2]))
        return self._rays_for(width, height), o

    def _room_levels(
        self,
        rays: _Rays,
        o: Vec3,
        rotation: np.ndarray,
        axes: list[list[float]],
        region: Rect | None,
    ) -> np.ndarray:
        """Brightness-table indices of the bare room at every pixel (``rays.levels``): the lab
        over the walls, the walls, carpet tiles on the floor. The same sums as the tiles' and
        :func:`emulator.world.geometry.room_hit` (so the same pixels), done in place and only
        where they can matter: rows that may see over the walls, the floor or an object
        (``region``, where the world rays ``rays.d`` and the room distances are left for
        :meth:`_trace`); every other pixel sees a wall."""
        cfg = self._cfg
        height, width = rays.levels.shape
        size, top = cfg.size, cfg.wall_height
        ground = self._footprint(((0.0, 0.0, 0.0), (size, size, 0.0)), o, axes, width, height)
        # Over the walls means through the room's open top, while the camera is below it (a
        # view whose rays all point level or down, the usual one, sees no more than the walls).
        rz = axes[2]  # the rays' upward components: rz[0] + rz[1] * y + rz[2] * z, |y|, |z| <= tan
        if o[2] >= top:
            sky: Rect | None = (slice(0, height), slice(0, width))
        elif rz[0] + abs(rz[1]) * _TAN_HALF_FOV[0] + abs(rz[2]) * _TAN_HALF_FOV[1] <= 0.0:
            sky = None
        else:
            sky = self._footprint(((0.0, 0.0, top), (size, size, top)), o, axes, width, height)
        # No ray can pass over the walls outside the open top's footprint: without one, none is.
        rays.sees_over = sky is not None
        level = rays.levels
        np.copyto(level, rays.wall_level)
        rows = [r[0] for r in (sky, ground, region) if r is not None]
        if not rows:
            return level
        band = slice(min(r.start for r in rows), max(r.stop for r in rows))
        # The band's world rays: each is the same dot product whichever columns are multiplied.
        pixels = slice(band.start * width, band.stop * width)
        np.matmul(rotation.astype(np.float32), rays.dirs[:, pixels], out=rays.d[:, pixels])
        d = rays.d.reshape(3, height, width)
        z = rays.floor_t[band]  # the height at the walls; the floor's distance below
        wall_exit(cfg, o, d[:, band], rays.exit[band], z, rays.scratch[band])
        # A ray meeting the wall below the floor met the floor.
        np.less_equal(z, 0.0, out=rays.floor[band])
        # label = WALL, but BACKGROUND (0) over the walls and FLOOR (+1 on alternate tiles) on the
        # floor; level = label * _LEVELS + base, as integer sums over the masks.
        if rays.sees_over:
            over = np.greater_equal(z, top, out=rays.over[band])
            level[band] -= np.multiply(over, np.int16(_WALL * _LEVELS), out=rays.tiles[1][band])
        if ground is not None:
            dg = d[(slice(None), *ground)]
            ix, iy = rays.tiles[0][ground], rays.tiles[1][ground]
            with np.errstate(divide="ignore", invalid="ignore"):  # rays that never meet the floor
                t = np.divide(-o[2], dg[2], out=rays.floor_t[ground])
                for k, tile in ((0, ix), (1, iy)):
                    h = np.multiply(t, dg[k], out=rays.scratch[ground])  # where: x, then y
                    h += o[k]
                    h *= 1.0 / _TILE
                    # Carpet tiles (floor hits have x, y >= 0, so truncation is floor).
                    np.copyto(tile, h, casting="unsafe")
            alt = np.add(ix, iy, out=ix)
            alt &= 1
            alt -= _WALL - _FLOOR
            alt *= rays.floor[ground]
            alt *= _LEVELS
            level[ground] += alt
        return level

    def _trace(
        self,
        rays: _Rays,
        region: Rect,
        o: Vec3,
        d: np.ndarray,
        objects: tuple[Solid, ...],
        rects: dict[Surface, Rect],
    ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`emulator.world.geometry.cast` for the pixels of ``region`` (rays ``d``,
        (3, h, w)), from the room distances :meth:`_room_levels` left, testing each object only
        inside its footprint ``rects`` (relative to ``region``; most of the frame never sees an
        object)."""
        floor = rays.floor[region]
        t = rays.exit[region].copy()
        surface = np.full(t.shape, Surface.WALL, dtype=np.uint8)
        if rays.sees_over:
            over = rays.over[region]
            np.copyto(t, np.inf, where=over)
            np.copyto(surface, np.uint8(Surface.BACKGROUND), where=over)
        np.copyto(t, rays.floor_t[region], where=floor)
        np.copyto(surface, np.uint8(Surface.FLOOR), where=floor)
        dir_sq = rays.dir_sq[region]
        for solid in objects:
            rect = rects.get(solid.surface)
            if rect is not None:
                hits = solid.hit(o, tuple(d[(slice(None), *rect)]), dir_sq[rect])
                closer(t[rect], surface[rect], hits, solid.surface)
        return t, surface

    def _object_levels(
        self,
        level: np.ndarray,
        rays: _Rays,
        region: Rect,
        t: np.ndarray,
        surface: np.ndarray,
        rects: dict[Surface, Rect],
        shadow: Rect | None,
        o: Vec3,
        d: np.ndarray,
        ball: Vec3,
    ) -> None:
        """Brightness-table indices of ``region`` (``level``, in place) where objects show: their
        palette labels, the ball's shadow on the carpet (inside its footprint ``shadow``), the
        experimenter's shirt and head, and the ball's shading. ``t``, ``surface``, ``rects``,
        ``shadow`` and ``d`` are the region's."""
        base = rays.level[region]
        for what in (Surface.SPEAKER, Surface.PERSON):  # the ball's pixels are all shaded below
            if what in rects:
                rect = rects[what]
                lit = base[rect] + np.int16(int(_SURFACE_LABEL[what]) * _LEVELS)
                np.copyto(level[rect], lit, where=surface[rect] == what)
        if shadow is not None:
            rect = shadow
            r = self._cfg.ball_radius
            with np.errstate(invalid="ignore"):  # rays that never meet the floor
                hx = o[0] + rays.floor_t[region][rect] * d[0][rect]
                hy = o[1] + rays.floor_t[region][rect] * d[1][rect]
                dark = (hx - ball[0]) ** 2 + (hy - ball[1]) ** 2 < (0.9 * r) ** 2
            dark &= surface[rect] == Surface.FLOOR
            np.copyto(level[rect], base[rect] + np.int16(_SHADOW * _LEVELS), where=dark)
        if Surface.PERSON in rects:
            rect = rects[Surface.PERSON]
            person, z = surface[rect] == Surface.PERSON, o[2] + t[rect] * d[2][rect]
            for label, above in ((_SHIRT, _SHIRT_FROM), (_HEAD, _HEAD_FROM)):
                np.copyto(
                    level[rect], base[rect] + np.int16(label * _LEVELS), where=person & (z > above)
                )
        if Surface.BALL in rects:
            self._shade_ball(
                level, t, surface, rects[Surface.BALL], o, d, ball, rays.vignette[region]
            )

    def _shade_ball(
        self,
        level: np.ndarray,
        t: np.ndarray,
        surface: np.ndarray,
        rect: Rect,
        o: Vec3,
        d: np.ndarray,
        ball: Vec3,
        vignette: np.ndarray,
    ) -> None:
        """Lambertian shading of the ball's pixels, in place. The shade stays below _SHADE_MAX
        (vignette <= 1, ball factor <= 1.2), so the table needs no clamp."""
        on_ball = surface[rect] == Surface.BALL
        tb = np.where(on_ball, t[rect], np.float32(0.0))
        # cos(normal, light): the normal is (hit - centre) / radius.
        cos = sum((o[k] - ball[k] + tb * d[k][rect]) * _LIGHT_DIR[k] for k in range(3))
        shade = vignette[rect] * (
            0.45 + 0.75 * np.maximum(cos * (1.0 / self._cfg.ball_radius), 0.0)
        )
        lit = (shade * ((_LEVELS - 1) / _SHADE_MAX)).astype(np.int32) + np.int32(_BALL * _LEVELS)
        np.copyto(level[rect], lit, where=on_ball)

    def _objects(self, ball: Vec3) -> tuple[Solid, ...]:
        """:func:`emulator.world.geometry.solids`, the fixed ones made once."""
        return (*self._scenery, Sphere(ball, self._cfg.ball_radius))

    def _footprints(
        self, objects: tuple[Solid, ...], o: Vec3, axes: list[list[float]], width: int, height: int
    ) -> dict[Surface, Rect]:
        """The image footprint of each object that may be in view (``axes``: see _footprint)."""
        rects = {}
        for solid in objects:
            if not _may_see(solid.bounds, o, axes):
                continue
            if type(solid) is Sphere:  # the ball: the box around it would double its pixels
                rect = self._sphere_footprint(solid, o, axes, width, height)
            else:
                rect = self._footprint(solid.bounds, o, axes, width, height)
            if rect is not None:
                rects[solid.surface] = rect
        return rects

    def _draw_noise(self, light: str, size: int) -> int:
        """A frame's sensor noise: the offset of its ``size`` values in the light's bank (drawn
        on the light's first frame)."""
        self._noise_bank(light)
        return int(self._rng.integers(0, _BANK - size))

    def _add_noise(self, bgr: np.ndarray, light: str, off: int) -> np.ndarray:
        """Sensor noise: a slice of the pre-drawn bank at the exposure's offset, added with
        saturation."""
        pos, neg = self._noise_bank(light)
        n = bgr.size
        bgr = cv2.add(bgr, pos[off : off + n].reshape(bgr.shape))
        return cv2.subtract(bgr, neg[off : off + n].reshape(bgr.shape))

    @staticmethod
    def _footprint(
        bounds: tuple[Vec3, Vec3], origin: Vec3, axes: list[list[float]], width: int, height: int
    ) -> Rect | None:
        """The pixel rectangle (rows, columns) that can see an axis-aligned box; None if none can.
        ``axes`` is the camera rotation as nested lists (rows; columns: fwd, left, up).

        The box's image lies in the hull of its projected corners. A box reaching behind the camera
        is first cut at a near plane: the cut box lies in the hull of the corners in front and of
        the points where segments from those to the corners behind cross the plane. (Plain floats:
        eight points are cheaper without numpy.)"""
        (x0, y0, z0), (x1, y1, z1) = bounds
        ox, oy, oz = origin
        (ax, bx, cx), (ay, by, cy), (az, bz, cz) = axes
        # Camera coordinates of the corners: each box coordinate's share, summed per corner.
        xs = [(ax * x, bx * x, cx * x) for x in (x0 - ox, x1 - ox)]
        ys = [(ay * y, by * y, cy * y) for y in (y0 - oy, y1 - oy)]
        # A flat box (the floor, the room's open top, a shadow) has only four distinct corners.
        zs = [(az * z, bz * z, cz * z) for z in ((z0 - oz,) if z0 == z1 else (z0 - oz, z1 - oz))]
        corners = [
            (a0 + a1 + a2, b0 + b1 + b2, c0 + c1 + c2)
            for a0, b0, c0 in xs
            for a1, b1, c1 in ys
            for a2, b2, c2 in zs
        ]
        front = [c for c in corners if c[0] > _NEAR]
        if not front:
            return None  # all behind the camera
        points = front
        if len(front) < len(corners):
            behind = [c for c in corners if c[0] <= _NEAR]
            points = list(front)
            for fx, fy, fz in front:
                for bx_, by_, bz_ in behind:
                    k = (fx - _NEAR) / (fx - bx_)
                    points.append((_NEAR, fy + k * (by_ - fy), fz + k * (bz_ - fz)))
        return _pixel_rect(points, width, height)

    @staticmethod
    def _sphere_footprint(
        sphere: Sphere, origin: Vec3, axes: list[list[float]], width: int, height: int
    ) -> Rect | None:
        """The pixel rectangle that can see a sphere: the extent of its image (an ellipse), from
        the planes through the camera that touch it, rather than its bounding box's (twice the
        pixels). A sphere reaching near the camera gets its bounding box's footprint."""
        px, py, pz = (c - o for c, o in zip(sphere.centre, origin, strict=True))
        fwd, left, up = (a * px + b * py + c * pz for a, b, c in zip(*axes, strict=True))
        r = sphere.radius
        if fwd - r <= 2.0 * _NEAR:
            return Camera._footprint(sphere.bounds, origin, axes, width, height)
        # The plane side = k * fwd touches the sphere where |side - k * fwd| = r * sqrt(1 + k^2).
        f2r2 = fwd * fwd - r * r
        ks = []
        for side in (left, up):
            root = r * math.sqrt(f2r2 + side * side)
            ks.append(((fwd * side - root) / f2r2, (fwd * side + root) / f2r2))
        (l0, l1), (u0, u1) = ks
        return _pixel_rect([(1.0, l0, u0), (1.0, l1, u1)], width, height)

    def _rays_for(self, width: int, height: int) -> _Rays:
        """Pinhole rays through pixel centres, x = 1 forward (so t is depth along the axis)."""
        key = (width, height)
        if key not in self._rays:
            if not (1 <= width <= MAX_SIZE[0] and 1 <= height <= MAX_SIZE[1]):
                raise BadArgument(
                    f"camera size {width}x{height} outside 1x1..{MAX_SIZE[0]}x{MAX_SIZE[1]}"
                )
            self._rays[key] = _Rays(width, height)
        return self._rays[key]

    def _lighting(self, light: str) -> Lighting:
        try:
            return self._cfg.lights[light]
        except KeyError:
            raise ConfigError(
                f"unknown light {light!r}; known: {sorted(self._cfg.lights)}"
            ) from None

    def _table(self, light: str) -> np.ndarray:
        """(labels x levels) packed BGRA colours with the lighting applied."""
        if light not in self._tables:
            lit = self._lighting(light)
            grey = _PALETTE.mean(axis=1, keepdims=True)
            albedo = lit.gain * (grey + lit.saturation * (_PALETTE - grey))
            levels = np.arange(_LEVELS) * (_SHADE_MAX / (_LEVELS - 1))
            bgr = (
                np.clip(albedo[:, None, :] * levels[None, :, None], 0, 255)
                .round()
                .astype(np.uint32)
            )
            packed = bgr[..., 0] | (bgr[..., 1] << 8) | (bgr[..., 2] << 16) | np.uint32(255 << 24)
            self._tables[light] = packed.reshape(-1).astype("<u4")
        return self._tables[light]

    def _noise_bank(self, light: str) -> tuple[np.ndarray, np.ndarray]:
        """Non-negative and non-positive parts of Gaussian sensor noise, as two uint8 banks."""
        if light not in self._noise:
            noise = self._rng.normal(0.0, self._lighting(light).noise, _BANK).round()
            self._noise[light] = (
                np.clip(noise, 0, 255).astype(np.uint8),
                np.clip(-noise, 0, 255).astype(np.uint8),
            )
        return self._noise[light]


_PRISM = 24  # sides of the prisms standing in for the experimenter's cylinder


class RasterCamera(Camera):
    """The scene :class:`Camera` ray casts, rasterised instead; not the default.

    The carpet and the room's open top are planes, each reached from the pixels by one homography
    (its rows are linear in the pixel indices: three outer sums and a division, no ray
    casting or wall distances); the speaker box and the experimenter's three bands are convex,
    so each covers the pixel centres in the hull of its projected corners; the ball (shaded) and
    its shadow are computed per pixel inside their footprints, from the same linear forms.
    Pixels can differ from the reference's where a ray grazes an edge (the reference rounds its
    rays to float32 and casts them; the experimenter here is a 24-sided prism):
    ``tests/emulator/test_render_fidelity.py`` bounds the differences.

    Why it is not the default: it saves too little for frames that are no longer the reference's
    bit for bit (``bench/bench_world.py`` prints both side by side). A plane costs three
    broadcast sums, a division and masks over its pixels in numpy, nearly what the ray caster
    spends on the room; ``cv2.warpPerspective`` of a label texture would do a plane in a quarter
    of that, but it wakes OpenCV's thread pool, whose spinning costs more CPU than the warp saves
    unless the process runs OpenCV single-threaded.
    """

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        super().__init__(cfg, rng)
        box, person = self._scenery
        (x0, y0, z0), (x1, y1, z1) = box.bounds
        self._box_corners = np.array(
            [(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], np.float64
        )
        # The experimenter's bands as prisms of the mean radius (sides neither all inside nor all
        # outside the cylinder): legs, shirt, head.
        radius = person.radius * 0.5 * (1.0 + 1.0 / math.cos(math.pi / _PRISM))
        angles = np.arange(_PRISM) * (2 * math.pi / _PRISM)
        ring = np.stack([person.x + radius * np.cos(angles), person.y + radius * np.sin(angles)], 1)
        self._bands = []
        for z0, z1, what in (
            (0.0, _SHIRT_FROM, _LEGS),
            (_SHIRT_FROM, _HEAD_FROM, _SHIRT),
            (_HEAD_FROM, person.height, _HEAD),
        ):
            corners = np.concatenate([np.c_[ring, np.full(_PRISM, z)] for z in (z0, z1)])
            self._bands.append((z0, z1, what, corners))
        self._label_bufs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._index = np.arange(max(MAX_SIZE), dtype=np.float32)  # pixel indices, rows or columns

    def _scene_levels(
        self, origin: np.ndarray, rotation: np.ndarray, ball: Vec3, width: int, height: int
    ) -> np.ndarray:
        """Brightness-table indices of every pixel (the size's reused ``levels`` array)."""
        cfg = self._cfg
        rays, o = self._view(origin, width, height)
        key = (width, height)
        if key not in self._label_bufs:
            self._label_bufs[key] = (
                np.empty((height, width), np.uint8),
                np.empty((height, width), bool),
            )
        label, over = self._label_bufs[key]
        axes = rotation.tolist()
        a = raster.pixel_rays(rotation, _TAN_HALF_FOV, width, height)
        size, top = cfg.size, cfg.wall_height
        label.fill(_WALL)
        ground = self._footprint(((0.0, 0.0, 0.0), (size, size, 0.0)), o, axes, width, height)
        if ground is not None:
            inside, parity = self._on_plane(a, o, 0.0, ground, below=True, tiles=True)
            parity += np.uint8(_FLOOR)
            np.copyto(label[ground], parity, where=inside)
        # The lab over the walls (see Camera._room_levels): rays through the open top.
        whole = (slice(0, height), slice(0, width))
        rz = axes[2]
        sky: Rect | None
        if o[2] >= top:
            sky = whole
        elif rz[0] + abs(rz[1]) * _TAN_HALF_FOV[0] + abs(rz[2]) * _TAN_HALF_FOV[1] <= 0.0:
            sky = None
        else:
            sky = self._footprint(((0.0, 0.0, top), (size, size, top)), o, axes, width, height)
        if sky is not None:
            over.fill(False)
            # Below the top: up through the opening. Above it: all but down through it.
            inside, _ = self._on_plane(a, o, top, sky, below=o[2] >= top, tiles=False)
            if o[2] >= top:
                np.logical_not(inside, out=over[sky])
            else:
                over[sky] = inside
            np.copyto(label, _BACKGROUND, where=over)
            self._person(label, over, o, rotation, axes, width, height)
        box = self._box(label, o, rotation, axes, width, height)
        self._shadow(label, a, o, ball, axes, width, height)
        level = rays.levels
        np.multiply(label, np.int16(_LEVELS), out=level)
        level += rays.level
        self._ball(level, rays, a, o, ball, box, axes, width, height)
        return level

    def _on_plane(
        self, a: np.ndarray, o: Vec3, z: float, rect: Rect, below: bool, tiles: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """Which pixels of ``rect`` see the horizontal plane at height ``z`` inside the room's
        square (rays going down to it if ``below``, else up), as a bool mask, and with ``tiles``
        the parity of the carpet tile each sees there (else an empty array). A homography in
        float32 numpy (OpenCV's warpPerspective would wake its thread pool, which costs more
        CPU than it saves on frames this small)."""
        rows, cols = rect
        (xc, xr, x0), (yc, yr, y0), (zc, zr, z0) = raster.plane_map(a, o, z, _TILE).tolist()
        r = self._index[rows]
        c = self._index[cols]
        shape = (len(r), len(c))

        def form(fc: float, fr: float, f0: float) -> np.ndarray:
            return np.add((fr * r + f0)[:, None], fc * c, out=np.empty(shape, np.float32))

        n = np.float32(self._cfg.size / _TILE)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = form(zc, zr, z0)
            np.reciprocal(inv, out=inv)  # 1 / dz, up to a positive factor
            x = form(xc, xr, x0)
            x *= inv
            y = form(yc, yr, y0)
            y *= inv
            inside = np.less(inv, 0.0) if below else np.greater(inv, 0.0)
            inside &= x >= 0.0
            inside &= x < n
            inside &= y >= 0.0
            inside &= y < n
            if not tiles:
                return inside, np.empty(0, np.uint8)
            # Tile indices (x, y >= 0 where it matters, so truncation is floor).
            tx = x.astype(np.int16)
            tx += y.astype(np.int16)
        tx &= 1
        return inside, tx.astype(np.uint8)

    def _person(
        self,
        label: np.ndarray,
        over: np.ndarray,
        o: Vec3,
        rotation: np.ndarray,
        axes: list[list[float]],
        width: int,
        height: int,
    ) -> None:
        """The experimenter (outside the walls, so seen only ``over`` them): legs, shirt and
        head, each band a prism drawn farthest from the camera's height first (a nearer band
        hides the far side of the next)."""
        if not _may_see(self._scenery[1].bounds, o, axes):
            return
        oz = o[2]
        for _, _, what, corners in sorted(
            self._bands, key=lambda b: -max(b[0] - oz, oz - b[1], 0.0)
        ):
            drawn = self._hull(corners, o, rotation, width, height)
            if drawn is not None:
                rect, mask = drawn
                mask &= over[rect]
                np.copyto(label[rect], np.uint8(what), where=mask)

    def _box(
        self,
        label: np.ndarray,
        o: Vec3,
        rotation: np.ndarray,
        axes: list[list[float]],
        width: int,
        height: int,
    ) -> tuple[Rect, np.ndarray] | None:
        """The speaker box (inside the room, nothing but the ball before it); its pixels."""
        if not _may_see(self._scenery[0].bounds, o, axes):
            return None
        drawn = self._hull(self._box_corners, o, rotation, width, height)
        if drawn is not None:
            np.copyto(label[drawn[0]], np.uint8(_SPEAKER), where=drawn[1])
        return drawn

    @staticmethod
    def _hull(
        corners: np.ndarray, o: Vec3, rotation: np.ndarray, width: int, height: int
    ) -> tuple[Rect, np.ndarray] | None:
        """The pixels a convex solid with these vertices (N, 3) covers: rectangle and mask."""
        points = raster.camera_points(corners, o, rotation, _NEAR)
        if len(points) < 3:
            return None
        return raster.convex_mask(
            raster.project(points, _TAN_HALF_FOV, width, height), width, height
        )

    def _shadow(
        self,
        label: np.ndarray,
        a: np.ndarray,
        o: Vec3,
        ball: Vec3,
        axes: list[list[float]],
        width: int,
        height: int,
    ) -> None:
        """The ball's shadow on the carpet, cast per pixel inside its footprint."""
        r = 0.9 * self._cfg.ball_radius
        disc = ((ball[0] - r, ball[1] - r, 0.0), (ball[0] + r, ball[1] + r, 0.0))
        if not _may_see(disc, o, axes):
            return
        rect = self._footprint(disc, o, axes, width, height)
        if rect is None:
            return
        # The floor point relative to the ball: (o - ball) + t d with t = -oz / dz, i.e.
        # ((ox - bx) dz - oz dx) / dz: a homography, compared with r without dividing.
        ox, oy, oz = o[0] - ball[0], o[1] - ball[1], o[2]
        fx = ox * a[2] - oz * a[0]
        fy = oy * a[2] - oz * a[1]
        c = np.arange(rect[1].start, rect[1].stop, dtype=np.float32)
        rr = np.arange(rect[0].start, rect[0].stop, dtype=np.float32)
        nx, ny, dz = (
            np.add.outer(np.float32(f[1]) * rr + np.float32(f[2]), np.float32(f[0]) * c)
            for f in (fx, fy, a[2])
        )
        nx *= nx
        ny *= ny
        nx += ny
        dark = nx < dz * dz * np.float32(r * r)
        dark &= dz < 0.0
        view = label[rect]
        dark &= (view == _FLOOR) | (view == _FLOOR_ALT)
        np.copyto(view, np.uint8(_SHADOW), where=dark)

    def _ball(
        self,
        level: np.ndarray,
        rays: _Rays,
        a: np.ndarray,
        o: Vec3,
        ball: Vec3,
        box: tuple[Rect, np.ndarray] | None,
        axes: list[list[float]],
        width: int,
        height: int,
    ) -> None:
        """The shaded ball, cast per pixel inside its footprint (in float32, the ray's terms as
        linear forms in the pixel indices), behind the box where that is nearer."""
        radius = self._cfg.ball_radius
        sphere = Sphere(ball, radius)
        if not _may_see(sphere.bounds, o, axes):
            return
        rect = self._sphere_footprint(sphere, o, axes, width, height)
        if rect is None:
            return
        oc = [o[k] - ball[k] for k in range(3)]
        cc = oc[0] * oc[0] + oc[1] * oc[1] + oc[2] * oc[2] - radius * radius
        rows, cols = rect
        c = np.arange(cols.start, cols.stop, dtype=np.float32)
        r = np.arange(rows.start, rows.stop, dtype=np.float32)

        def linear(v: list[float], scale: float = 1.0) -> np.ndarray:
            """``scale * d . v`` at every pixel of the rectangle."""
            fc, fr, f0 = (float(x) * scale for x in v @ a)
            return np.add.outer(np.float32(fr) * r + np.float32(f0), np.float32(fc) * c)

        dir_sq = rays.dir_sq[rect]
        if cc <= 0.0:  # the camera inside the ball (pressed onto it): its far side, in float64
            d = self._rect_rays(a, rect)
            t = sphere.hit(o, d, d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            on = np.isfinite(t)
            t = np.where(on, t, 0.0).astype(np.float32)
        else:
            # The near root t = (-b - sqrt(b^2 - |d|^2 cc)) / |d|^2; both roots share a sign
            # (their product is cc / |d|^2 > 0), positive where b < 0.
            b = linear(oc)
            disc = np.multiply(b, b)
            disc -= dir_sq * np.float32(cc)
            on = disc > 0.0
            if self._ball_behind(sphere, o, axes):
                on &= b < 0.0
            np.maximum(disc, np.float32(0.0), out=disc)
            t = np.sqrt(disc, out=disc)
            t += b
            t /= dir_sq
            np.negative(t, out=t)
        if box is not None and _overlap(rect, box[0]):
            t_box = self._scenery[0].hit(o, self._rect_rays(a, rect))
            on &= ~(t_box < t)
        # Shading in brightness steps: vignette * (0.45 + 0.75 * max(cos, 0)), where
        # cos * radius = (o - centre + t d) . light.
        k = (_LEVELS - 1) / _SHADE_MAX
        shade = linear(list(_LIGHT_DIR), 0.75 * k / radius)
        shade *= t
        shade += np.float32(sum(oc[i] * _LIGHT_DIR[i] for i in range(3)) * 0.75 * k / radius)
        np.maximum(shade, np.float32(0.0), out=shade)
        shade += np.float32(0.45 * k)
        shade *= rays.vignette[rect]
        lit = shade.astype(np.int16)
        lit += np.int16(_BALL * _LEVELS)
        np.copyto(level[rect], lit, where=on)

    @staticmethod
    def _ball_behind(sphere: Sphere, o: Vec3, axes: list[list[float]]) -> bool:
        """Whether part of the ball may lie behind the camera (then some rays meet it backwards)."""
        p = [sphere.centre[k] - o[k] for k in range(3)]
        fwd = axes[0][0] * p[0] + axes[1][0] * p[1] + axes[2][0] * p[2]
        return fwd <= sphere.radius

    @staticmethod
    def _rect_rays(a: np.ndarray, rect: Rect) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World rays (x, y, z components, each (rows, columns)) of ``rect``'s pixels."""
        c = np.arange(rect[1].start, rect[1].stop, dtype=np.float64)[None, :]
        r = np.arange(rect[0].start, rect[0].stop, dtype=np.float64)[:, None]
        return tuple(a[k, 0] * c + (a[k, 1] * r + a[k, 2]) for k in range(3))  # type: ignore[return-value]


def _overlap(a: Rect, b: Rect) -> bool:
    """Whether two pixel rectangles share a pixel."""
    return (
        a[0].start < b[0].stop
        and b[0].start < a[0].stop
        and a[1].start < b[1].stop
        and b[1].start < a[1].stop
    )


def encode_jpeg(bgr: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of a BGR frame; ``quality`` is URBI's ``camera.jpegfactor`` (0..100).

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) for a frame that is not
    (H, W, 3) uint8 or a quality outside 0..100.
    """
    _check_frame(bgr)
    if (
        isinstance(quality, bool)
        or not isinstance(quality, int | np.integer)
        or not 0 <= quality <= 100
    ):
        raise BadArgument(f"JPEG quality must be an integer 0..100, got {quality!r}")
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV only fails on invalid input, checked above
        raise RuntimeError("OpenCV failed to encode the frame")
    return buf.tobytes()


_URBI_ENCODE = np.array(ers7.URBI_YCBCR.encode())


def to_ycbcr(bgr: np.ndarray) -> bytes:
    """The frame as interleaved Y, Cb, Cr bytes (URBI ``camera.format`` 0), row by row, in URBI's
    convention (:data:`protocols.ers7.URBI_YCBCR`: BT.601 studio range).

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) for a frame that is not
    (H, W, 3) uint8.
    """
    _check_frame(bgr)
    return cv2.transform(bgr, _URBI_ENCODE).tobytes()


def _check_frame(bgr: np.ndarray) -> None:
    if (
        not isinstance(bgr, np.ndarray)
        or bgr.dtype != np.uint8
        or bgr.ndim != 3
        or bgr.shape[2] != 3
    ):
        shape = getattr(bgr, "shape", None)
        raise BadArgument(
            f"expected an (H, W, 3) uint8 BGR frame, got {type(bgr).__name__} {shape}"
        )
