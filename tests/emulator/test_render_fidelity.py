"""Golden fidelity of the rasterising camera against the ray caster (the default, the reference).

The two renderers are not pixel-identical (the raster works in other arithmetic and draws the
experimenter as a prism), so on fixed poses covering what the experiments see (the ball near,
far, half out of view, behind the speaker and held under the chin; the experimenter; the head up
and down; dim and bright light) each frame must keep (a) the driver's pink count within 2% or 20
pixels, whichever is larger, (b) the palette label of at least 98% of its pixels and (c) each
label's pixel count within the same 2% or 20 pixels (so that no small object, such as the ball's
shadow, can go missing inside the 2% of (b)).

The pink count is the driver's own segmentation (:func:`aibo_driver.perception.segment_pink` with
the :class:`~aibo_driver.perception.PerceptionConfig` box) on the noise-free frame converted to
YCrCb, which is what the driver thresholds after decoding a JPEG: noise-free, because the
renderers are compared, not two noise draws; without the JPEG round trip, because the codec's
blur would only smear the same difference.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

from aibo_driver.perception import PerceptionConfig, segment_pink
from emulator.world import camera as cam_mod
from emulator.world.camera import Camera, RasterCamera
from emulator.world.simulation import World
from tests.emulator.test_world import capture

Pose = tuple[str, np.ndarray, np.ndarray, tuple[float, float, float], str]

_PERCEPTION = PerceptionConfig()


def _posed(
    w: World,
    neck: float = 0.0,
    pan: float = 0.0,
    tilt: float = 0.0,
    sit: bool = False,
) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
    w.set_joint("neck", neck)
    w.set_joint("headPan", pan)
    w.set_joint("headTilt", tilt)
    if sit:
        w.sit()
    w.step(1600)
    origin, rotation = w.camera_pose
    return origin, rotation, w._ball_xyz()


def fidelity_poses() -> Iterator[Pose]:
    """50 named camera poses; every other one in dim light."""
    k = 0

    def pose(name: str, view: tuple[np.ndarray, np.ndarray, tuple[float, float, float]]) -> Pose:
        nonlocal k
        k += 1
        return (name, *view, "dim" if k % 2 else "bright")

    # The ball straight ahead, near to far, the head a little down.
    for i, dist in enumerate((0.12, 0.18, 0.25, 0.35, 0.5, 0.7, 0.9, 1.0)):
        w = World(seed=i)
        w.place_robot(0.12, 0.61, 0.0)
        w.place_ball(0.12 + dist, 0.61)
        yield pose(f"ahead {dist} m", _posed(w, neck=-0.35, tilt=-0.2 + 0.1 * (dist > 0.5)))
    # Partly out of view: the head turned until the ball sits on an edge of the frame.
    for i, (pan, tilt) in enumerate(((0.42, -0.2), (-0.42, -0.2), (0.0, 0.25), (0.0, -0.55))):
        for dist in (0.3, 0.6):
            w = World(seed=10 + i)
            w.place_robot(0.3, 0.6, 0.0)
            w.place_ball(0.3 + dist, 0.6)
            yield pose(f"edge pan {pan} tilt {tilt} at {dist}", _posed(w, -0.3, pan, tilt))
    # Behind the speaker box, partly hidden, from in front of it.
    sx, sy = World(seed=0).config.speaker_position
    for i, (side, dist) in enumerate(((0.0, 0.3), (0.05, 0.3), (-0.06, 0.45), (0.08, 0.45))):
        w = World(seed=20 + i)
        w.place_robot(sx + 0.02, sy - dist, math.pi / 2)
        w.place_ball(sx + side, sy + 0.09)
        yield pose(f"behind the speaker {side}, {dist}", _posed(w, neck=-0.1, tilt=0.0))
    # The experimenter outside the east wall, the head up and level.
    ex, ey = World(seed=0).config.experimenter_position
    for i, (x, y, tilt) in enumerate(
        ((0.4, 0.5, 0.7), (0.7, 0.3, 0.5), (0.9, 0.6, 0.3), (0.5, 0.2, 0.6))
    ):
        w = World(seed=30 + i)
        w.place_robot(x, y, math.atan2(ey - y, ex - x))
        w.place_ball(0.2, 1.0)
        yield pose(
            f"experimenter from {x}, {y}", _posed(w, neck=0.0, pan=0.2 * (i - 1.5), tilt=tilt)
        )
    # Head sweeps up and down at fixed places, the ball somewhere ahead.
    rng = np.random.default_rng(7)
    for i in range(14):
        w = World(seed=40 + i)
        x, y = rng.uniform(0.25, 0.97, 2)
        heading = rng.uniform(-math.pi, math.pi)
        w.place_robot(x, y, heading)
        reach = rng.uniform(0.2, 0.6)
        w.place_ball(
            min(max(x + reach * math.cos(heading), 0.06), 1.16),
            min(max(y + reach * math.sin(heading), 0.06), 1.16),
        )
        neck, tilt = -1.3 + 1.3 * i / 13, 0.7 - 1.0 * ((i * 5) % 14) / 13
        view = _posed(w, neck, rng.uniform(-1.0, 1.0), tilt, sit=i % 4 == 0)
        yield pose(f"sweep neck {neck:.2f} tilt {tilt:.2f}", view)
    # The captured ball under the chin, looked at (Check Ball) and not.
    for i, (neck, tilt) in enumerate(((-0.6, -0.27), (-1.0, 0.1), (-1.3, -0.2), (-0.3, 0.0))):
        w = World(seed=60 + i)
        capture(w, 0.4 + 0.1 * i, 0.61, 0.3 * i)
        yield pose(f"captured, neck {neck}", _posed(w, neck=neck, tilt=tilt))
    # Near a wall, facing it more or less (corners and wall bases).
    for i, (x, y, heading) in enumerate(
        ((0.15, 0.6, math.pi), (1.07, 0.3, 0.3), (0.6, 0.14, -math.pi / 2), (0.2, 1.05, 2.4))
    ):
        w = World(seed=70 + i)
        w.place_robot(x, y, heading)
        w.place_ball(0.61, 0.61)
        yield pose(f"wall at {x}, {y}", _posed(w, neck=-0.2 * i, pan=0.3, tilt=0.1))
    # Looking over the walls into the lab (the head raised high).
    for i in range(4):
        w = World(seed=80 + i)
        w.place_robot(0.61, 0.61, i * math.pi / 2 + 0.4)
        w.place_ball(0.3, 0.9)
        yield pose(f"over the walls {i}", _posed(w, neck=0.0, pan=0.0, tilt=0.7))


def pink_pixels(bgr: np.ndarray) -> int:
    ycrcb = cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
    lower = np.array(_PERCEPTION.pink_lower, np.uint8)
    upper = np.array(_PERCEPTION.pink_upper, np.uint8)
    return segment_pink(ycrcb, lower, upper).pink_pixels


def compare(
    origin: np.ndarray, rotation: np.ndarray, ball: tuple, light: str, w: int, h: int
) -> tuple[int, int, float, np.ndarray, np.ndarray]:
    """Reference and raster pink counts, the share of pixels with the same palette label, and
    the reference's and the raster's labels."""
    cfg = World(seed=0).config
    ref = Camera(cfg, np.random.default_rng(0))
    new = RasterCamera(cfg, np.random.default_rng(0))
    ref_pink = pink_pixels(ref.noise_free(origin, rotation, ball, light, w, h))
    new_pink = pink_pixels(new.noise_free(origin, rotation, ball, light, w, h))
    labels = ref.labels(origin, rotation, ball, w, h)
    raster = new.labels(origin, rotation, ball, w, h)
    return ref_pink, new_pink, float((labels == raster).mean()), labels, raster


_POSES = list(fidelity_poses())


def test_the_poses_cover_what_the_experiments_see() -> None:
    assert len(_POSES) >= 50
    seen: set[int] = set()
    pinks = []
    for _, origin, rotation, ball, light in _POSES:
        ref_pink, _, _, labels, _ = compare(origin, rotation, ball, light, 208, 160)
        seen.update(np.unique(labels).tolist())
        pinks.append(ref_pink)
    assert seen == set(range(len(cam_mod._PALETTE)))  # every palette label shows somewhere
    assert max(pinks) > 0.5 * 208 * 160 and 0 < min(p for p in pinks if p) < 300
    assert sum(p == 0 for p in pinks) >= 5  # and frames without the ball
    assert {light for *_, light in _POSES} == {"dim", "bright"}


@pytest.mark.parametrize("size", [(208, 160), (104, 80)])
def test_the_raster_keeps_pink_counts_and_labels_of_the_ray_caster(size: tuple[int, int]) -> None:
    for name, origin, rotation, ball, light in _POSES:
        ref_pink, new_pink, agree, labels, raster = compare(origin, rotation, ball, light, *size)
        assert abs(new_pink - ref_pink) <= max(0.02 * ref_pink, 20), (name, ref_pink, new_pink)
        assert agree >= 0.98, (name, agree)
        n = len(cam_mod._PALETTE)
        counts = np.bincount(labels.ravel(), minlength=n), np.bincount(raster.ravel(), minlength=n)
        for label, (want, got) in enumerate(zip(*counts, strict=True)):
            assert abs(int(got) - int(want)) <= max(0.02 * want, 20), (name, label, want, got)


def test_same_noise_for_both_renderers() -> None:
    """Noise is not part of the comparison: both cameras seeded alike draw the same noise onto
    their frames, so noisy frames differ exactly where the noise-free ones do."""
    cfg = World(seed=0).config
    _, origin, rotation, ball, light = _POSES[3]
    ref = Camera(cfg, np.random.default_rng(5))
    new = RasterCamera(cfg, np.random.default_rng(5))
    for _ in range(3):
        differ = ref.noise_free(origin, rotation, ball, light, 208, 160) != new.noise_free(
            origin, rotation, ball, light, 208, 160
        )
        ref._last = new._last = None
        noisy = ref.render(origin, rotation, ball, light, 208, 160) != new.render(
            origin, rotation, ball, light, 208, 160
        )
        assert not (noisy & ~differ).any()
