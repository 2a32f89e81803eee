"""Sound in the room and the ERS-7's two ear microphones.

Sources: the tone speaker (always on), the experimenter's claps and whistles, and the robot's own
loudspeaker (:meth:`Soundscape.play`). Each reaches each ear along a direct path and one image
source per wall (an attenuated, delayed echo), with 1/r falloff and an ear directivity that makes
the ear facing a source louder. Background noise and walking motor noise are added at the end.

Audio is synthesised lazily when the microphones are read, from the sample index of robot time, so a
read every 32 ms continues the previous one sample for sample: the tone's phase comes from absolute
time, and its per-ear amplitude/phase (a phasor summed over paths) is interpolated across each
buffer so that a moving robot hears no clicks.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

from emulator.world.config import RoomConfig
from protocols import ers7
from protocols.errors import BadArgument

__all__ = ["RATE", "Clip", "Listener", "Soundscape", "clap", "whistle"]

RATE = ers7.MICROPHONE.rate
FRAMES = ers7.MICROPHONE.frames_per_buffer
_INT16 = np.iinfo(np.int16)
_NOISE_FRAMES = 1 << 18  # 16 s of noise at 16 kHz


@dataclass(frozen=True, slots=True)
class Clip:
    """A finite sound: ``samples`` (float, int16 scale at 1 m) from absolute sample ``start``.
    ``position`` None means the robot's own loudspeaker."""

    start: int
    samples: np.ndarray
    position: tuple[float, float, float] | None

    @property
    def end(self) -> int:
        return self.start + len(self.samples)


@dataclass(frozen=True, slots=True)
class Listener:
    """Where the robot's ears are, which way they face, and how loud its motors are (0..1)."""

    ears: np.ndarray  # (2, 3): left, right
    axes: np.ndarray  # (2, 3): unit vectors out of each ear
    own_speaker: np.ndarray  # (3,)
    motor_activity: float


class Soundscape:
    """All the room's sound sources; :meth:`record` gives the microphones' latest buffer."""

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        self._cfg = cfg
        self._rng = rng
        self._clips: list[Clip] = []
        self._queue_end = 0  # where the robot speaker's queue ends (absolute sample)
        self._buf = np.zeros((FRAMES, 2))
        self._recorded_to: int | None = None
        self._tone_phasor: np.ndarray | None = None
        # see _tone: (the ears' and their axes' bytes, the phasor, the arrays they were read from)
        self._tone_at_ears: tuple[bytes, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._noise_bank: np.ndarray | None = None
        sx, sy = cfg.speaker_position
        self._tone_at = np.array([sx, sy, 0.8 * cfg.speaker_size[2]])
        self._tone_images = self._images(self._tone_at)  # the speaker never moves
        self._omega = 2.0 * np.pi * cfg.tone_hz / RATE
        self._carrier = np.exp(1j * self._omega * np.arange(FRAMES))
        # A whole buffer's interpolation, as the complex numbers numpy casts the float ramp to.
        self._ramp = (np.arange(1, FRAMES + 1) / FRAMES).astype(complex)

    # --- sources

    def add(self, clip: Clip) -> None:
        """A sound at a place in the room (the experimenter's)."""
        self._clips.append(clip)

    def play(self, now: int, samples: np.ndarray, rate: int) -> None:
        """Queue samples (int16 mono, or (n, 2) mixed down) on the robot's loudspeaker at sample
        ``now``; they play after whatever is already queued.

        Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) for samples that are not
        numbers shaped (n,) or (n, 2), or are not finite, or a rate outside 1000..48000 Hz.
        """
        data = np.asarray(samples)
        if data.ndim == 2 and data.shape[1] == 2:
            data = data.mean(axis=1)
        if data.ndim != 1 or not (
            np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)
        ):
            raise BadArgument(
                f"expected int16 samples shaped (n,) or (n, 2), got {data.dtype} "
                f"{np.shape(samples)}"
            )
        if (
            isinstance(rate, bool)
            or not isinstance(rate, int | np.integer)
            or not 1000 <= rate <= 48000
        ):
            raise BadArgument(f"sample rate must be an integer 1000..48000 Hz, got {rate!r}")
        if not np.all(np.isfinite(data)):
            raise BadArgument("samples must be finite")
        data = data.astype(np.float64)
        if rate != RATE and len(data):
            n_out = max(1, round(len(data) * RATE / rate))
            data = np.interp(np.arange(n_out) * (rate / RATE), np.arange(len(data)), data)
        if not len(data):
            return
        start = max(now, self._queue_end)
        self._clips.append(Clip(start, data * self._cfg.own_speaker_level, None))
        self._queue_end = start + len(data)

    def speaker_remaining(self, now: int) -> float:
        """Seconds of robot-speaker sound still queued after sample ``now``."""
        return max(self._queue_end - now, 0) / RATE

    # --- the microphones

    def record(self, now: int, listener: Listener) -> np.ndarray:
        """The latest :data:`FRAMES` stereo frames to absolute sample ``now``, int16 (L, R)."""
        gap = FRAMES + 1 if self._recorded_to is None else now - self._recorded_to
        new = min(FRAMES, gap)
        if new > 0:
            # After a gap (or at the start) there is no previous phasor to continue from.
            chunk = self._synthesise(now - new, now, listener, fresh=gap > FRAMES)
            # (a whole buffer's worth, as every 32 ms read is, replaces it without a copy)
            self._buf = chunk if new == FRAMES else np.concatenate([self._buf[new:], chunk])
            self._recorded_to = now
            self._clips = [c for c in self._clips if c.end + RATE > now]  # echoes die within 1 s
        out = np.rint(self._buf)  # np.round without its wrapper: read every 32 ms
        np.minimum(np.maximum(out, _INT16.min, out=out), _INT16.max, out=out)
        return out.astype(np.int16)

    def _synthesise(self, s0: int, s1: int, ear: Listener, fresh: bool) -> np.ndarray:
        cfg = self._cfg
        n = s1 - s0
        # The tone: one phasor per ear, interpolated from the last buffer's. The carrier at sample
        # k is exp(i w k) = exp(i w s0) * _CARRIER[k - s0]; the phase of s0 is taken modulo 2 pi.
        phasor = self._tone(ear)
        old = phasor if fresh or self._tone_phasor is None else self._tone_phasor
        self._tone_phasor = phasor
        start = cmath.exp(1j * ((self._omega * s0) % (2.0 * math.pi)))
        ramp = self._ramp if n == FRAMES else (np.arange(1, n + 1) / n).astype(complex)
        # carrier * (start * (old + (phasor - old) * ramp)), one row per ear: the same operations
        # on the same operands in the same order as on (n, 2) columns, in place, without
        # broadcasting two-element rows over n (which costs numpy twice as much).
        tone = (phasor - old)[:, None] * ramp
        np.add(old[:, None], tone, out=tone)
        np.multiply(start, tone, out=tone)
        np.multiply(self._carrier[:n], tone, out=tone)
        out = np.empty((n, 2))
        np.copyto(out.T, tone.imag)
        # Finite clips: direct path and echoes at whole-sample delays.
        for clip in self._clips:
            if clip.start >= s1 or clip.end + RATE <= s0:
                continue
            src = ear.own_speaker if clip.position is None else np.asarray(clip.position)
            gain, delay = self._paths(src, ear)
            lag = np.round(delay * RATE).astype(int)
            for e in range(2):
                for g, d in zip(gain[e], lag[e], strict=True):
                    a = max(s0, clip.start + d)
                    b = min(s1, clip.end + d)
                    if a < b:
                        out[a - s0 : b - s0, e] += (
                            g * clip.samples[a - d - clip.start : b - d - clip.start]
                        )
        sigma = np.hypot(cfg.mic_noise, cfg.motor_noise * ear.motor_activity)
        if sigma > 0.0:
            out += sigma * self._noise(s0, s1)
        return out

    def _tone(self, ear: Listener) -> np.ndarray:
        """The tone's phasor at each ear, summed over its paths; worked out anew only when the
        ears moved (a robot standing still keeps it)."""
        last = self._tone_at_ears
        if last is not None and last[2] is ear.ears and last[3] is ear.axes and not (
            ear.ears.flags.writeable or ear.axes.flags.writeable
        ):
            return last[1]  # the very same read-only arrays: the same places
        key = ear.ears.tobytes() + ear.axes.tobytes()
        if last is None or last[0] != key:
            gain, delay = self._paths(self._tone_at, ear, self._tone_images)
            phasor = np.add.reduce(gain * np.exp(-1j * self._omega * delay * RATE), axis=1)
            phasor *= self._cfg.tone_level
            phasor.setflags(write=False)  # kept from buffer to buffer
        else:
            phasor = last[1]
        self._tone_at_ears = (key, phasor, ear.ears, ear.axes)
        return phasor

    def _noise(self, s0: int, s1: int) -> np.ndarray:
        """Unit Gaussian noise for samples [s0, s1), a function of the absolute sample index (so the
        stream does not depend on how often it is read); from a bank that repeats every 16 s."""
        if self._noise_bank is None:
            self._noise_bank = self._rng.normal(size=(_NOISE_FRAMES, 2)).astype(np.float32)
        a, b = s0 % _NOISE_FRAMES, s1 % _NOISE_FRAMES
        if a < b:
            return self._noise_bank[a:b]
        return np.concatenate([self._noise_bank[a:], self._noise_bank[:b]])

    def _paths(
        self, src: np.ndarray, ear: Listener, images: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gain and delay (s) of the direct path and one echo per wall, from ``src`` to each ear:
        arrays shaped (2 ears, paths). ``images``: :meth:`_images` of ``src``, if known."""
        cfg = self._cfg
        points, reflect = self._images(src) if images is None else images
        vec = points[None, :, :] - ear.ears[:, None, :]
        r = np.maximum(np.sqrt(np.add.reduce(vec**2, axis=2)), 0.05)
        cos = np.add.reduce(vec * ear.axes[:, None, :], axis=2) / r
        d = cfg.ear_directivity
        gain = reflect[None, :] * (d + (1.0 - d) * cos) / r
        return gain, r / cfg.speed_of_sound

    def _images(self, src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A source and its mirror images in the walls (paths, 3), and each path's reflectance."""
        cfg = self._cfg
        size = cfg.size
        images = [src]
        reflect = [1.0]
        # A wall echoes a source only from the side the source is on (the room's inside).
        x, y, z = src
        for inside, image in (
            (x > 0.0, (-x, y, z)),
            (x < size, (2 * size - x, y, z)),
            (y > 0.0, (x, -y, z)),
            (y < size, (x, 2 * size - y, z)),
        ):
            if inside:
                images.append(image)
                reflect.append(cfg.wall_reflectance)
        return np.asarray(images), np.asarray(reflect)


def clap(rng: np.random.Generator, level: float) -> np.ndarray:
    """One to three hand claps about 0.3 s apart: sharp noise bursts decaying in a few ms."""
    count = int(rng.integers(1, 4))
    spacing = int(rng.uniform(0.25, 0.4) * RATE)
    burst = int(0.04 * RATE)
    envelope = np.exp(-np.arange(burst) / (0.006 * RATE))
    out = np.zeros(spacing * (count - 1) + burst)
    for i in range(count):
        out[i * spacing : i * spacing + burst] += level * envelope * rng.normal(0.0, 0.5, burst)
    return out


def whistle(rng: np.random.Generator, level: float, band: tuple[float, float]) -> np.ndarray:
    """A 0.4-1 s whistle in ``band`` (Hz) with a slight glide and vibrato, soft on and off."""
    n = int(rng.uniform(0.4, 1.0) * RATE)
    t = np.arange(n) / RATE
    f0 = rng.uniform(band[0] + 150.0, band[1] - 150.0)
    freq = f0 + rng.uniform(-150.0, 150.0) * t / t[-1] + 40.0 * np.sin(2.0 * np.pi * 6.0 * t)
    phase = 2.0 * np.pi * np.cumsum(freq) / RATE
    envelope = np.minimum(1.0, np.minimum(t, t[-1] - t) / 0.02)
    return level * envelope * np.sin(phase)
