"""The data the Robot hands out: sensor frames, camera frames and audio chunks.

All in SI units and radians, stamped with robot time (seconds, from URBI's millisecond prefix) and
a sequence number derived from robot time (one per 32 ms work cycle), so that gaps are visible
and numbering survives a reconnect to the same robot. ``received`` is the PC's monotonic clock
when the driver decoded the message (for link figures; 0.0 when built by hand).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from aibo_driver.errors import CorruptFrame
from protocols import ers7

__all__ = ["AudioChunk", "CameraFrame", "HeldFrame", "LinkStats", "SensorFrame", "cycle_seq"]

_RAW_DECODE = np.array(ers7.URBI_YCBCR.decode())  # a raw frame's Y, Cb, Cr -> B, G, R


def cycle_seq(robot_time: float) -> int:
    """The sequence number of the 32 ms robot work cycle that contains ``robot_time`` (s)."""
    return round(robot_time / ers7.TIMING.cycle)


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """One reading of every body sensor, taken in one robot work cycle."""

    robot_time: float
    seq: int
    joints: dict[str, float]  # rad, ers7.URBI_JOINT_ORDER
    touch: dict[str, float]  # raw AD: headSensor, backSensorF/M/R
    buttons: dict[str, bool]  # pawLF/LH/RF/RH, chinSensor, WIFIswitch
    distances: dict[str, float]  # m: distanceNear, distance, distanceChest
    accel: tuple[float, float, float]  # m/s^2: accelX (front-back), accelY, accelZ
    battery: float | None = None  # 0..1, None until the robot reported it
    received: float = 0.0


@dataclass(frozen=True, slots=True)
class CameraFrame:
    """One camera image as the robot sent it (``jpeg`` bytes or interleaved Y,Cb,Cr bytes).

    Raw ``YCbCr`` frames are in URBI's convention (:data:`protocols.ers7.URBI_YCBCR`, BT.601
    studio range) whichever firmware sent them: a backend whose robot uses another converts.
    """

    robot_time: float
    seq: int
    width: int
    height: int
    format: str  # "jpeg" | "YCbCr"
    data: bytes
    received: float = 0.0

    def bgr(self) -> np.ndarray:
        """Decode to an (H, W, 3) uint8 BGR array. Raises :class:`CorruptFrame` if it does not
        decode or its size differs from the header's."""
        import cv2  # imported here: only callers that look at pixels pay for OpenCV

        if self.format == "jpeg":
            flags = cv2.IMREAD_COLOR
            if not _may_hold_orientation(self.data):
                flags |= cv2.IMREAD_IGNORE_ORIENTATION  # the same pixels, a quarter cheaper
            img = cv2.imdecode(np.frombuffer(self.data, np.uint8), flags)
            if img is None:
                raise CorruptFrame(f"camera frame {self.seq}: JPEG data does not decode")
            if img.shape[:2] != (self.height, self.width):
                raise CorruptFrame(
                    f"camera frame {self.seq}: JPEG is {img.shape[1]}x{img.shape[0]}, "
                    f"header said {self.width}x{self.height}"
                )
            return img
        if self.format == "YCbCr":
            expected = self.width * self.height * 3
            if len(self.data) != expected:
                raise CorruptFrame(
                    f"camera frame {self.seq}: {len(self.data)} YCbCr bytes, expected {expected}"
                )
            ycbcr = np.frombuffer(self.data, np.uint8).reshape(self.height, self.width, 3)
            return cv2.transform(ycbcr, _RAW_DECODE)
        raise CorruptFrame(f"camera frame {self.seq}: unknown format {self.format!r}")


class HeldFrame:
    """A camera frame the robot has taken and holds until asked for (``frames=fetch``, a lockstep
    emulator): its robot time and sequence number now, its bytes on :meth:`fetch`.

    ``fetch()`` returns the :class:`CameraFrame`, asking the robot once (later calls, from any
    thread, return the same frame). It raises :class:`CorruptFrame` if the robot no longer
    holds the frame, the link fails, or the bytes are not an image; the next call asks again.
    """

    __slots__ = ("_fetch", "_frame", "_lock", "robot_time", "seq")

    def __init__(self, robot_time: float, fetch: Callable[[float], CameraFrame]) -> None:
        self.robot_time = robot_time
        self.seq = cycle_seq(robot_time)
        self._fetch = fetch
        self._frame: CameraFrame | None = None
        self._lock = threading.Lock()

    def fetch(self) -> CameraFrame:
        with self._lock:
            if self._frame is None:
                self._frame = self._fetch(self.robot_time)
            return self._frame

    def __repr__(self) -> str:
        state = "fetched" if self._frame is not None else "held"
        return f"HeldFrame(robot_time={self.robot_time!r}, seq={self.seq}, {state})"


def _may_hold_orientation(data: bytes) -> bool:
    """Whether OpenCV could find an EXIF orientation in ``data`` (else imdecode may skip it).

    OpenCV reads a JPEG's orientation from an APP1 (Exif) segment and nowhere else. A JPEG's
    entropy-coded data never holds the bytes 0xFF 0xE1 (a 0xFF there is followed by 0x00 or a
    restart marker), so a stray match only sends a frame the default way. Not a JPEG: True.
    """
    return data[:2] != b"\xff\xd8" or b"\xff\xe1" in data


@dataclass(frozen=True, slots=True)
class AudioChunk:
    """One 32 ms microphone buffer: (512, 2) int16, left and right.

    ``gap`` counts the chunks missing between the previous chunk this consumer received and this
    one (0 when continuous), so a consumer always knows when sound was lost.
    """

    robot_time: float
    seq: int
    rate: int
    samples: np.ndarray
    gap: int = 0
    received: float = 0.0


@dataclass(slots=True)
class LinkStats:
    """Counters and figures about the link, for ``aibo status`` and logs."""

    connected: bool = False
    reconnects: int = 0
    bytes_received: int = 0
    messages: int = 0
    protocol_errors: int = 0
    robot_errors: int = 0  # `!!!` replies to driver commands
    unsolicited: int = 0  # messages with tags the driver did not send (battery monitor...)
    camera_frames: int = 0
    sensor_frames: int = 0
    audio_chunks: int = 0
    audio_gaps: int = 0  # chunks the robot never delivered
    audio_overflows: int = 0  # chunks dropped because a consumer fell too far behind
    last_error: str = ""
    kernel_id: str = ""  # the `U...` id from the banner
    banner: list[str] = field(default_factory=list)
