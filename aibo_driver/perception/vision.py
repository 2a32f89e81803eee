"""Vision for perception: a camera frame decoded to YCrCb/YCbCr pixels, and the pink segmentation
(all pink pixels and the largest pink blob) the observation's ball fields come from.

Pure functions over arrays (OpenCV); :class:`~aibo_driver.perception.perceiver.Perception` keeps
the buffers and the state.

Importing this module runs OpenCV on one thread in this process (``cv2.setNumThreads(1)``; call
it again after the import to undo that): see the comment at the import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from aibo_driver.errors import CorruptFrame
from aibo_driver.types import HeldFrame
from protocols import ers7

# The robot's frames are small (208x160 at most), yet OpenCV's thread pool splits them across the
# cores, and its workers then spin (sched_yield) waiting for the next job: in a lockstep experiment
# on 2 cores that thread alone cost 2-14% of the driver's CPU, more than the split saved. Every
# function here gives the same result on one thread.
cv2.setNumThreads(1)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from aibo_driver.types import CameraFrame

__all__ = [
    "NO_BLOB",
    "REFERENCE_PIXELS",
    "PerceptionError",
    "PinkBlob",
    "frame_image",
    "segment_pink",
    "with_bytes",
]

#: Pixels of the ERS-7's full camera layer (208x160). Pink pixel counts are also given scaled to
#: this size so that thresholds (the paper's Fig. 8 is in these pixels / 16) hold at any resolution.
REFERENCE_PIXELS = ers7.CAMERA.width * ers7.CAMERA.height
_NAN = math.nan


class PerceptionError(CorruptFrame, ValueError):
    """An input that cannot be read (corrupt JPEG, wrong shape or dtype). The state is unchanged.

    A :class:`CorruptFrame` (the next frame usually reads), so the Robot's feeder can skip it.
    """


@dataclass(frozen=True, slots=True)
class PinkBlob:
    """One frame's segmentation: all pink pixels, and the largest 8-connected pink blob."""

    pink_pixels: int
    frame_pixels: int
    blob_pixels: int
    x: float  # blob centroid, -1 (left edge) .. +1 (right edge); NaN without a blob
    y: float  # -1 (top edge) .. +1 (bottom edge)

    def scaled(self, count: float) -> float:
        """A pixel count of this frame expressed in 208x160 pixels."""
        return count * REFERENCE_PIXELS / self.frame_pixels


NO_BLOB = PinkBlob(0, REFERENCE_PIXELS, 0, _NAN, _NAN)


def segment_pink(
    image: np.ndarray,
    lower: Sequence[int],
    upper: Sequence[int],
    mask: np.ndarray | None = None,
) -> PinkBlob:
    """Threshold a 3-channel uint8 image into pink with an inclusive box and find the biggest blob.

    ``lower``/``upper`` are in the image's own channel order (YCrCb for decoded JPEGs, YCbCr for
    the robot's raw frames), so a raw frame is segmented without any colour conversion.
    ``mask``: an (H, W) uint8 array to threshold into (a caller's reused buffer), else a new one.
    """
    h, w = image.shape[:2]
    lo, hi = np.asarray(lower, np.uint8), np.asarray(upper, np.uint8)
    mask = cv2.inRange(image, lo, hi, dst=mask)
    count = cv2.countNonZero(mask)
    if count == 0:
        return PinkBlob(0, h * w, 0, _NAN, _NAN)
    # Label only the pink pixels' bounding box (the labelling's cost is per pixel). Its corner is
    # rounded down to even coordinates, so OpenCV's 2x2-block scan meets the blobs in the same
    # order (equal areas resolve alike); the centroids are put back into frame coordinates from
    # their exact integer sums, i.e. the very division OpenCV does on the whole frame.
    bx, by, bw, bh = cv2.boundingRect(mask)
    x0, y0 = bx & ~1, by & ~1
    n, _, stats, centroids = cv2.connectedComponentsWithStats(
        mask[y0 : by + bh, x0 : bx + bw], connectivity=8
    )
    biggest = 1 + int(np.argmax(stats[1:n, cv2.CC_STAT_AREA]))
    area = int(stats[biggest, cv2.CC_STAT_AREA])
    cx, cy = (
        (round(float(c) * area) + origin * area) / area
        for c, origin in zip(centroids[biggest], (x0, y0), strict=True)
    )
    # OpenCV's centroid is in pixel indices; pixel i spans [i, i+1), so its centre is i + 0.5.
    return PinkBlob(
        pink_pixels=count,
        frame_pixels=h * w,
        blob_pixels=area,
        x=float(2.0 * (cx + 0.5) / w - 1.0),
        y=float(2.0 * (cy + 0.5) / h - 1.0),
    )


def with_bytes(frame: CameraFrame | HeldFrame) -> CameraFrame:
    """The frame itself, or a held one (``frames=fetch``) fetched from the robot. Raises
    :class:`PerceptionError` if the fetch fails."""
    if not isinstance(frame, HeldFrame):
        return frame
    try:
        return frame.fetch()
    except CorruptFrame as err:
        raise PerceptionError(str(err)) from err


def frame_image(frame: CameraFrame, out: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """The frame as an (H, W, 3) uint8 image and whether its channels are YCbCr (else YCrCb).
    ``out``: where to put a decoded JPEG's YCrCb pixels (a reused buffer), else a new array."""
    width, height, data = int(frame.width), int(frame.height), frame.data
    if width <= 0 or height <= 0:
        raise PerceptionError(f"camera frame {frame.seq} has no pixels: {width}x{height}")
    if frame.format == "YCbCr":
        # URBI's raw frames are interleaved Y, Cb, Cr: threshold them as they are, which saves
        # the two colour conversions of frame.bgr() (this path runs 30 times a second).
        if len(data) != width * height * 3:
            raise PerceptionError(
                f"camera frame {frame.seq}: {len(data)} YCbCr bytes, expected {width * height * 3}"
            )
        return np.frombuffer(data, np.uint8).reshape(height, width, 3), True
    if not data:  # OpenCV asserts (cv2.error) on an empty buffer instead of returning None
        raise PerceptionError(f"camera frame {frame.seq}: no image bytes")
    try:
        bgr = frame.bgr()
    except CorruptFrame as err:
        raise PerceptionError(str(err)) from err
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb, dst=out), False
