"""Perception: camera frames, microphone chunks and sensor frames in, one observation out.

Pure (no sockets, threads or clocks). ``OBSERVATION.md`` documents every field.
"""

from aibo_driver.perception.perceiver import (
    BallObservation,
    Observation,
    Perception,
    PerceptionConfig,
    PerceptionError,
    SoundLevel,
)

__all__ = [
    "BallObservation",
    "Observation",
    "Perception",
    "PerceptionConfig",
    "PerceptionError",
    "SoundLevel",
]
