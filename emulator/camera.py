"""The ERS-7 camera: ray-cast frames of the room, and the two URBI image encodings.

Rendering is vectorised over pixels: each size keeps its camera-frame ray directions, one matrix
product turns them into world rays, the room's ray casting finds what each ray hits (testing each
object only inside its image footprint), and a small colour table (surface x brightness level, the
lighting already applied) turns the result into BGR in one lookup. Sensor noise comes from a
pre-drawn bank read at a random offset each frame.

Dim light lowers brightness and saturation and raises noise, so a fixed colour segmentation finds
fewer pink pixels on the same ball at the same distance (the effect behind the paper's Fig. 8).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

from protocols import ers7

from .room import Lighting, RoomConfig, Surface, Vec3, closer, room_hit, solids

__all__ = ["MAX_SIZE", "Camera", "encode_jpeg", "to_ycbcr"]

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

_LEVELS = 128  # brightness steps in the colour table
_SHADE_MAX = 1.25  # brightest shade the table holds (a lit ball top)
_TILE = 0.15  # carpet tile size, m
_LIGHT_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])  # ceiling lamp
_BANK = MAX_SIZE[0] * MAX_SIZE[1] * 3 + 65536  # noise values per bank
_NEAR = 1e-3  # m: the near plane for footprints of objects reaching behind the camera
_TAN_HALF_FOV = (math.tan(ers7.CAMERA.fov[0] / 2), math.tan(ers7.CAMERA.fov[1] / 2))


class _Rays(NamedTuple):
    """Per frame size: camera-frame ray directions (3, H*W) and, per pixel (H, W), their squared
    lengths, the vignetting factor and the brightness level it gives."""

    dirs: np.ndarray
    dir_sq: np.ndarray
    vignette: np.ndarray
    level: np.ndarray


class Camera:
    """Renders BGR frames of the room from a camera pose. Caches per frame size and lighting."""

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        self._cfg = cfg
        self._rng = rng
        self._rays: dict[tuple[int, int], _Rays] = {}
        self._tables: dict[str, np.ndarray] = {}
        self._noise: dict[str, tuple[np.ndarray, np.ndarray]] = {}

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
        ``rotation[:, 0]`` (``rotation[:, 2]`` is the image's up)."""
        table = self._table(light)  # validates the light name first
        rays, o, d = self._view(origin, rotation, width, height)
        t, surface, rects = self._trace(o, d, rays.dir_sq, origin, rotation, ball)
        label = self._label(t, surface, rects, o, d, ball)
        level = label * np.int32(_LEVELS)
        level += rays.level
        if Surface.BALL in rects:
            self._shade_ball(level, t, surface, rects[Surface.BALL], o, d, ball, rays.vignette)
        bgr = cv2.cvtColor(
            table[level].view(np.uint8).reshape(height, width, 4), cv2.COLOR_BGRA2BGR
        )
        return self._add_noise(bgr, light)

    def trace(
        self, origin: np.ndarray, rotation: np.ndarray, ball: Vec3, width: int, height: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance and :class:`Surface` seen by each pixel, (height, width) each."""
        rays, o, d = self._view(origin, rotation, width, height)
        t, surface, _ = self._trace(o, d, rays.dir_sq, origin, rotation, ball)
        return t, surface

    def _view(
        self, origin: np.ndarray, rotation: np.ndarray, width: int, height: int
    ) -> tuple[_Rays, Vec3, np.ndarray]:
        """This size's rays, the origin as floats, and the world ray directions (3, H, W)."""
        rays = self._rays_for(width, height)
        d = (rotation.astype(np.float32) @ rays.dirs).reshape(3, height, width)
        return rays, (float(origin[0]), float(origin[1]), float(origin[2])), d

    def _trace(
        self,
        o: Vec3,
        d: np.ndarray,
        dir_sq: np.ndarray,
        origin: np.ndarray,
        rotation: np.ndarray,
        ball: Vec3,
    ) -> tuple[np.ndarray, np.ndarray, dict[Surface, tuple[slice, slice]]]:
        """:func:`emulator.room.cast` for a frame, testing each object only inside its image
        footprint (most of the frame never sees it); also returns the footprints."""
        t, surface = room_hit(self._cfg, o, tuple(d))
        height, width = t.shape
        rects = {}
        for solid in solids(self._cfg, ball):
            rect = self._footprint(solid.bounds, origin, rotation, width, height)
            if rect is not None:
                rects[solid.surface] = rect
                hits = solid.hit(o, tuple(d[(slice(None), *rect)]), dir_sq[rect])
                closer(t[rect], surface[rect], hits, solid.surface)
        return t, surface, rects

    def _label(
        self,
        t: np.ndarray,
        surface: np.ndarray,
        rects: dict[Surface, tuple[slice, slice]],
        o: tuple[float, float, float],
        d: np.ndarray,
        ball: tuple[float, float, float],
    ) -> np.ndarray:
        """Palette labels: surfaces refined into carpet tiles, the ball's shadow, shirt and head."""
        label = np.take(_SURFACE_LABEL, surface)
        floor = surface == Surface.FLOOR
        with np.errstate(invalid="ignore"):  # rays into the background have t = inf
            hx, hy = o[0] + t * d[0], o[1] + t * d[1]
            # Carpet tiles (floor hits have x, y >= 0, so truncation is floor).
            alt = (
                (hx * (1.0 / _TILE)).astype(np.int32) + (hy * (1.0 / _TILE)).astype(np.int32)
            ) & 1
        np.copyto(label, np.uint8(_FLOOR_ALT), where=floor & alt.astype(bool))
        r = self._cfg.ball_radius
        if Surface.BALL in rects:  # the ball's box reaches the floor, so it covers the shadow too
            rect = rects[Surface.BALL]
            dark = (hx[rect] - ball[0]) ** 2 + (hy[rect] - ball[1]) ** 2 < (0.9 * r) ** 2
            np.copyto(label[rect], np.uint8(_SHADOW), where=floor[rect] & dark)
        if Surface.PERSON in rects:
            rect = rects[Surface.PERSON]
            person, z = surface[rect] == Surface.PERSON, o[2] + t[rect] * d[2][rect]
            np.copyto(label[rect], np.uint8(_SHIRT), where=person & (z > 0.85))
            np.copyto(label[rect], np.uint8(_HEAD), where=person & (z > 1.45))
        return label

    def _shade_ball(
        self,
        level: np.ndarray,
        t: np.ndarray,
        surface: np.ndarray,
        rect: tuple[slice, slice],
        o: tuple[float, float, float],
        d: np.ndarray,
        ball: tuple[float, float, float],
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

    def _add_noise(self, bgr: np.ndarray, light: str) -> np.ndarray:
        """Sensor noise: a slice of the pre-drawn bank at a random offset, added with saturation."""
        pos, neg = self._noise_bank(light)
        n = bgr.size
        off = int(self._rng.integers(0, _BANK - n))
        bgr = cv2.add(bgr, pos[off : off + n].reshape(bgr.shape))
        return cv2.subtract(bgr, neg[off : off + n].reshape(bgr.shape))

    @staticmethod
    def _footprint(
        bounds: tuple[Vec3, Vec3],
        origin: np.ndarray,
        rotation: np.ndarray,
        width: int,
        height: int,
    ) -> tuple[slice, slice] | None:
        """The pixel rectangle (rows, columns) that can see an axis-aligned box; None if none can.

        The box's image lies in the hull of its projected corners. A box reaching behind the camera
        is first cut at a near plane: the cut box lies in the hull of the corners in front and of
        the points where segments from those to the corners behind cross the plane. (Plain floats:
        eight points are cheaper without numpy.)"""
        (x0, y0, z0), (x1, y1, z1) = bounds
        ox, oy, oz = (float(v) for v in origin)
        (ax, bx, cx), (ay, by, cy), (az, bz, cz) = rotation.tolist()  # columns: fwd, left, up
        corners = []
        for x in (x0 - ox, x1 - ox):
            for y in (y0 - oy, y1 - oy):
                for z in (z0 - oz, z1 - oz):
                    corners.append(
                        (
                            ax * x + ay * y + az * z,
                            bx * x + by * y + bz * z,
                            cx * x + cy * y + cz * z,
                        )
                    )
        front = [c for c in corners if c[0] > _NEAR]
        if not front:
            return None  # all behind the camera
        points = list(front)
        for fx, fy, fz in front:
            for bx_, by_, bz_ in (c for c in corners if c[0] <= _NEAR):
                k = (fx - _NEAR) / (fx - bx_)
                points.append((_NEAR, fy + k * (by_ - fy), fz + k * (bz_ - fz)))
        su = width / 2 / _TAN_HALF_FOV[0]
        sv = height / 2 / _TAN_HALF_FOV[1]
        cols = [width / 2 - su * py / px for px, py, _ in points]
        rows = [height / 2 - sv * pz / px for px, _, pz in points]
        c0, c1 = max(math.floor(min(cols)) - 1, 0), min(math.ceil(max(cols)) + 1, width)
        r0, r1 = max(math.floor(min(rows)) - 1, 0), min(math.ceil(max(rows)) + 1, height)
        if c0 >= c1 or r0 >= r1:
            return None
        return (slice(r0, r1), slice(c0, c1))

    def _rays_for(self, width: int, height: int) -> _Rays:
        """Pinhole rays through pixel centres, x = 1 forward (so t is depth along the axis)."""
        key = (width, height)
        if key not in self._rays:
            if not (1 <= width <= MAX_SIZE[0] and 1 <= height <= MAX_SIZE[1]):
                raise ValueError(
                    f"camera size {width}x{height} outside 1x1..{MAX_SIZE[0]}x{MAX_SIZE[1]}"
                )
            u = (np.arange(width) + 0.5) / width * 2.0 - 1.0  # -1 (left) .. 1 (right)
            v = (np.arange(height) + 0.5) / height * 2.0 - 1.0  # -1 (top) .. 1 (bottom)
            uu, vv = np.meshgrid(u, v)
            y = -uu * _TAN_HALF_FOV[0]
            z = -vv * _TAN_HALF_FOV[1]
            dirs = np.stack([np.ones_like(y), y, z]).reshape(3, -1).astype(np.float32)
            dir_sq = (dirs**2).sum(axis=0).astype(np.float32).reshape(height, width)
            # cos^4 falloff, softened: the ERS-7 image is visibly darker in the corners.
            vignette = (1.0 - 0.5 * (1.0 - 1.0 / dir_sq**2)).astype(np.float32)
            base_level = (vignette * ((_LEVELS - 1) / _SHADE_MAX)).astype(np.int32)
            self._rays[key] = _Rays(np.ascontiguousarray(dirs), dir_sq, vignette, base_level)
        return self._rays[key]

    def _lighting(self, light: str) -> Lighting:
        try:
            return self._cfg.lights[light]
        except KeyError:
            raise ValueError(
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


def encode_jpeg(bgr: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of a BGR frame; ``quality`` is URBI's ``camera.jpegfactor`` (0..100)."""
    _check_frame(bgr)
    if (
        isinstance(quality, bool)
        or not isinstance(quality, int | np.integer)
        or not 0 <= quality <= 100
    ):
        raise ValueError(f"JPEG quality must be an integer 0..100, got {quality!r}")
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV only fails on invalid input, checked above
        raise RuntimeError("OpenCV failed to encode the frame")
    return buf.tobytes()


def to_ycbcr(bgr: np.ndarray) -> bytes:
    """The frame as interleaved Y, Cb, Cr bytes (URBI ``camera.format`` 0), row by row."""
    _check_frame(bgr)
    ycrcb = cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
    return np.ascontiguousarray(ycrcb[:, :, (0, 2, 1)]).tobytes()


def _check_frame(bgr: np.ndarray) -> None:
    if (
        not isinstance(bgr, np.ndarray)
        or bgr.dtype != np.uint8
        or bgr.ndim != 3
        or bgr.shape[2] != 3
    ):
        shape = getattr(bgr, "shape", None)
        raise ValueError(f"expected an (H, W, 3) uint8 BGR frame, got {type(bgr).__name__} {shape}")
