"""Camera frames: pink pixels vs distance and light, the captured ball, encodings, sizes."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from emulator.world.camera import Camera, encode_jpeg, to_ycbcr
from emulator.world.geometry import cast
from emulator.world.simulation import World
from protocols import ers7
from tests.emulator.test_world import capture


def pink_fraction(bgr: np.ndarray) -> float:
    """A fixed HSV segmentation of the pink ball (this test's own; the driver ships its own)."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    return float((((h >= 145) | (h <= 5)) & (s >= 90) & (v >= 90)).mean())


def ball_ahead(distance: float, light: str, seed: int = 3) -> World:
    w = World(seed=seed, light=light)
    w.place_robot(0.2, 0.61, 0.0)
    w.place_ball(0.2 + distance, 0.61)
    w.set_joint("neck", -0.35)
    w.set_joint("headTilt", -0.2)
    w.step(400)
    return w


def test_pink_fraction_falls_with_distance_and_is_lower_in_dim_light() -> None:
    distances = (0.3, 0.45, 0.6, 0.8)
    frac = {
        light: [
            np.mean([pink_fraction(ball_ahead(d, light).camera()) for _ in range(3)])
            for d in distances
        ]
        for light in ("bright", "dim")
    }
    for light in ("bright", "dim"):
        assert all(a > b for a, b in zip(frac[light], frac[light][1:], strict=False)), frac
    for bright, dim in zip(frac["bright"][:3], frac["dim"][:3], strict=True):
        assert dim < 0.8 * bright, frac
    assert frac["bright"][0] > 0.1  # near, the ball fills a good part of the view
    # Without a ball in view the segmentation finds (almost) nothing.
    w = ball_ahead(0.45, "dim")
    w.place_ball(0.2, 1.1)
    assert pink_fraction(w.camera()) < 0.001


def test_captured_ball_shows_low_in_the_frame_when_the_head_looks_down() -> None:
    w = World(seed=2)
    capture(w, 0.3, 0.61, 0.0)
    w.step(500)  # head level: the ball under the chin is out of view
    assert pink_fraction(w.camera()) == 0.0
    w.set_joint("neck", -0.6)  # Check Ball: neck down, head tilted down
    w.set_joint("headTilt", -0.27)
    w.step(500)
    frame = w.camera()
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    mask = ((hsv[..., 0] >= 145) | (hsv[..., 0] <= 5)) & (hsv[..., 1] >= 90) & (hsv[..., 2] >= 90)
    rows = np.nonzero(mask.any(axis=1))[0]
    assert mask.mean() > 0.1
    assert rows.min() > frame.shape[0] // 3 and rows.max() == frame.shape[0] - 1
    cols = np.nonzero(mask.any(axis=0))[0]
    assert abs((cols.min() + cols.max()) / 2 - frame.shape[1] / 2) < 10  # centred between the legs


def test_ball_appears_on_the_side_it_is_on() -> None:
    w = World(seed=0)
    w.place_robot(0.2, 0.61, 0.0)
    w.place_ball(0.75, 0.75)  # ahead and to the left
    w.set_joint("headTilt", -0.2)
    w.step(300)
    hsv = cv2.cvtColor(w.camera(), cv2.COLOR_BGR2HSV)
    mask = (hsv[..., 0] >= 145) & (hsv[..., 1] >= 90)
    cols = np.nonzero(mask.any(axis=0))[0]
    assert cols.size and cols.max() < 104
    w.set_joint("headPan", math.atan2(0.14, 0.55))  # look at it
    w.step(300)
    hsv = cv2.cvtColor(w.camera(), cv2.COLOR_BGR2HSV)
    cols = np.nonzero(((hsv[..., 0] >= 145) & (hsv[..., 1] >= 90)).any(axis=0))[0]
    assert abs((cols.min() + cols.max()) / 2 - 104) < 12


def test_experimenter_and_speaker_are_visible() -> None:
    w = World(seed=0)
    cfg = w.config
    ex, ey = cfg.experimenter_position
    w.place_robot(0.4, 0.5, math.atan2(ey - 0.5, ex - 0.4))
    w.set_joint("headTilt", 0.7)  # look up
    w.step(300)
    hsv = cv2.cvtColor(w.camera(), cv2.COLOR_BGR2HSV)
    shirt = (hsv[..., 0] > 95) & (hsv[..., 0] < 125) & (hsv[..., 1] > 100)  # blue
    assert shirt.mean() > 0.1
    sx, sy = cfg.speaker_position
    w.place_robot(0.7, 0.7, math.atan2(sy - 0.7, sx - 0.7))
    w.set_joint("headTilt", 0.0)
    w.step(300)
    grey = cv2.cvtColor(w.camera(), cv2.COLOR_BGR2GRAY)
    assert (grey < 60).mean() > 0.02  # the black box


@pytest.mark.parametrize("size", sorted(set(ers7.CAMERA.resolutions.values())))
def test_frames_encode_to_jpeg_and_ycbcr_of_the_requested_size(size: tuple[int, int]) -> None:
    width, height = size
    w = World(seed=0)
    frame = w.camera(width, height)
    assert frame.shape == (height, width, 3) and frame.dtype == np.uint8
    data = encode_jpeg(frame, ers7.CAMERA.default_jpegfactor)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (height, width, 3)
    assert np.abs(decoded.astype(int) - frame).mean() < 6
    assert len(encode_jpeg(frame, 20)) < len(data)
    raw = to_ycbcr(frame)
    assert len(raw) == width * height * 3


def test_ycbcr_is_interleaved_y_cb_cr() -> None:
    blue = np.zeros((2, 3, 3), np.uint8)
    blue[..., 0] = 255  # BGR: pure blue
    y, cb, cr = to_ycbcr(blue)[:3]
    assert y < 50 and cb > 200 and cr < 140
    red = np.zeros((2, 3, 3), np.uint8)
    red[..., 2] = 255
    y, cb, cr = to_ycbcr(red)[:3]
    assert cr > 200 and cb < 100


def test_each_frame_is_fresh_and_bad_sizes_or_qualities_raise() -> None:
    w = World(seed=0)
    a, b = w.camera(), w.camera()
    assert not np.array_equal(a, b)  # new sensor noise
    assert np.abs(a.astype(int) - b).mean() < 6  # same scene
    for bad in ((0, 10), (10, 0), (5000, 10), (20.5, 10)):
        with pytest.raises(ValueError):
            w.camera(*bad)  # type: ignore[arg-type]
    for quality in (-1, 101, 80.0, True):
        with pytest.raises(ValueError):
            encode_jpeg(a, quality)  # type: ignore[arg-type]
    for frame in (a[..., 0], a.astype(np.float32), "frame"):
        with pytest.raises(ValueError):
            encode_jpeg(frame, 80)  # type: ignore[arg-type]
        with pytest.raises(ValueError):
            to_ycbcr(frame)  # type: ignore[arg-type]
    w.light = "dim"
    assert w.camera().mean() < 0.8 * a.mean()
    with pytest.raises(ValueError):
        w.light = "disco"


def test_culled_tracing_sees_exactly_what_a_full_cast_sees() -> None:
    """The camera tests objects only inside their image footprints; that must change nothing,
    including for objects reaching behind the camera (a ball under the chin, a box alongside)."""
    w = World(seed=0)
    cfg = w.config
    cam = Camera(cfg, np.random.default_rng(0))
    rays = cam._rays_for(104, 80)

    def same_view() -> None:
        origin, rotation = w.camera_pose
        t, surface = cam.trace(origin, rotation, w._ball_xyz(), 104, 80)
        d = rotation.astype(np.float32) @ rays.dirs  # at the camera's precision
        o = tuple(float(v) for v in origin)
        t_all, surface_all = cast(cfg, w._ball_xyz(), o, tuple(d), rays.dir_sq.ravel())
        assert np.array_equal(surface.ravel(), surface_all)
        assert np.array_equal(t.ravel(), t_all)

    rng = np.random.default_rng(1)
    for _ in range(40):
        x, y = rng.uniform(0.25, cfg.size - 0.25, 2)
        w.place_robot(x, y, rng.uniform(-math.pi, math.pi))
        w.place_ball(*rng.uniform(0.1, cfg.size - 0.1, 2))
        for name in ("neck", "headPan", "headTilt"):
            w.set_joint(name, rng.uniform(*ers7.joint(name).limit))
        w.step(800)
        same_view()
    # Close up: the ball under the lowered head, seen at the frame's edge.
    w.place_robot(0.5, 0.5, 0.0)
    w.set_joint("headPan", 0.0)
    for neck, tilt, side in ((-1.3, -0.2, 0.0), (-1.0, 0.1, 0.06), (-0.6, -0.27, 0.1)):
        w.place_ball(0.5 + cfg.capture_offset, 0.5 + side)
        w.set_joint("neck", neck)
        w.set_joint("headTilt", tilt)
        w.step(800)
        same_view()
    # Alongside the speaker, looking past it.
    sx, sy = cfg.speaker_position
    w.place_robot(sx + 0.05, sy - cfg.speaker_size[1] / 2 - cfg.body_half_width - 0.01, math.pi / 2)
    for pan in (0.3, 0.8, 1.2):
        w.set_joint("headPan", pan)
        w.set_joint("neck", -0.2)
        w.step(800)
        same_view()
