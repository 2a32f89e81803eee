"""Recording overhead at full ERS-7 rates, and replay speed in ``speed=max`` mode.

Rates: one camera frame, one sensor frame, one 512-frame stereo microphone chunk and one
observation vector per 32 ms work cycle (31.25/s each; the camera at 208x160 JPEG, then raw
YCbCr). The inputs are real frames of the lockstep emulator; the Recorder's write_* calls are
timed on them, restamped to cover 60 s of robot time, so the figures are the recorder's own cost
(JSON, base64, zstd, file writes), not the emulator's or perception's. CPU share = CPU seconds
per second of robot time (1.0 = one core). Each figure is the median of 3 runs.

Replay: a one-minute recording played with ``replay://...?speed=max``, advancing one cycle at a
time and draining ``audio()``, without and with ``observe()`` (perception) on every cycle.

    .venv/bin/python bench/bench_record.py
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aibo_driver import connect
from aibo_driver.recording.writer import Recorder
from protocols import ers7

CYCLE = ers7.TIMING.cycle
SECONDS = 60.0
RUNS = 3


def capture(url: str, cycles: int) -> list[tuple]:
    """``cycles`` cycles of (sensors, camera, audio chunks, observation) from a lockstep robot."""
    out = []
    with connect(url) as robot:
        robot.motors_on()
        robot.walk(0.1, 0.8)
        for _ in range(cycles):
            robot.advance(CYCLE)
            out.append((robot.sensors(), robot.camera(), list(robot.audio(0)), robot.observe()))
            robot.walk(0.1, 0.8)
    return out


def _at(item, t: float):
    return dataclasses.replace(item, robot_time=t)


def record_cost(robot, inputs: list[tuple], path: Path) -> tuple[float, float, float]:
    """(CPU seconds, wall seconds, bytes) to write SECONDS of robot time of ``inputs``."""
    rec = Recorder(robot, path, observations=False)
    t = rec.start_time
    cpu0, wall0 = time.process_time(), time.perf_counter()
    for i in range(round(SECONDS / CYCLE)):
        sensors, image, chunks, obs = inputs[i % len(inputs)]
        t += CYCLE
        rec.write_camera(_at(image, t))
        for chunk in chunks:
            rec.write_audio(_at(chunk, t))
        rec.write_sensors(_at(sensors, t))
        rec.write_observation(_at(obs, t))
    rec.close()
    return time.process_time() - cpu0, time.perf_counter() - wall0, path.stat().st_size


def replay_speed(path: Path, observe: bool) -> float:
    """Robot seconds played per wall second."""
    with connect(f"replay://{path}?speed=max") as replay:
        wall0 = time.perf_counter()
        while not replay.finished:
            replay.advance(CYCLE)
            list(replay.audio(timeout=0))  # a consumer reads the microphones too
            if observe:
                replay.observe()
        played = replay.time() - replay.start_time
        return played / (time.perf_counter() - wall0)


def main() -> None:
    print(f"recording {SECONDS:.0f} s of robot time at {1 / CYCLE:.2f} frames/s per stream")
    print(f"{'camera':<8} {'KiB/s':>8} {'CPU share':>10} {'wall per robot s':>17}")
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("jpeg", "YCbCr"):
            url = f"emulator://?lockstep=1&seed=1&camera={fmt}"
            inputs = capture(url, 200)
            with connect(url) as robot:
                runs = [
                    record_cost(robot, inputs, Path(tmp) / f"{fmt}{i}.mcap") for i in range(RUNS)
                ]
            cpu = statistics.median(r[0] for r in runs) / SECONDS
            wall = statistics.median(r[1] for r in runs) / SECONDS
            rate = statistics.median(r[2] for r in runs) / SECONDS / 1024
            print(f"{fmt:<8} {rate:8.0f} {cpu * 100:9.2f}% {wall * 1000:14.2f} ms")

        path = Path(tmp) / "minute.mcap"
        url = "emulator://?lockstep=1&seed=1"
        with connect(url) as robot:
            robot.motors_on()
            rec = Recorder(robot, path, url=url)
            rec.advance(SECONDS)
            rec.close()
        size = path.stat().st_size / 1e6
        print(f"replay of a {SECONDS:.0f} s JPEG recording ({size:.1f} MB), speed=max:")
        for observe in (False, True):
            speed = statistics.median(replay_speed(path, observe) for _ in range(RUNS))
            label = "with observe() every cycle" if observe else "streams only"
            print(f"  {label:<28} {speed:7.1f}x real time")


if __name__ == "__main__":
    main()
