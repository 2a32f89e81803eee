"""PC-side audio for the play room: the speaker's pure tone, playback and recording through
sounddevice (PortAudio), WAV files with the stdlib ``wave`` module, and conversion to what the
ERS-7 speaker takes (16 kHz mono int16).

sounddevice (the ``[audio]`` extra) is imported on first use, so this module loads without it
and on machines without PortAudio. Without the package, playback and recording raise
:class:`~protocols.extras.MissingExtra`, which names the extra; every PortAudio problem (library
missing, no device, device refuses the format) is raised as :class:`AudioUnavailable` with a
one-line reason.
"""

from __future__ import annotations

import logging
import math
import struct
import wave
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from aibo_driver.errors import BadArgument, PersistentError
from protocols import ers7
from protocols.extras import MissingExtra

__all__ = [
    "ROBOT_RATE",
    "AudioFormatError",
    "AudioUnavailable",
    "Player",
    "load_wav",
    "play",
    "play_tone",
    "record",
    "require_device",
    "resample",
    "sounddevice",
    "to_robot_speaker",
    "tone",
    "tone_blocks",
]

log = logging.getLogger(__name__)

#: The rate the ERS-7 speaker is fed (and the microphones deliver).
ROBOT_RATE = ers7.SPEAKER.rate


class AudioUnavailable(PersistentError):
    """PortAudio or a usable audio device is missing on this PC."""


class AudioFormatError(PersistentError, ValueError):
    """A WAV file (or sample array) this module cannot read."""


def sounddevice() -> ModuleType:
    """The sounddevice module.

    Raises :class:`~protocols.extras.MissingExtra` if sounddevice is not installed (the
    ``[audio]`` extra) and :class:`AudioUnavailable` if PortAudio cannot be loaded.
    """
    try:
        import sounddevice as sd
    except ModuleNotFoundError as err:
        raise MissingExtra("audio", "sounddevice", "PC audio (aibo tone, listen, say)") from err
    except OSError as err:  # sounddevice raises OSError when libportaudio is not found
        raise AudioUnavailable(
            f"PortAudio is not installed ({err}); install it with "
            "'apt-get install libportaudio2' (or 'make system-deps')"
        ) from err
    return sd


def require_device(kind: str, device: int | str | None = None) -> dict[str, Any]:
    """PortAudio's description of the ``"input"`` or ``"output"`` device to use (None: the
    system default).

    Raises :class:`AudioUnavailable` when there is none or PortAudio is missing, and
    :class:`~protocols.extras.MissingExtra` without sounddevice.
    """
    sd = sounddevice()
    try:
        return dict(sd.query_devices(device, kind))
    except (sd.PortAudioError, ValueError) as err:
        which = "default" if device is None else repr(device)
        raise AudioUnavailable(f"no audio {kind} device ({which}: {err})") from err


# ---------------------------------------------------------------------------- signals


def _check_tone(freq_hz: float, volume: float, rate: int) -> None:
    if not 0.0 < freq_hz < rate / 2:
        raise BadArgument(
            f"tone frequency must be between 0 and {rate / 2:g} Hz (half the sample rate "
            f"{rate} Hz), got {freq_hz}"
        )
    if not 0.0 <= volume <= 1.0:
        raise BadArgument(f"volume must be 0..1 (fraction of full scale), got {volume}")


def tone(freq_hz: float, seconds: float, volume: float = 0.5, rate: int = ROBOT_RATE) -> np.ndarray:
    """A pure tone, int16 mono, amplitude ``volume`` x full scale, 10 ms fades (no clicks).

    Raises :class:`~protocols.errors.BadArgument` if ``freq_hz`` is not between 0 and half of
    ``rate``, ``volume`` is not 0..1 or ``seconds`` is not positive.
    """
    _check_tone(freq_hz, volume, rate)
    if not seconds > 0:
        raise BadArgument(f"tone duration (seconds) must be > 0, got {seconds}")
    n = round(seconds * rate)
    t = np.arange(n) / rate
    wave_ = np.sin(2 * np.pi * freq_hz * t)
    fade = min(round(0.01 * rate), n // 2)
    if fade:
        ramp = np.linspace(0.0, 1.0, fade, endpoint=False)
        wave_[:fade] *= ramp
        wave_[n - fade :] *= ramp[::-1]
    return np.round(wave_ * volume * 32767).astype(np.int16)


def tone_blocks(
    freq_hz: float, volume: float, rate: int, block: int = 1024
) -> Iterator[np.ndarray]:
    """An endless tone as int16 mono blocks with continuous phase (for streaming any duration).

    Raises :class:`~protocols.errors.BadArgument` (on the first block) if ``freq_hz`` is not
    between 0 and half of ``rate`` or ``volume`` is not 0..1.
    """
    _check_tone(freq_hz, volume, rate)
    step = 2 * np.pi * freq_hz / rate
    phase = 0.0
    k = np.arange(block)
    while True:
        yield np.round(np.sin(phase + step * k) * volume * 32767).astype(np.int16)
        phase = math.fmod(phase + step * block, 2 * np.pi)


# ---------------------------------------------------------------------------- files and formats


def load_wav(path: str | Path) -> tuple[np.ndarray, int]:
    """Read a PCM WAV file: (samples (N, channels) int16, rate). 8/16/24/32-bit PCM is accepted.

    Raises :class:`AudioFormatError` if the file cannot be read or is not such a WAV file.
    """
    try:
        with wave.open(str(path), "rb") as w:
            channels, width, rate = w.getnchannels(), w.getsampwidth(), w.getframerate()
            raw = w.readframes(w.getnframes())
    # wave.Error covers non-PCM (float, ADPCM) files; the stdlib's chunk reader raises EOFError,
    # struct.error or a bare RuntimeError on some truncated headers.
    except (wave.Error, EOFError, struct.error, RuntimeError) as err:
        raise AudioFormatError(f"{path}: not a PCM WAV file ({err or type(err).__name__})") from err
    except OSError as err:
        raise AudioFormatError(f"cannot read {path}: {err.strerror or err}") from err
    if channels < 1 or rate <= 0:
        raise AudioFormatError(f"{path}: WAV header says {channels} channels at {rate} Hz")
    usable = len(raw) - len(raw) % (channels * width)
    data = np.frombuffer(raw[:usable], np.uint8).reshape(-1, width)
    if width == 1:  # 8-bit WAV is unsigned
        pcm = (data[:, 0].astype(np.int16) - 128) << 8
    elif width in (2, 3, 4):
        # little-endian signed: keep the top 16 bits
        pcm = data[:, -2:].copy().view("<i2")[:, 0]
    else:
        raise AudioFormatError(f"{path}: {8 * width}-bit samples are not supported")
    return pcm.reshape(-1, channels).astype(np.int16), rate


def resample(samples: np.ndarray, rate_in: int, rate_out: int) -> np.ndarray:
    """Band-limited resampling of float samples (N,) or (N, C) by FFT (ideal low-pass).

    Mirror padding at both ends keeps the FFT's wrap-around from smearing the start into the end.
    Meant for clips (the whole signal is transformed at once).

    Raises :class:`~protocols.errors.BadArgument` if a rate is not positive.
    """
    x = np.asarray(samples, dtype=np.float64)
    if rate_in <= 0 or rate_out <= 0:
        raise BadArgument(f"sample rates must be > 0 Hz, got {rate_in} -> {rate_out}")
    if rate_in == rate_out or x.shape[0] == 0:
        return x.copy()
    n = x.shape[0]
    n_out = round(n * rate_out / rate_in)
    pad = min(n - 1, rate_in // 20)  # 50 ms
    widths = [(pad, pad)] + [(0, 0)] * (x.ndim - 1)
    xp = np.pad(x, widths, mode="reflect") if pad > 0 else x
    m = xp.shape[0]
    m_out = max(1, round(m * rate_out / rate_in))
    spectrum = np.fft.rfft(xp, axis=0)
    keep = min(spectrum.shape[0], m_out // 2 + 1)
    out_spectrum = np.zeros((m_out // 2 + 1, *x.shape[1:]), dtype=complex)
    out_spectrum[:keep] = spectrum[:keep]
    y = np.fft.irfft(out_spectrum, n=m_out, axis=0) * (m_out / m)
    start = round(pad * rate_out / rate_in)
    return y[start : start + n_out]


def to_robot_speaker(samples: np.ndarray, rate: int) -> np.ndarray:
    """Any int16 (N,) or (N, C) sound at ``rate`` -> int16 mono at 16 kHz for play_sound().

    Raises :class:`AudioFormatError` if ``samples`` is not int16 (N,) or (N, C), and
    :class:`~protocols.errors.BadArgument` if ``rate`` is not positive.
    """
    x = np.asarray(samples)
    if x.dtype != np.int16 or x.ndim not in (1, 2):
        raise AudioFormatError(f"expected int16 samples (N,) or (N, C), got {x.dtype} {x.shape}")
    mono = x.astype(np.float64) if x.ndim == 1 else x.astype(np.float64).mean(axis=1)
    y = resample(mono, rate, ROBOT_RATE)
    return np.clip(np.round(y), -32768, 32767).astype(np.int16)


# ---------------------------------------------------------------------------- PortAudio


def play(samples: np.ndarray, rate: int, device: int | str | None = None) -> None:
    """Play int16 (N,) or (N, C) samples on the PC and wait until they are done.

    Raises :class:`~protocols.extras.MissingExtra` without sounddevice and
    :class:`AudioUnavailable` without PortAudio or a usable output device.
    """
    x = np.asarray(samples)
    channels = 1 if x.ndim == 1 else x.shape[1]
    with Player(rate, channels, device) as out:
        out.write(x.reshape(-1, channels))


def play_tone(
    freq_hz: float, seconds: float, volume: float = 0.5, device: int | str | None = None
) -> float:
    """Play a pure tone at the device's own rate for ``seconds`` (streamed, any length).

    Returns the seconds written. Raises :class:`~protocols.errors.BadArgument` if ``seconds``
    is not positive, ``freq_hz`` is not below half the device's rate or ``volume`` is not 0..1,
    :class:`~protocols.extras.MissingExtra` without sounddevice and :class:`AudioUnavailable`
    without PortAudio or a usable output device.
    """
    if not seconds > 0:
        raise BadArgument(f"tone duration (seconds) must be > 0, got {seconds}")
    rate = round(require_device("output", device)["default_samplerate"])
    total = round(seconds * rate)
    written = 0
    with Player(rate, 1, device) as out:
        for block in tone_blocks(freq_hz, volume, rate):
            block = block[: total - written]
            out.write(block.reshape(-1, 1))
            written += len(block)
            if written >= total:
                break
    return written / rate


def record(
    seconds: float, device: int | str | None = None, channels: int = 1
) -> tuple[np.ndarray, int]:
    """Record from the PC microphone at the device's own rate: (int16 (N, channels), rate).

    Raises :class:`~protocols.errors.BadArgument` if ``seconds`` is not positive,
    :class:`~protocols.extras.MissingExtra` without sounddevice and :class:`AudioUnavailable`
    without PortAudio or a usable input device.
    """
    if not seconds > 0:
        raise BadArgument(f"recording length (seconds) must be > 0, got {seconds}")
    sd = sounddevice()
    rate = round(require_device("input", device)["default_samplerate"])
    try:
        data = sd.rec(
            round(seconds * rate),
            samplerate=rate,
            channels=channels,
            dtype="int16",
            device=device,
            blocking=True,
        )
    except sd.PortAudioError as err:
        raise AudioUnavailable(f"cannot record from the audio input: {err}") from err
    return np.asarray(data), rate


class Player:
    """A blocking int16 output stream: ``with Player(16000, 2) as out: out.write(block)``.

    Entering raises :class:`~protocols.extras.MissingExtra` without sounddevice and
    :class:`AudioUnavailable` without PortAudio or an output device that takes the format.
    """

    def __init__(self, rate: int, channels: int, device: int | str | None = None) -> None:
        self.rate, self.channels = int(rate), int(channels)
        self._device = device
        self._stream: Any = None

    def __enter__(self) -> Player:
        sd = sounddevice()
        info = require_device("output", self._device)
        try:
            self._stream = sd.OutputStream(
                samplerate=self.rate, channels=self.channels, dtype="int16", device=self._device
            )
            self._stream.start()
        except (sd.PortAudioError, ValueError) as err:
            raise AudioUnavailable(
                f"audio output {info.get('name', '?')!r} refuses {self.channels} channel(s) "
                f"of int16 at {self.rate} Hz: {err}"
            ) from err
        log.info(
            "playing on %s at %d Hz, %d channel(s)", info.get("name"), self.rate, self.channels
        )
        return self

    def write(self, block: np.ndarray) -> None:
        """Queue (N, channels) int16 samples; blocks while the device buffer is full."""
        x = np.ascontiguousarray(block, dtype=np.int16).reshape(-1, self.channels)
        underflowed = self._stream.write(x)
        if underflowed:
            log.debug("audio output underflow")

    def __exit__(self, *exc: object) -> None:
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                if exc[0] is None:
                    stream.stop()  # plays what is queued
                else:
                    stream.abort()
            finally:
                stream.close()
