"""Perception cost per input, and the share of one core it takes at the ERS-7's rates.

Rates: camera 30 fps (208x160 JPEG at camera.jpegfactor 80, or raw YCbCr), microphones 31.25
chunks/s (512 stereo frames), sensors 31.25 frames/s, and one observation() per camera frame.
Inputs are the emulator's own frames and sound (a pink ball in view, the tone, room noise).
Wall time is the median per call; CPU time (all threads, OpenCV may use several) is the mean.

    .venv/bin/python bench/bench_perception.py
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aibo_driver.perception.perceiver import Perception
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame
from emulator.world.camera import encode_jpeg, to_ycbcr
from emulator.world.simulation import World
from protocols import ers7

CAMERA_FPS = ers7.CAMERA.fps
CHUNKS_PER_S = 1.0 / ers7.MICROPHONE.buffer_duration
SENSOR_FPS = 1.0 / ers7.TIMING.cycle
BUDGET = 0.03  # of one core


def measure(call: Callable[[int], object], n: int) -> tuple[float, float]:
    """(median wall seconds, mean CPU seconds) of ``call(i)`` over ``n`` calls after a warm-up."""
    for i in range(min(50, n)):
        call(i)
    walls = []
    cpu0 = time.process_time()
    for i in range(n):
        t0 = time.perf_counter()
        call(i)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls), (time.process_time() - cpu0) / n


def inputs(
    count: int,
) -> tuple[list[CameraFrame], list[CameraFrame], list[AudioChunk], SensorFrame]:
    world = World(seed=1)
    for j in ers7.JOINTS:
        world.set_load(j.name, True)
    world.place_robot(0.2, 0.6, 0.0)
    world.place_ball(0.75, 0.62)
    world.turn(60.0)  # the view and the sound change from frame to frame
    jpegs, raws, chunks = [], [], []
    for i in range(count):
        for _ in range(4):
            world.step()
        t = world.time_ms / 1000
        bgr = world.camera()
        jpegs.append(CameraFrame(t, i, 208, 160, "jpeg", encode_jpeg(bgr, 80)))
        raws.append(CameraFrame(t, i, 208, 160, "YCbCr", to_ycbcr(bgr)))
        chunks.append(AudioChunk(t, i, ers7.MICROPHONE.rate, world.microphone()))
    joints = {n: world.joint(n) for n in ers7.URBI_JOINT_ORDER}
    touch = dict.fromkeys(("headSensor", "backSensorF", "backSensorM", "backSensorR"), 3.0)
    buttons = dict.fromkeys(("pawLF", "pawRF", "pawLH", "pawRH", "chinSensor"), True)
    distances = {"distanceNear": 0.3, "distance": 0.9, "distanceChest": 0.4}
    sensors = SensorFrame(t, count, joints, touch, buttons, distances, (0.0, 0.0, -9.8))
    return jpegs, raws, chunks, sensors


def main() -> int:
    n = 1000
    jpegs, raws, chunks, sensors = inputs(200)
    p, d = Perception(), Perception()
    p.update_sensors(sensors)
    rows = {
        "JPEG decode only (CameraFrame.bgr)": (lambda i: jpegs[i % 200].bgr(), 0.0),
        "camera JPEG: decode + YCrCb + segment": (
            lambda i: p.update_camera(jpegs[i % 200]),
            CAMERA_FPS,
        ),
        "camera YCbCr: segment": (lambda i: p.update_camera(raws[i % 200]), 0.0),
        "audio chunk: 2 FFTs, bands, clap": (
            lambda i: p.update_audio(chunks[i % 200]),
            CHUNKS_PER_S,
        ),
        "sensor frame": (lambda i: p.update_sensors(sensors), SENSOR_FPS),
        "observation() + to_vector()": (lambda i: p.observation().to_vector(), CAMERA_FPS),
        # The Robot's feeder defers the decode to the first read of the ball: a brain that
        # reads it in one step out of eight (the experiment's) pays this instead of the above.
        "deferred JPEG + observation(), unread": (
            lambda i: (d.update_sensors(sensors), d.defer_camera(jpegs[i % 200]),
                       d.observation()),
            0.0,
        ),
    }
    size = statistics.median(len(f.data) for f in jpegs)
    print(f"perception on {n} calls each; 208x160 JPEG q80 median {size / 1000:.1f} kB")
    print(f"{'':40s} {'wall median':>12s} {'CPU mean':>10s} {'rate/s':>7s} {'core':>7s}")
    share = share_raw = 0.0
    for name, (call, rate) in rows.items():
        wall, cpu = measure(call, n)
        used = max(wall, cpu) * rate
        share += used
        if name.startswith("camera YCbCr"):
            share_raw += max(wall, cpu) * CAMERA_FPS
        elif not name.startswith("camera JPEG"):
            share_raw += used
        shown = f"{100 * used:6.2f}%" if rate else ""
        rate_s = f"{rate:g}" if rate else ""
        print(f"{name:40s} {wall * 1e6:9.1f} us {cpu * 1e6:7.1f} us {rate_s:>7s} {shown:>7s}")
    print(f"share of one core, JPEG camera:  {100 * share:.2f}% (budget {100 * BUDGET:.0f}%)")
    print(f"share of one core, YCbCr camera: {100 * share_raw:.2f}%")
    return 0 if share < BUDGET else 1


if __name__ == "__main__":
    sys.exit(main())
