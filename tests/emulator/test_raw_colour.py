"""URBI's raw camera frames (``camera.format = 0``) in one colour convention, end to end: the
emulator encodes, the driver decodes and the perception segments them as ITU-R BT.601 studio range
(Y 16-235, Cb/Cr 16-240; ``protocols.ers7.URBI_YCBCR``), as liburbi's converter reads them.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aibo_driver.perception import Perception
from aibo_driver.types import CameraFrame
from emulator.world import camera as cam_mod
from emulator.world.camera import Camera, to_ycbcr
from emulator.world.simulation import World
from protocols import ers7
from tests.emulator.test_render_fidelity import _POSES, pink_pixels

# BGR colours the experiments see: the pink ball, the white walls, black and white.
_KNOWN = {
    "pink ball": tuple(int(v) for v in cam_mod._PALETTE[cam_mod._BALL]),
    "wall": tuple(int(v) for v in cam_mod._PALETTE[cam_mod._WALL]),
    "black": (0, 0, 0),
    "white": (255, 255, 255),
}


def _studio(b: float, g: float, r: float) -> tuple[float, float, float]:
    """The textbook BT.601 studio-range formula (ITU-R BT.601, 8 bits), written out on its own."""
    y = 16 + (65.481 * r + 128.553 * g + 24.966 * b) / 255
    cb = 128 + (-37.797 * r - 74.203 * g + 112.0 * b) / 255
    cr = 128 + (112.0 * r - 93.786 * g - 18.214 * b) / 255
    return y, cb, cr


def _frame(colours: list[tuple[int, int, int]]) -> np.ndarray:
    """A 4-pixel-wide stripe per colour, 3 rows high."""
    return np.repeat(np.array([colours], np.uint8), 4, axis=1).repeat(3, axis=0)


def test_known_colours_round_trip_through_urbi_raw_frames_in_studio_range() -> None:
    colours = list(_KNOWN.values())
    bgr = _frame(colours)
    raw = to_ycbcr(bgr)
    ycbcr = np.frombuffer(raw, np.uint8).reshape(bgr.shape).astype(float)
    for i, (name, colour) in enumerate(_KNOWN.items()):
        want = _studio(*colour)
        got = ycbcr[0, 4 * i]
        assert np.abs(got - want).max() <= 2, (name, got, want)
        assert 16 <= got[0] <= 235 and (got[1:] >= 16).all() and (got[1:] <= 240).all()
    assert tuple(ycbcr[0, 8]) == (16, 128, 128) and tuple(ycbcr[0, 12]) == (235, 128, 128)
    # the driver decodes them back (CameraFrame.bgr), within 2 levels of the scene
    frame = CameraFrame(0.0, 0, bgr.shape[1], bgr.shape[0], "YCbCr", raw)
    assert np.abs(frame.bgr().astype(int) - bgr).max() <= 2


def test_a_decoded_raw_frame_is_as_bright_as_the_scene() -> None:
    """Full-range decoding of a studio-range frame would come out dimmer and greyer (black at
    16): the driver's decoding keeps the rendered scene's levels."""
    bgr = World(seed=0).camera()
    decoded = CameraFrame(0.0, 0, 208, 160, "YCbCr", to_ycbcr(bgr)).bgr()
    assert abs(float(decoded.mean()) - float(bgr.mean())) < 0.5
    assert np.abs(decoded.astype(int) - bgr).max() <= 3


@pytest.mark.parametrize("size", [(208, 160), (104, 80)])
def test_raw_and_jpeg_frames_of_a_scene_segment_alike(size: tuple[int, int]) -> None:
    """On the golden fidelity poses the pink count of a raw frame is the count of the frame
    itself (no codec) and agrees with its JPEG's within the fidelity bounds (2% or 20 pixels).
    The JPEG is coded without chroma subsampling: OpenCV's default 4:2:0 smears the ball's rim
    (at camera.jpegfactor 80 up to ~4x these bounds), which is the codec, not the convention."""
    w, h = size
    cam = Camera(World(seed=0).config, np.random.default_rng(0))
    params = [
        cv2.IMWRITE_JPEG_QUALITY,
        95,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
        cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
    ]
    seen = 0
    for name, origin, rotation, ball, light in _POSES:
        bgr = cam.noise_free(origin, rotation, ball, light, w, h)
        jpeg = cv2.imencode(".jpg", bgr, params)[1].tobytes()
        counts = []
        for fmt, data in (("YCbCr", to_ycbcr(bgr)), ("jpeg", jpeg)):
            p = Perception()
            p.update_camera(CameraFrame(0.0, 0, w, h, fmt, data))
            counts.append(p.observation().ball.pink_pixels)
        raw, from_jpeg = counts
        direct = pink_pixels(bgr)
        assert abs(raw - direct) <= max(0.02 * direct, 20), (name, raw, direct)
        assert abs(raw - from_jpeg) <= max(0.02 * raw, 20), (name, raw, from_jpeg)
        seen += raw > 0
    assert seen >= 20  # most poses show the ball


def test_the_raw_pink_box_is_the_jpeg_box_in_studio_range() -> None:
    p = Perception()
    (jlo, jhi), (rlo, rhi) = p._pink[False], p._pink[True]
    assert tuple(jlo) == p.config.pink_lower and tuple(jhi) == p.config.pink_upper
    # Y, Cb, Cr order; open ends (0, 255) stay open
    y, cr, cb = p.config.pink_lower
    assert tuple(rlo) == tuple(ers7.URBI_YCBCR.from_full(y, cb, cr))
    assert rhi[0] == 255 and tuple(rhi[1:]) == ers7.URBI_YCBCR.from_full(0, 190, 230)[1:]
