"""Perception: camera frames, microphone chunks and sensor frames in, one observation out.

Pure (no sockets, threads or clocks). ``OBSERVATION.md`` documents every field. The observation
and its state are :mod:`.perceiver`'s; the signal processing is :mod:`.vision`'s (frame decode,
pink segmentation) and :mod:`.hearing`'s (power spectrum, bands, ILD).
"""

from aibo_driver.perception.hearing import band_mask, band_power, power_spectrum
from aibo_driver.perception.perceiver import (
    BallObservation,
    Observation,
    Perception,
    PerceptionConfig,
    SoundLevel,
)
from aibo_driver.perception.vision import (
    REFERENCE_PIXELS,
    PerceptionError,
    PinkBlob,
    segment_pink,
)

__all__ = [
    "REFERENCE_PIXELS",
    "BallObservation",
    "Observation",
    "Perception",
    "PerceptionConfig",
    "PerceptionError",
    "PinkBlob",
    "SoundLevel",
    "band_mask",
    "band_power",
    "power_spectrum",
    "segment_pink",
]
