"""CameraFrame.bgr: OpenCV's own decode, EXIF orientation included, whichever flags it picks."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from PIL import Image

from aibo_driver.errors import CorruptFrame
from aibo_driver.types import CameraFrame
from emulator.world.camera import encode_jpeg
from emulator.world.simulation import World


def _default_decode(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def test_emulator_frames_decode_as_opencvs_default_does() -> None:
    world = World(seed=3)
    world.place_robot(0.2, 0.6, 0.0)
    world.place_ball(0.75, 0.62)
    world.turn(60.0)
    for i in range(12):
        for _ in range(4):
            world.step()
        data = encode_jpeg(world.camera(), 80)
        assert b"\xff\xe1" not in data  # no APP1: the cheap path is the one taken
        frame = CameraFrame(i * 0.032, i, 208, 160, "jpeg", data)
        assert np.array_equal(frame.bgr(), _default_decode(data))


def _exif_jpeg(orientation: int, w: int = 52, h: int = 40) -> tuple[bytes, np.ndarray]:
    rgb = np.random.default_rng(orientation).integers(0, 256, (h, w, 3)).astype(np.uint8)
    exif = Image.Exif()
    exif[0x0112] = orientation  # Orientation
    out = io.BytesIO()
    Image.fromarray(rgb).save(out, "JPEG", exif=exif.tobytes())
    return out.getvalue(), rgb


def test_an_exif_orientation_is_still_applied() -> None:
    data, _ = _exif_jpeg(6)  # rotated 90 degrees: OpenCV turns the 52x40 image to 40x52
    rotated = CameraFrame(0.0, 0, 40, 52, "jpeg", data).bgr()
    assert rotated.shape == (52, 40, 3)
    assert np.array_equal(rotated, _default_decode(data))
    with pytest.raises(CorruptFrame, match="header said 52x40"):
        CameraFrame(0.0, 0, 52, 40, "jpeg", data).bgr()


def test_a_jpeg_with_an_upright_exif_decodes_as_the_default() -> None:
    data, _ = _exif_jpeg(1)
    assert np.array_equal(CameraFrame(0.0, 0, 52, 40, "jpeg", data).bgr(), _default_decode(data))
