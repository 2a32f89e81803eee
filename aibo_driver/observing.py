"""``observe()`` for every backend: a Perception fed from a robot's own streams.

:class:`~aibo_driver.base.StreamingRobot` owns one, so every backend (the Robot, the recording
player and, when its server sends no usable observation vectors, the Link client) computes the
observation the same way: the latest sensor frame, the latest camera frame, and every
microphone chunk since the previous call.
Each frame is fed once, however often ``observe()`` is called; a camera frame is decoded only
when an observation's ball (or camera age) is read (and a held one, ``frames=fetch``, fetched
from the robot then), and a corrupt one is reported then. The
feeder follows the audio from its creation (the last 64 chunks, 2 s), so the first observation
already hears the room.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING

from aibo_driver.errors import CorruptFrame
from aibo_driver.streams import AudioStream, LatestSlot
from aibo_driver.types import CameraFrame, HeldFrame, SensorFrame

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = ["ObservationFeeder"]

log = logging.getLogger(__name__)


class ObservationFeeder:
    """Feeds one Perception from a robot's stream slots; thread-safe. ``on_corrupt(err)`` is
    called for a camera frame that does not decode (the previous camera features are kept)."""

    def __init__(
        self,
        sensors: LatestSlot[SensorFrame],
        camera: LatestSlot[CameraFrame | HeldFrame],
        audio: AudioStream,
        on_corrupt: Callable[[CorruptFrame], None] | None = None,
    ) -> None:
        self._sensors = sensors
        self._camera = camera
        self._on_corrupt = on_corrupt
        self._perception = None
        self._audio_sub = audio.subscribe(maxlen=64, warn=False)
        self._seen: tuple[object, object] = (None, None)
        self._lock = threading.Lock()

    def observe(self) -> Observation:
        """Feed what is new in the streams and return the observation."""
        with self._lock:
            if self._perception is None:  # perception is pure; loaded when first used
                from aibo_driver.perception.perceiver import Perception

                self._perception = Perception()
            seen_sensors, seen_camera = self._seen
            frame = self._sensors.get()
            if frame is not None and frame is not seen_sensors:
                self._perception.update_sensors(frame)
            image = self._camera.get()
            if image is not None and image is not seen_camera:
                # Decoded when an observation's ball is read (a brain reads it now and then).
                self._perception.defer_camera(image, self._skipped)
            for chunk in self._audio_sub.drain():
                self._perception.update_audio(chunk)
            self._seen = (frame, image)
            return self._perception.observation()

    def _skipped(self, err: CorruptFrame) -> None:
        """A camera frame that does not decode (found when it was decoded)."""
        log.warning("camera frame skipped: %s", err)
        if self._on_corrupt is not None:
            self._on_corrupt(err)

    def close(self) -> None:
        """Stop following the audio stream."""
        with self._lock:
            self._audio_sub.close()
