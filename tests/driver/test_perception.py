"""Perception: pink segmentation (Fig. 8's pink pixels, bright vs dim), the Check Ball geometry,
per-band sound levels and direction, claps, Sony's touch hysteresis, and the documented vector."""

from __future__ import annotations

import itertools
import math
import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aibo_driver.errors import BadArgument, UnknownName
from aibo_driver.perception.perceiver import (
    REFERENCE_PIXELS,
    Observation,
    Perception,
    PerceptionConfig,
    PerceptionError,
    band_mask,
    band_power,
    power_spectrum,
    segment_pink,
)
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame
from emulator.world.audio import clap
from emulator.world.camera import encode_jpeg
from emulator.world.config import RoomConfig
from emulator.world.simulation import World
from protocols import ers7

RATE = ers7.MICROPHONE.rate
N = ers7.MICROPHONE.frames_per_buffer
OBSERVATION_MD = (
    Path(__file__).resolve().parents[2] / "aibo_driver" / "perception" / "OBSERVATION.md"
)

# A pink like the Aibo toy ball's, BGR, and a beige carpet.
PINK = (180, 90, 255)
CARPET = (150, 175, 190)


def jpeg_frame(bgr: np.ndarray, t: float = 0.0, quality: int = 80) -> CameraFrame:
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return CameraFrame(t, 0, bgr.shape[1], bgr.shape[0], "jpeg", buf.tobytes())


def ycbcr_frame(bgr: np.ndarray, t: float = 0.0) -> CameraFrame:
    ycrcb = cv2.cvtColor(bgr, cv2.COLOR_BGR2YCrCb)
    data = np.ascontiguousarray(ycrcb[:, :, (0, 2, 1)]).tobytes()  # URBI order: Y, Cb, Cr
    return CameraFrame(t, 0, bgr.shape[1], bgr.shape[0], "YCbCr", data)


def scene(centre: tuple[float, float], radius: float, w: int = 208, h: int = 160) -> np.ndarray:
    """A pink disc on carpet; ``centre`` and ``radius`` in 208x160 pixels (scaled to w x h)."""
    img = np.empty((h, w, 3), np.uint8)
    img[:] = CARPET
    s = w / 208
    cv2.circle(img, (round(centre[0] * s), round(centre[1] * s)), round(radius * s), PINK, -1)
    return img


def sensors(t: float = 0.0, **values: float) -> SensorFrame:
    """A standing robot's sensor frame; keyword overrides go to joints or touch by name."""
    joints = dict.fromkeys(ers7.URBI_JOINT_ORDER, 0.0)
    touch = dict.fromkeys(("headSensor", "backSensorF", "backSensorM", "backSensorR"), 0.0)
    for name, value in values.items():
        (touch if name in touch else joints)[name] = value
    return SensorFrame(
        robot_time=t,
        seq=0,
        joints=joints,
        touch=touch,
        buttons={"pawLF": True, "pawRF": True, "pawLH": True, "pawRH": True, "chinSensor": False},
        distances={"distanceNear": 0.3, "distance": 0.9, "distanceChest": 0.45},
        accel=(0.1, 0.0, -9.8),
    )


def chunk(left: np.ndarray, right: np.ndarray, t: float = 0.0, gap: int = 0) -> AudioChunk:
    samples = np.stack([left, right], axis=1)
    return AudioChunk(t, 0, RATE, np.clip(np.round(samples), -32768, 32767).astype(np.int16), gap)


def sine(freq: float, amplitude: float, start: int = 0) -> np.ndarray:
    return amplitude * np.sin(2 * np.pi * freq * (start + np.arange(N)) / RATE)


def db(amplitude: float) -> float:
    """Level of a sine of this int16 amplitude, dB re full scale."""
    return 20 * math.log10(amplitude / 32768 / math.sqrt(2))


# ---------------------------------------------------------------------------- camera


def test_an_empty_perception_reads_missing_not_zero() -> None:
    o = Perception().observation()
    assert math.isnan(o.robot_time) and math.isnan(o.camera_age)
    assert not o.ball.visible and math.isnan(o.ball.x)
    assert math.isnan(o.joints["headPan"]) and math.isnan(o.distances["distance"])
    assert math.isnan(o.tone.left_db) and not o.clap and not o.back_pat


def same(a: Observation, b: Observation) -> bool:
    return np.array_equal(a.to_vector(np.float64), b.to_vector(np.float64), equal_nan=True)


def test_pink_ball_is_counted_located_and_sized() -> None:
    raw, jp = Perception(), Perception()
    raw.update_camera(ycbcr_frame(scene((160, 40), 20)))
    jp.update_camera(jpeg_frame(scene((160, 40), 20), t=2.0))
    area = math.pi * 20**2
    assert raw.observation().ball.pink_pixels == pytest.approx(area, rel=0.04)
    b = jp.observation().ball
    assert b.visible
    # JPEG's 4:2:0 chroma bleeds the pink about a pixel past the ball's edge
    assert area < b.pink_pixels < 1.2 * area
    assert b.pink_fraction == pytest.approx(b.pink_pixels / REFERENCE_PIXELS)
    assert b.x == pytest.approx(160 / 104 - 1, abs=0.02)  # right of centre
    assert b.y == pytest.approx(40 / 80 - 1, abs=0.03)  # above centre (image y grows downwards)


def test_no_pink_means_not_visible() -> None:
    p = Perception()
    img = np.empty((160, 208, 3), np.uint8)
    img[:] = CARPET
    cv2.rectangle(img, (10, 10), (60, 60), (40, 40, 200), -1)  # a red box is not pink
    cv2.rectangle(img, (100, 10), (160, 60), (200, 60, 60), -1)  # nor a blue one
    p.update_camera(jpeg_frame(img))
    b = p.observation().ball
    assert b.pink_pixels < 5 and not b.visible and math.isnan(b.x) and math.isnan(b.y)


def test_a_speck_is_not_a_ball() -> None:
    p = Perception()
    p.update_camera(ycbcr_frame(scene((100, 80), 2)))
    b = p.observation().ball
    assert 0 < b.pink_pixels < PerceptionConfig().min_ball_pixels and not b.visible


@pytest.mark.parametrize(("w", "h"), [(104, 80), (52, 40)])
def test_counts_scaled_to_208x160_do_not_depend_on_resolution(w: int, h: int) -> None:
    full, small = Perception(), Perception()
    full.update_camera(jpeg_frame(scene((70, 100), 24)))
    small.update_camera(jpeg_frame(scene((70, 100), 24, w, h)))
    a, b = full.observation().ball, small.observation().ball
    assert b.pink_pixels < a.pink_pixels
    # JPEG chroma bleed is a bigger share of a smaller ball: within 15% at 104x80, 25% at 52x40
    assert b.pink_pixels_208 == pytest.approx(a.pink_pixels_208, rel=0.15 if w > 52 else 0.25)
    assert (b.x, b.y) == pytest.approx((a.x, a.y), abs=0.05)


def test_raw_ycbcr_frames_segment_like_jpeg() -> None:
    img = scene((60, 120), 18)
    jp, raw = Perception(), Perception()
    jp.update_camera(jpeg_frame(img))
    raw.update_camera(ycbcr_frame(img))
    a, b = jp.observation().ball, raw.observation().ball
    assert b.pink_pixels == pytest.approx(math.pi * 18**2, rel=0.05)
    assert a.pink_pixels == pytest.approx(b.pink_pixels, rel=0.2)
    assert (b.x, b.y) == pytest.approx((a.x, a.y), abs=0.02)


def test_bad_frames_raise_and_keep_the_last_good_view() -> None:
    p = Perception()
    p.update_camera(jpeg_frame(scene((104, 80), 20), t=1.0))
    before = p.observation()
    bad = [
        CameraFrame(2.0, 1, 208, 160, "jpeg", b"\xff\xd8 not really a jpeg"),
        CameraFrame(2.0, 1, 208, 160, "YCbCr", b"\x00" * 100),
        CameraFrame(2.0, 1, 208, 160, "png", b""),
        CameraFrame(2.0, 1, 0, 0, "YCbCr", b""),
        CameraFrame(2.0, 1, 208, 160, "jpeg", b""),
    ]
    # a JPEG whose size is not what the header said
    small = jpeg_frame(scene((52, 40), 10, 104, 80))
    bad.append(CameraFrame(2.0, 1, 208, 160, "jpeg", small.data))
    for frame in bad:
        with pytest.raises(PerceptionError):
            p.update_camera(frame)
    assert same(p.observation(), before)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600), st.sampled_from(["jpeg", "YCbCr"]))
def test_fuzzed_camera_bytes_never_crash(data: bytes, fmt: str) -> None:
    p = Perception()
    try:
        p.update_camera(CameraFrame(0.0, 0, 16, 8, fmt, data))
    except PerceptionError:
        assert not p.observation().ball.visible
        return
    b = p.observation().ball
    assert 0 <= b.pink_pixels <= 16 * 8


# ---------------------------------------------------------------------------- Check Ball


def pink_rows(top: int, bottom: int) -> np.ndarray:
    img = np.empty((160, 208, 3), np.uint8)
    img[:] = CARPET
    img[top:bottom] = PINK
    return img


def _whole_frame_blob(image: np.ndarray, lower, upper) -> tuple:
    """The biggest blob labelled on the whole frame: what segment_pink must reproduce."""
    mask = cv2.inRange(image, np.array(lower, np.uint8), np.array(upper, np.uint8))
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n < 2:
        return (0,)
    biggest = 1 + int(np.argmax(stats[1:n, cv2.CC_STAT_AREA]))
    h, w = mask.shape
    cx, cy = centroids[biggest]
    return (int(np.count_nonzero(mask)), int(stats[biggest, cv2.CC_STAT_AREA]),
            2.0 * (cx + 0.5) / w - 1.0, 2.0 * (cy + 0.5) / h - 1.0)


BOX_LOWER, BOX_UPPER = (150, 180, 60), (255, 220, 140)  # the pink of blob_images


def blob_images(seed: int, count: int) -> list[np.ndarray]:
    """Pink blobs anywhere (odd corners too), specks and equal-area twins on a plain floor."""
    rng = np.random.default_rng(seed)
    pink, other = (200, 200, 100), (90, 128, 128)
    images = []
    for _ in range(count):
        image = np.full((160, 208, 3), other, np.uint8)
        for _ in range(int(rng.integers(0, 6))):
            x, y = int(rng.integers(0, 208)), int(rng.integers(0, 160))
            if rng.random() < 0.5:
                cv2.circle(image, (x, y), int(rng.integers(0, 25)), pink, -1)
            else:
                size = int(rng.integers(1, 4))
                image[y : y + size, x : x + size] = pink
                image[y + 50 : y + 50 + size, x - 40 : x - 40 + size] = pink  # a twin
        images.append(image)
    return images


def test_segmenting_the_pink_bounding_box_gives_the_whole_frames_numbers() -> None:
    # Equal-area twins: the tie goes to the blob OpenCV labels first. Bit-identical counts, areas
    # and centroids.
    for image in blob_images(11, 300):
        lower, upper = BOX_LOWER, BOX_UPPER
        blob = segment_pink(image, lower, upper)
        expected = _whole_frame_blob(image, lower, upper)
        if expected == (0,):
            assert blob.pink_pixels == 0
        else:
            assert (blob.pink_pixels, blob.blob_pixels, blob.x, blob.y) == expected


def test_opencv_on_one_thread_segments_as_its_thread_pool_does() -> None:
    # Importing vision runs OpenCV on one thread (its pool's spinning workers cost more than they
    # save on these frames); the pool's parallel labelling must give the same blobs, ties too.
    assert cv2.getNumThreads() == 1
    images = [*blob_images(12, 200), pink_rows(0, 160), pink_rows(30, 160)]
    one = [repr(segment_pink(image, BOX_LOWER, BOX_UPPER)) for image in images]
    cv2.setNumThreads(-1)  # OpenCV's default: a pool over every core
    try:
        assert cv2.getNumThreads() > 1 or (os.cpu_count() or 1) == 1
        pooled = [repr(segment_pink(image, BOX_LOWER, BOX_UPPER)) for image in images]
    finally:
        cv2.setNumThreads(1)
    assert pooled == one


def test_ball_between_forelimbs_needs_the_head_down_and_a_big_low_blob() -> None:
    held = pink_rows(30, 160)  # a ball against the chest fills the frame
    cases = [
        (dict(neck=-1.0, headTilt=-0.1), held, True, True),
        (dict(neck=-0.6), held, False, False),  # looking ahead: cannot tell
        (dict(neck=-1.0, headTilt=-0.1, headPan=0.8), held, False, False),  # looking sideways
        (dict(neck=-1.0, headTilt=-0.1), pink_rows(0, 100), True, False),  # big but high: ahead
        (dict(neck=-1.0, headTilt=-0.1), pink_rows(110, 160), True, False),  # low but small
    ]
    for joints, img, down, between in cases:
        p = Perception()
        p.update_sensors(sensors(**joints))
        p.update_camera(jpeg_frame(img))
        b = p.observation().ball
        assert (b.head_down, b.between_forelimbs) == (down, between), joints


# ---------------------------------------------------------------------------- sound


def test_band_power_reads_a_sines_mean_square() -> None:
    x = np.stack([sine(2000, 10000), sine(2000, 5000)], axis=1).astype(np.int16)
    p = band_power(x, RATE, (1900, 2100))
    assert p == pytest.approx([(10000 / 32768) ** 2 / 2, (5000 / 32768) ** 2 / 2], rel=0.01)
    assert band_power(x, RATE, (2700, 3700)).max() < 1e-4 * p.max()


def test_a_stack_of_windows_has_the_spectra_of_each_window_alone() -> None:
    # update_audio analyses the boundary window and the chunk in one FFT call: the numbers must
    # be exactly those of one call per window, or a seeded run would change.
    rng = np.random.default_rng(7)
    windows = rng.integers(-32768, 32767, size=(2, N, 2)).astype(np.int16)
    freqs, stacked = power_spectrum(windows, RATE)
    for k in range(2):
        alone_freqs, alone = power_spectrum(windows[k], RATE)
        assert np.array_equal(alone_freqs, freqs)
        assert np.array_equal(stacked[k], alone)
        band = (freqs >= 500) & (freqs <= 3000)
        assert np.array_equal(stacked[:, band].sum(axis=1)[k], alone[band].sum(axis=0))


def test_levels_are_the_masked_band_sums_exactly() -> None:
    # update_audio sums each band over a slice of its gathered bins; the levels must be, to the
    # bit, the sums over each band's mask (the definition), or a seeded run would change.
    p = Perception(PerceptionConfig(level_time_constant=0.0))
    c = p.config
    tone = (c.tone_hz - c.tone_halfwidth_hz, c.tone_hz + c.tone_halfwidth_hz)
    floor = 10.0 ** (c.level_floor_db / 10.0)
    rng = np.random.default_rng(3)
    previous = None
    for k in range(20):
        current = rng.normal(0, 10.0 ** rng.uniform(1, 4), (N, 2)).clip(-32768, 32767)
        current = current.astype(np.int16)
        p.update_audio(AudioChunk(k * 0.032, k, RATE, current))
        windows = current[None] if previous is None else np.stack(
            [np.concatenate([previous[N // 2 :], current[: N // 2]]), current]
        )
        previous = current
        freqs, power = power_spectrum(windows, RATE)
        masks = (
            band_mask(freqs, tone),
            band_mask(freqs, c.whistle_band_hz),
            band_mask(freqs, c.broadband_hz, exclude=(tone, c.whistle_band_hz)),
        )
        sums = np.stack([power[:, m].sum(axis=1) for m in masks], axis=1).mean(axis=0)
        o = p.observation()
        for level, (left, right) in zip((o.tone, o.whistle, o.broadband), sums, strict=True):
            assert level.left_db == 10.0 * math.log10(max(float(left), floor))
            assert level.right_db == 10.0 * math.log10(max(float(right), floor))


def test_tone_level_and_direction_follow_the_ears() -> None:
    p = Perception(PerceptionConfig(level_time_constant=0.0))
    rng = np.random.default_rng(1)
    p.update_audio(chunk(sine(2000, 4000) + rng.normal(0, 40, N), sine(2000, 1000)))
    o = p.observation()
    assert o.tone.left_db == pytest.approx(db(4000), abs=0.3)
    assert o.tone.right_db == pytest.approx(db(1000), abs=0.5)
    assert o.tone.direction == pytest.approx(3 / 5, abs=0.02)  # louder on the left: positive
    assert o.whistle.left_db < o.tone.left_db - 30


def test_whistle_is_measured_apart_from_the_tone() -> None:
    p = Perception(PerceptionConfig(level_time_constant=0.0))
    p.update_audio(chunk(sine(2000, 1000) + sine(3200, 500), sine(2000, 1000) + sine(3200, 2000)))
    o = p.observation()
    assert o.tone.direction == pytest.approx(0.0, abs=0.02)
    assert o.whistle.right_db == pytest.approx(db(2000), abs=0.5)
    assert o.whistle.direction < -0.5
    assert o.broadband.left_db < o.whistle.left_db - 20  # the narrow bands are not "broadband"


def test_the_configured_tone_is_the_one_measured() -> None:
    p = Perception(PerceptionConfig(tone_hz=1000.0, level_time_constant=0.0))
    p.update_audio(chunk(sine(2000, 8000), sine(2000, 8000)))
    quiet = p.observation().tone.left_db
    p = Perception(PerceptionConfig(tone_hz=1000.0, level_time_constant=0.0))
    for i in range(3):
        p.update_audio(chunk(sine(1000, 8000, i * N), sine(1000, 8000, i * N)))
    assert p.observation().tone.left_db == pytest.approx(db(8000), abs=0.3)
    assert quiet < db(8000) - 30


def test_levels_are_smoothed_over_the_configured_time() -> None:
    p = Perception(PerceptionConfig(level_time_constant=0.1))
    p.update_audio(chunk(np.zeros(N), np.zeros(N)))
    steps = []
    for i in range(8):
        p.update_audio(chunk(sine(2000, 8000, i * N), sine(2000, 8000, i * N), t=0.032 * i))
        steps.append(p.observation().tone.left_db)
    assert steps == sorted(steps)  # rises towards the new level...
    assert steps[0] < db(8000) - 3 and steps[-1] == pytest.approx(db(8000), abs=0.6)


def test_a_clap_is_detected_located_and_held_briefly() -> None:
    rng = np.random.default_rng(7)
    p = Perception()
    t = 0.0
    for _ in range(40):  # a second of room noise and the speaker's tone
        t += 0.032
        p.update_audio(chunk(rng.normal(0, 40, N) + sine(2000, 800), rng.normal(0, 40, N), t))
        assert not p.observation().clap
    burst = clap(np.random.default_rng(3), 9000.0)[:N]
    t += 0.032
    p.update_audio(chunk(rng.normal(0, 40, N) + 0.3 * burst, rng.normal(0, 40, N) + burst, t))
    o = p.observation()
    assert o.clap and o.clap_direction < -0.3  # louder on the right
    t += 0.2
    p.update_audio(chunk(rng.normal(0, 40, N), rng.normal(0, 40, N), t))
    assert p.observation().clap  # still held
    t += 0.2
    p.update_audio(chunk(rng.normal(0, 40, N), rng.normal(0, 40, N), t))
    assert not p.observation().clap and p.observation().clap_direction == 0.0


def test_a_whistle_or_the_tone_starting_is_not_a_clap() -> None:
    rng = np.random.default_rng(2)
    p = Perception()
    for i in range(30):
        p.update_audio(chunk(rng.normal(0, 40, N), rng.normal(0, 40, N), 0.032 * i))
    onset = np.minimum(np.arange(10 * N) / (0.02 * RATE), 1.0)  # 20 ms soft start, like a whistle
    for i in range(30, 40):
        ramp = onset[(i - 30) * N : (i - 29) * N]
        loud = ramp * (sine(3100, 6000, i * N) + sine(2000, 6000, i * N))
        p.update_audio(chunk(loud + rng.normal(0, 40, N), loud, 0.032 * i))
        assert not p.observation().clap


@pytest.mark.parametrize(
    "samples",
    [np.zeros((512, 2), np.float32), np.zeros((512,), np.int16), np.zeros((512, 3), np.int16)],
)
def test_bad_audio_raises_and_keeps_the_levels(samples: np.ndarray) -> None:
    p = Perception()
    p.update_audio(chunk(sine(2000, 3000), sine(2000, 3000)))
    before = p.observation()
    with pytest.raises(PerceptionError):
        p.update_audio(AudioChunk(1.0, 1, RATE, samples))
    assert same(p.observation(), before)


# ---------------------------------------------------------------------------- body sensors


def test_touch_follows_sonys_hysteresis() -> None:
    pad = ers7.device("backSensorM")  # on at 14, off below 10
    p = Perception()
    readings = [0, 12, 14, 12, 10, 9, 13, 14]
    expected = [False, False, True, True, True, False, False, True]
    got = []
    for i, v in enumerate(readings):
        p.update_sensors(sensors(t=i * 0.032, backSensorM=v))
        got.append(p.observation().touch["backSensorM"])
    assert (pad.on_threshold, pad.off_threshold) == (14, 10)
    assert got == expected


def test_head_touch_uses_its_own_threshold() -> None:
    p = Perception()
    p.update_sensors(sensors(headSensor=8.9))
    assert not p.observation().touch["headSensor"]
    p.update_sensors(sensors(headSensor=9))
    assert p.observation().touch["headSensor"]
    assert not p.observation().back_pat  # the head is not the back


def test_back_pat_is_held_after_the_hand_leaves() -> None:
    p = Perception()
    p.update_sensors(sensors(t=1.0, backSensorF=30))
    assert p.observation().back_pat
    p.update_sensors(sensors(t=1.1, backSensorF=0))
    assert p.observation().back_pat and not p.observation().touch["backSensorF"]
    p.update_sensors(sensors(t=1.5, backSensorF=0))
    assert not p.observation().back_pat


def test_body_sensors_pass_through_in_si() -> None:
    p = Perception()
    p.update_sensors(sensors(t=3.0, headPan=0.3, neck=-0.2))
    o = p.observation()
    assert o.joints["headPan"] == 0.3 and o.joints["neck"] == -0.2
    assert list(o.joints) == list(ers7.URBI_JOINT_ORDER)
    assert o.distances == {"distanceNear": 0.3, "distance": 0.9, "distanceChest": 0.45}
    assert o.accel == {"accelX": 0.1, "accelY": 0.0, "accelZ": -9.8}
    assert o.buttons["pawLF"] and not o.buttons["chinSensor"]
    assert o.robot_time == 3.0 and o.sensors_age == 0.0


def test_a_frame_missing_a_device_keeps_its_last_value() -> None:
    p = Perception()
    p.update_sensors(sensors(t=0.0))
    partial = SensorFrame(0.032, 1, {"headPan": 0.5}, {}, {}, {"distance": 0.7}, (0.0, 0.0, -9.8))
    p.update_sensors(partial)
    o = p.observation()
    assert o.joints["headPan"] == 0.5 and o.joints["neck"] == 0.0
    assert o.distances["distance"] == 0.7 and o.distances["distanceNear"] == 0.3


def test_a_bad_sensor_frame_changes_nothing() -> None:
    p = Perception()
    p.update_sensors(sensors(t=1.0, backSensorF=30, headPan=0.2))
    before = p.observation()
    bad = sensors(t=2.0, backSensorF=0, headPan=-0.5)
    with pytest.raises(PerceptionError):
        p.update_sensors(SensorFrame(2.0, 1, bad.joints, bad.touch, {}, {}, (0.0, 9.8)))
    assert same(p.observation(), before)


def test_ages_say_how_stale_each_stream_is() -> None:
    p = Perception()
    p.update_sensors(sensors(t=10.0))
    p.update_camera(jpeg_frame(scene((104, 80), 20), t=9.9))
    p.update_audio(chunk(np.zeros(N), np.zeros(N), t=10.064))
    o = p.observation()
    assert o.robot_time == 10.064
    assert o.audio_age == 0.0
    assert o.camera_age == pytest.approx(0.164) and o.sensors_age == pytest.approx(0.064)


# ---------------------------------------------------------------------------- the vector


def full_observation() -> Observation:
    p = Perception()
    p.update_sensors(sensors(t=1.0, neck=-1.0, headTilt=-0.1, backSensorR=20))
    p.update_camera(jpeg_frame(pink_rows(30, 160), t=1.0))
    p.update_audio(chunk(sine(2000, 3000), sine(2000, 1500), t=1.0))
    return p.observation()


def test_vector_follows_fields_and_round_trips() -> None:
    o = full_observation()
    v = o.to_vector()
    assert v.dtype == np.float32 and v.shape == (len(Observation.FIELDS),)
    for i, name in enumerate(Observation.FIELDS):
        expected = float(o.get(name))
        assert (math.isnan(v[i]) and math.isnan(expected)) or v[i] == pytest.approx(expected)
    back = Observation.from_vector(o.to_vector(np.float64))
    assert same(back, o) and back.joints == o.joints and back.ball == o.ball
    with pytest.raises(ValueError):
        Observation.from_vector(v[:-1])
    with pytest.raises(KeyError):
        o.get("ball.colour")


def test_observation_is_frozen() -> None:
    o = full_observation()
    with pytest.raises(AttributeError):
        o.robot_time = 0.0  # type: ignore[misc]


def test_observation_md_documents_every_field_in_order() -> None:
    text = OBSERVATION_MD.read_text()
    assert f"version {Observation.VERSION}" in text.lower()
    rows = re.findall(r"^\|\s*(\d+)\s*\|\s*`([^`]+)`", text, flags=re.MULTILINE)
    documented = [name for _, name in rows]
    assert [int(i) for i, _ in rows] == list(range(len(rows)))
    assert tuple(documented) == Observation.FIELDS


# ---------------------------------------------------------------------------- on the emulator


def emulated(light: str = "bright", seed: int = 0, **room: float) -> World:
    """A quiet play room (no claps or whistles unless asked) with the motors on."""
    quiet = {"clap_interval": math.inf, "whistle_interval": math.inf, **room}
    w = World(seed=seed, light=light, config=RoomConfig(**quiet))
    for j in ers7.JOINTS:
        w.set_load(j.name, True)
    return w


def pose(w: World, robot: tuple[float, float, float], ball: tuple[float, float], **joints: float):
    """Put robot and ball down (ball in the robot's body frame, m) and move the head there."""
    w.place_robot(*robot)
    w.place_ball(*w.room.to_world(*ball))
    for name, value in joints.items():
        w.set_joint(name, value)
    for _ in range(200):
        w.step()


def look(w: World, p: Perception | None = None) -> Observation:
    p = p or Perception()
    t = w.time_ms / 1000
    joints = {n: w.joint(n) for n in ers7.URBI_JOINT_ORDER}
    p.update_sensors(SensorFrame(t, 0, joints, {}, {}, {}, (0.0, 0.0, -9.8)))
    p.update_camera(CameraFrame(t, 0, 208, 160, "jpeg", encode_jpeg(w.camera(), 80)))
    return p.observation()


def listen(w: World, p: Perception, seconds: float) -> list[Observation]:
    """Step the world 32 ms at a time, feeding each microphone buffer to ``p``."""
    out = []
    for _ in range(round(seconds / 0.032)):
        for _ in range(4):
            w.step()
        p.update_audio(AudioChunk(w.time_ms / 1000, 0, RATE, w.microphone()))
        out.append(p.observation())
    return out


AHEAD = RoomConfig().body_front  # the chest, body frame x


@pytest.mark.parametrize("distance", [0.25, 0.4, 0.7])
def test_dim_light_shows_fewer_pink_pixels_of_the_same_ball(distance: float) -> None:
    counts = {}
    for light in ("bright", "dim"):
        w = emulated(light)
        pose(w, (0.2, 0.6, 0.0), (AHEAD + distance, 0.0), neck=-0.3, headTilt=-0.2)
        counts[light] = look(w).ball
    assert counts["bright"].visible and counts["dim"].visible  # dim, but still seen
    assert counts["dim"].pink_pixels < 0.8 * counts["bright"].pink_pixels


def test_pink_pixels_grow_as_the_ball_comes_near() -> None:
    w = emulated()
    counts = []
    for distance in (0.9, 0.6, 0.4, 0.25):
        pose(w, (0.15, 0.6, 0.0), (AHEAD + distance, 0.0), headTilt=-0.2)
        counts.append(look(w).ball.pink_pixels)
    assert counts == sorted(counts) and counts[0] > 0


@pytest.mark.parametrize(("side", "sign"), [(0.15, -1), (-0.15, 1)])
def test_centroid_is_left_for_a_ball_on_the_left(side: float, sign: int) -> None:
    w = emulated()
    pose(w, (0.2, 0.6, 0.0), (AHEAD + 0.45, side), headTilt=-0.1)
    b = look(w).ball
    assert b.visible and sign * b.x > 0.2 and b.y > 0  # below the horizon: it is on the floor


@pytest.mark.parametrize("light", ["bright", "dim"])
def test_no_ball_is_seen_in_a_room_without_one_in_view(light: str) -> None:
    w = emulated(light, seed=4)
    rng = np.random.default_rng(4)
    for _ in range(8):
        heading = rng.uniform(-math.pi, math.pi)
        x, y = rng.uniform(0.3, 0.9, size=2)
        pose(w, (x, y, heading), (-0.3, 0.0), headPan=rng.uniform(-1, 1), neck=-0.3 * rng.random())
        b = look(w).ball
        assert not b.visible and b.pink_pixels <= 2


@pytest.mark.parametrize("light", ["bright", "dim"])
def test_check_ball_tells_a_held_ball_from_one_ahead(light: str) -> None:
    held = RoomConfig().capture_offset
    for ball_x, expected in ((held, True), (held + 0.08, False), (held + 0.3, False)):
        w = emulated(light)
        pose(w, (0.5, 0.6, 0.3), (ball_x, 0.0), neck=-1.0, headTilt=-0.1)
        b = look(w).ball
        assert b.head_down and b.between_forelimbs == expected, ball_x
    w = emulated(light)
    pose(w, (0.5, 0.6, 0.3), (held, 0.0), neck=-0.2)  # looking ahead it cannot tell
    assert not look(w).ball.head_down and not look(w).ball.between_forelimbs


def test_tone_direction_points_to_the_speaker_and_level_grows_near_it() -> None:
    sx, sy = RoomConfig().speaker_position
    w = emulated()
    p = Perception()
    w.place_robot(0.6, 0.6, math.atan2(sy - 0.6, sx - 0.6) - math.pi / 2)  # speaker on the left
    left = listen(w, p, 0.5)[-1].tone
    w.place_robot(0.6, 0.6, math.atan2(sy - 0.6, sx - 0.6) + math.pi / 2)  # on the right
    right = listen(w, p, 0.5)[-1].tone
    assert left.direction > 0.1 and right.direction < -0.1
    w.place_robot(1.0, 0.3, math.atan2(sy - 0.3, sx - 1.0))  # far, facing it
    far = listen(w, p, 0.5)[-1].tone
    w.place_robot(0.35, 0.85, math.atan2(sy - 0.85, sx - 0.35))  # near, facing it
    near = listen(w, p, 0.5)[-1].tone
    assert max(near.left_db, near.right_db) > max(far.left_db, far.right_db) + 6
    assert far.left_db > -60  # the tone is well above the room noise even far away


def test_the_experimenters_claps_are_detected_and_nothing_else_is() -> None:
    w = emulated(seed=11, clap_interval=2.5, whistle_interval=3.0)
    p = Perception()
    w.turn(30.0)  # turning in place: motor noise on the microphones too
    observations = listen(w, p, 20.0)
    heard = [o.robot_time for o in observations if o.clap]
    onsets = [o.robot_time for a, o in itertools.pairwise(observations) if o.clap and not a.clap]
    claps = [t / 1000 for t, name, _ in w.events if name == "clap" and t < w.time_ms - 200]
    whistles = [t / 1000 for t, name, _ in w.events if name == "whistle"]
    assert len(claps) >= 4 and whistles
    for t in claps:  # each clap is heard within 0.1 s
        assert any(t <= o <= t + 0.1 for o in heard), (t, heard)
    for o in onsets:  # and every detection belongs to a clap (up to three of them, 0.4 s apart)
        assert any(t <= o <= t + 1.3 for t in claps), (o, claps)


def test_a_whistle_raises_the_whistle_band_not_the_tone() -> None:
    w = emulated(seed=5, whistle_interval=1.5)
    p = Perception()
    observations = listen(w, p, 6.0)
    whistles = [t / 1000 for t, name, _ in w.events if name == "whistle"]
    assert whistles
    t0 = whistles[0]
    quiet = [o for o in observations if o.robot_time < t0]
    during = [o for o in observations if t0 + 0.15 <= o.robot_time <= t0 + 0.35]
    assert quiet and during
    whistle_rise = during[-1].whistle.left_db - quiet[-1].whistle.left_db
    tone_change = abs(during[-1].tone.left_db - quiet[-1].tone.left_db)
    assert whistle_rise > 15 and tone_change < 3
    assert not any(o.clap for o in observations)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pink_lower": (0, 0, 0, 0)},
        {"pink_lower": (200, 0, 0), "pink_upper": (100, 255, 255)},
        {"pink_upper": None},
        {"whistle_band_hz": (3000.0, 2000.0)},
        {"whistle_band_hz": 2000.0},
        {"broadband_hz": (1.0, 2.0, 3.0)},
        {"tone_hz": "1 kHz"},
        {"event_hold": -0.1},
        {"min_ball_pixels": None},
    ],
)
def test_bad_perception_configs_are_bad_arguments(kwargs) -> None:
    with pytest.raises(BadArgument) as info:
        PerceptionConfig(**kwargs)
    assert isinstance(info.value, ValueError)


def test_observation_lookups_and_vectors_give_typed_errors() -> None:
    o = full_observation()
    for name in ("ball.colour", "", ["ball.x"]):
        with pytest.raises(UnknownName, match=r"Observation\.FIELDS"):
            o.get(name)  # type: ignore[arg-type]
    for vector in (np.zeros(3), ["x"] * len(Observation.FIELDS), [{}], None):
        with pytest.raises(BadArgument):
            Observation.from_vector(vector)  # type: ignore[arg-type]


def test_the_split_modules_and_the_package_export_the_same_objects() -> None:
    import aibo_driver.perception as package
    from aibo_driver.perception import hearing, perceiver, vision

    for name in ("REFERENCE_PIXELS", "PerceptionError", "PinkBlob", "segment_pink"):
        assert getattr(perceiver, name) is getattr(vision, name) is getattr(package, name)
    for name in ("band_mask", "band_power", "power_spectrum"):
        assert getattr(perceiver, name) is getattr(hearing, name) is getattr(package, name)
