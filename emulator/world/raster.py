"""Rasterising the camera's view: convex polygons by pixel centres, planes through homographies.

The pinhole camera of :mod:`emulator.world.camera` (x forward, y left, z up; pixel ``(c, r)``'s
centre at continuous image coordinates ``(c + 0.5, r + 0.5)``) makes a world ray that is linear in
the pixel indices, so a plane's points map to pixels by a homography and a convex solid's image is
the convex hull of its (near-clipped) projected vertices. These helpers stay free of the camera's
palette and lighting.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from emulator.world.config import Vec3

__all__ = ["camera_points", "convex_mask", "pixel_rays", "plane_map", "project"]

Rect = tuple[slice, slice]  # rows, columns


def pixel_rays(
    rotation: np.ndarray, tan_half_fov: tuple[float, float], width: int, height: int
) -> np.ndarray:
    """The (3, 3) matrix ``A`` with world ray ``A @ (c, r, 1)`` through pixel ``(c, r)``'s centre
    (the camera-frame ray is ``(1, y, z)``, as the ray caster's)."""
    tx, ty = tan_half_fov
    # (1, y, z) from (c, r, 1): y = -tx * ((2c + 1) / width - 1), z = -ty * ((2r + 1) / height - 1)
    pixel = np.array(
        [
            [0.0, 0.0, 1.0],
            [-2.0 * tx / width, 0.0, tx * (1.0 - 1.0 / width)],
            [0.0, -2.0 * ty / height, ty * (1.0 - 1.0 / height)],
        ]
    )
    return np.asarray(rotation, np.float64) @ pixel


def plane_map(a: np.ndarray, origin: Vec3, z: float, unit: float) -> np.ndarray:
    """The homography taking pixel indices ``(c, r, 1)`` to the coordinates (x, y, in ``unit``)
    where their rays (``a``: see :func:`pixel_rays`) meet the horizontal plane at height ``z``.
    Its last row is the rays' ``dz``: rays parallel to the plane or pointing away from it map
    somewhere too, so callers mask them by its sign."""
    ox, oy, oz = origin
    h = (z - oz) / unit
    # o + t d on the plane: t = (z - oz) / dz, so x * dz = ox * dz + (z - oz) * dx (homogeneous).
    return np.array([[h, 0.0, ox / unit], [0.0, h, oy / unit], [0.0, 0.0, 1.0]]) @ a


def camera_points(
    corners: np.ndarray, origin: Vec3, rotation: np.ndarray, near: float
) -> np.ndarray:
    """Camera coordinates (forward, left, up), (N, 3), of a convex solid's vertices ``corners``
    (N, 3), the solid cut at the ``near`` plane: the vertices in front and the points where
    segments from those to the vertices behind cross it (their hull is the cut solid's). Empty
    if all are behind."""
    cam = (corners - np.asarray(origin)) @ rotation
    front = cam[:, 0] > near
    if front.all() or not front.any():
        return cam[front]
    f, b = cam[front][:, None, :], cam[~front][None, :, :]
    k = (f[..., :1] - near) / (f[..., :1] - b[..., :1])
    cut = (f + k * (b - f)).reshape(-1, 3)
    cut[:, 0] = near
    return np.concatenate([cam[front], cut])


def project(
    points: np.ndarray, tan_half_fov: tuple[float, float], width: int, height: int
) -> np.ndarray:
    """(N, 2) continuous image coordinates (column, row) of camera-frame points in front."""
    su = width / 2 / tan_half_fov[0]
    sv = height / 2 / tan_half_fov[1]
    inv = 1.0 / points[:, 0]
    return np.stack([width / 2 - su * points[:, 1] * inv, height / 2 - sv * points[:, 2] * inv], 1)


def convex_mask(points: np.ndarray, width: int, height: int) -> tuple[Rect, np.ndarray] | None:
    """The pixels whose centres lie in the convex hull of ``points`` (continuous image
    coordinates, column then row): their bounding rectangle and a boolean mask over it; None if
    no pixel centre is inside. Edges count as inside (a pixel centre on one is rare)."""
    if len(points) < 3:
        return None
    # Far-off points (near the near plane) are clamped: the hull only matters within the frame,
    # and float32 (OpenCV's hull) keeps clamped coordinates exact enough.
    pts = np.clip(points, -4.0 * (width + height), 5.0 * (width + height)).astype(np.float32)
    hull = cv2.convexHull(pts).reshape(-1, 2).tolist()
    if len(hull) < 3:
        return None
    ys = [p[1] for p in hull]
    y_min, y_max = min(ys), max(ys)
    r0 = max(math.ceil(y_min - 0.5), 0)
    r1 = min(math.floor(y_max - 0.5) + 1, height)
    if r0 >= r1:
        return None
    # The hull's two chains from its top vertex to its bottom one, each with y non-decreasing.
    top, n = ys.index(y_min), len(hull)
    ring = hull[top:] + hull[:top]
    bottom = max(range(n), key=lambda i: ring[i][1])
    one = ring[: bottom + 1]
    other = [ring[0], *ring[: bottom - 1 : -1]]
    yc = np.arange(r0, r1) + 0.5
    xa = np.interp(yc, [p[1] for p in one], [p[0] for p in one])
    xb = np.interp(yc, [p[1] for p in other], [p[0] for p in other])
    c_lo = np.ceil(np.minimum(xa, xb) - 0.5)
    c_hi = np.floor(np.maximum(xa, xb) - 0.5)  # inclusive
    c0 = max(int(c_lo.min()), 0)
    c1 = min(int(c_hi.max()) + 1, width)
    if c0 >= c1:
        return None
    # Inside: 0 <= c - lo <= hi - lo, one unsigned comparison; a row without pixels starts past
    # the last column (so c - lo wraps round to huge) with an empty span.
    lo = np.clip(c_lo, c0, c1).astype(np.int16)
    span = np.clip(c_hi, c0 - 1, c1 - 1).astype(np.int16) - lo
    empty = span < 0
    lo[empty], span[empty] = c1, 0
    cols = np.arange(c0, c1, dtype=np.int16)
    mask = (cols - lo[:, None]).view(np.uint16) <= span.view(np.uint16)[:, None]
    return (slice(r0, r1), slice(c0, c1)), mask
