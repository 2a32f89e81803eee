"""Microphones: the speaker's tone per ear, falloff, continuity, the robot's own voice, claps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.world.config import RoomConfig
from emulator.world.simulation import World
from protocols import ers7

RATE = ers7.MICROPHONE.rate
QUIET = {
    "mic_noise": 0.0,
    "motor_noise": 0.0,
    "clap_interval": math.inf,
    "whistle_interval": math.inf,
}


def level(x: np.ndarray, hz: float) -> float:
    """Amplitude of the ``hz`` component of one channel."""
    n = np.arange(len(x))
    return 2.0 * abs(np.dot(x.astype(float), np.exp(-2j * np.pi * hz * n / RATE))) / len(x)


def tone_levels(w: World) -> tuple[float, float]:
    """The tone's level per ear, once the robot has been still for a buffer (a robot put down
    somewhere new hears the tone glide over one buffer from where it was)."""
    w.microphone()
    w.step(32)
    buf = w.microphone()
    hz = w.config.tone_hz
    return level(buf[:, 0], hz), level(buf[:, 1], hz)


def test_buffer_shape_and_type() -> None:
    buf = World(seed=0).microphone()
    assert buf.shape == (ers7.MICROPHONE.frames_per_buffer, 2) and buf.dtype == np.int16
    assert buf.nbytes == ers7.MICROPHONE.buffer_bytes


def test_the_ear_facing_the_speaker_hears_the_tone_louder() -> None:
    w = World(seed=0)
    sx, sy = w.config.speaker_position
    x, y = 0.7, 0.6
    towards = math.atan2(sy - y, sx - x)
    w.place_robot(x, y, towards - math.pi / 2)  # speaker on the left
    w.step(32)
    left, right = tone_levels(w)
    assert left > 1.5 * right
    w.place_robot(x, y, towards + math.pi / 2)  # speaker on the right
    w.step(32)
    left, right = tone_levels(w)
    assert right > 1.5 * left


def test_facing_the_speaker_both_ears_hear_it_alike_without_echoes() -> None:
    w = World(seed=0, config=RoomConfig(wall_reflectance=0.0))
    sx, sy = w.config.speaker_position
    w.place_robot(0.7, 0.6, math.atan2(sy - 0.6, sx - 0.7))
    w.step(32)
    left, right = tone_levels(w)
    assert left == pytest.approx(right, rel=0.05)
    w.set_joint("headPan", 1.0)  # looking left of it: the right ear now faces it
    w.step(500)
    left, right = tone_levels(w)
    assert right > 1.3 * left


def test_tone_is_louder_near_the_speaker() -> None:
    w = World(seed=0)
    sx, sy = w.config.speaker_position
    heading = math.atan2(sy - 0.3, sx - 1.0)
    w.place_robot(1.0, 0.3, heading)
    w.step(32)
    far = sum(tone_levels(w))
    w.place_robot(sx + 0.35, sy - 0.05, math.pi)
    w.step(32)
    near = sum(tone_levels(w))
    assert near > 2.0 * far


def test_stream_is_continuous_whatever_the_read_cadence() -> None:
    """Reads every 32 ms chain into the same stream as reads every 16 ms (noise included)."""
    frames = ers7.MICROPHONE.frames_per_buffer

    def stream(read_every_ms: int) -> np.ndarray:
        w = World(seed=5)
        w.place_robot(0.6, 0.5, 1.0)
        out = []
        for _ in range(640 // read_every_ms):
            w.step(read_every_ms)
            out.append(w.microphone()[frames - read_every_ms * RATE // 1000 :])
        return np.concatenate(out)

    a, b = stream(32), stream(16)
    assert a.shape == (640 * RATE // 1000, 2)
    assert np.array_equal(a, b)


def test_no_jumps_at_buffer_edges_while_walking_and_turning() -> None:
    """A moving robot hears the tone's level and phase change; the change must be as smooth
    across buffer edges as inside buffers."""
    frames = ers7.MICROPHONE.frames_per_buffer
    w = World(seed=0, config=RoomConfig(**QUIET))
    w.place_robot(0.3, 0.4, 0.0)
    w.walk(3.0, period=0.67)
    w.turn(3.0, period=3.0)  # an arc to the left
    chunks = []
    for _ in range(90):
        w.step(32)
        chunks.append(w.microphone())
    x = np.concatenate(chunks).astype(float)
    assert math.hypot(w.robot_pose[0] - 0.3, w.robot_pose[1] - 0.4) > 0.3  # it did move
    edge = np.zeros(len(x) - 2, bool)
    for b in range(frames, len(x), frames):
        edge[b - 2 : b + 1] = True  # second differences that span an edge
    for ch in range(2):
        d2 = np.abs(np.diff(x[:, ch], 2))
        assert d2[edge].max() <= 1.02 * d2[~edge].max() + 2.0


def test_walking_is_noisier_than_standing() -> None:
    still, walking = World(seed=0), World(seed=0)
    for w in (still, walking):
        w.place_robot(0.6, 0.3, 0.0)
    walking.turn(2.0, period=0.67)
    for w in (still, walking):
        w.step(480)
    hz = still.config.tone_hz

    def residual(w: World) -> float:
        """Power left once the tone's (amplitude^2 / 2) is taken out: the noise."""
        x = w.microphone()[:, 0].astype(float)
        return float(np.var(x) - level(x, hz) ** 2 / 2)

    assert residual(walking) > 4 * residual(still)


def test_the_robot_hears_its_own_speaker_and_the_queue_drains() -> None:
    w = World(seed=0, config=RoomConfig(**QUIET))
    beep = (8000 * np.sin(2 * np.pi * 1000 * np.arange(8000) / 8000)).astype(
        np.int16
    )  # 1 s at 8 kHz
    w.play(beep, 8000)
    w.play(np.stack([beep, beep], axis=1)[:4000], 8000)  # 0.5 s more, stereo mixed down
    assert w.speaker_remaining == pytest.approx(1.5)
    w.step(512)
    assert w.speaker_remaining == pytest.approx(1.5 - 0.512)
    left, right = (level(w.microphone()[:, ch], 1000.0) for ch in range(2))
    assert left > 300 and right > 300
    w.step(1500)
    assert w.speaker_remaining == 0.0
    assert level(w.microphone()[:, 0], 1000.0) < 5
    for bad in (np.zeros((10, 3)), np.zeros((2, 2, 2)), np.array(["a"])):
        with pytest.raises(ValueError):
            w.play(bad, 16000)
    with pytest.raises(ValueError):
        w.play(beep, 0)


def test_experimenter_claps_and_whistles_are_heard() -> None:
    cfg = RoomConfig(mic_noise=0.0, motor_noise=0.0, clap_interval=1.0, whistle_interval=1.5)
    w = World(seed=4, config=cfg)
    peaks, whistle_band = [], []
    for _ in range(300):
        w.step(32)
        buf = w.microphone()
        peaks.append(np.abs(buf).max())
        whistle_band.append(max(level(buf[:, 0], f) for f in np.arange(2800, 3601, 62.5)))
    names = [e[1] for e in w.events]
    assert names.count("clap") >= 3 and names.count("whistle") >= 3
    tone_only = World(seed=4, config=RoomConfig(**QUIET))
    tone_only.step(32)
    quiet_peak = np.abs(tone_only.microphone()).max()
    assert max(peaks) > 3 * quiet_peak
    assert max(whistle_band) > 100
