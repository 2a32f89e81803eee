"""Hearing for perception: power spectra of microphone windows, the power of frequency bands, and
the interaural level difference (ILD) that says from which side a sound comes.

Pure functions over int16 sample arrays (NumPy FFT); the Hann windows are cached per size and rate.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["band_mask", "band_power", "ild", "power_spectrum"]


def power_spectrum(samples: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Bin frequencies (Hz) and per-bin mean-square power (re full scale) of int16 (N, C) samples
    (or of a stack of such windows, (..., N, C): one FFT call, the same numbers as one each).

    Hann-windowed FFT, scaled so that summing the bins of a band gives that band's mean square:
    a sine of amplitude A (full scale 1) reads A**2 / 2 whatever N.
    """
    n = samples.shape[-2]
    key = (n, float(rate))
    if key not in _WINDOWS:
        window = np.hanning(n)
        # One-sided spectrum: 2x for the negative frequencies; Parseval divides by N; the window's
        # energy sum(w^2) is divided out so the result is the signal's own mean square.
        scale = 2.0 / (n * float(np.sum(window**2)))
        column = window.astype(np.float32)[:, None]  # one weight per frame, for every channel
        _WINDOWS[key] = (column, scale / 32768.0**2, np.fft.rfftfreq(n, 1.0 / rate))
    window, scale, freqs = _WINDOWS[key]
    fx = np.fft.rfft(np.multiply(samples, window, dtype=np.float32), axis=-2)
    power = np.square(fx.real)  # re^2 + im^2, scaled: in place, in float32 as ever
    power += np.square(fx.imag)
    power *= scale
    return freqs, power


_WINDOWS: dict[tuple[int, float], tuple[np.ndarray, float, np.ndarray]] = {}


def band_mask(
    freqs: np.ndarray, band: tuple[float, float], exclude: Sequence[tuple[float, float]] = ()
) -> np.ndarray:
    """Bins of ``freqs`` inside ``band`` (inclusive) and outside every ``exclude`` band."""
    mask = (freqs >= band[0]) & (freqs <= band[1])
    for lo, hi in exclude:
        mask &= (freqs < lo) | (freqs > hi)
    return mask


def band_power(samples: np.ndarray, rate: float, band: tuple[float, float]) -> np.ndarray:
    """Mean-square power (re full scale) of one band of int16 ``samples`` (N, C), per channel."""
    freqs, power = power_spectrum(samples, rate)
    return power[band_mask(freqs, band)].sum(axis=0)


def ild(left_power: float, right_power: float, floor_power: float) -> float:
    """(L - R) / (L + R) of RMS amplitudes; 0 when neither ear is above the floor."""
    if max(left_power, right_power) <= floor_power:
        return 0.0
    left, right = math.sqrt(max(left_power, 0.0)), math.sqrt(max(right_power, 0.0))
    return (left - right) / (left + right)
