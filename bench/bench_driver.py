"""Driver cost and latency at ERS-7 full rates, against the emulator in real time.

The emulator runs in its own process (so its rendering is not counted) and streams what an
ERS-7 streams: 208x160 JPEG every work cycle (~31 fps), a sensor list every 32 ms and a 2048-byte
microphone buffer every 32 ms. The driver connects over loopback URBI as it would to a robot.

Figures:
* driver CPU as a share of one core: the CPU time of the driver's threads (reader,
  supervisor), and of the whole bench process, over the measuring window;
* camera frame age at the consumer, ``robot.time() - frame.robot_time``, for a consumer that
  takes every frame and for one that polls ``camera()`` at 10 Hz (latest wins); the robot clock
  is the driver's own estimate (pings plus the causal bound of the stream stamps);
* command round trip: ``robot.ping()`` while every stream runs.

Goals: < 5 % of a core, frame age median < 40 ms, RTT median < 1 ms.

    python bench/bench_driver.py [--seconds 10] [--pings 500]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import aibo_driver  # noqa: E402

EMULATOR = """
import sys
from emulator import Emulator
emu = Emulator(seed=0).start()
print(emu.port, flush=True)
sys.stdin.read()  # run until the bench closes our stdin
emu.stop()
"""
TICKS = os.sysconf("SC_CLK_TCK")


def thread_cpu() -> dict[str, float]:
    """CPU seconds (user + system) of each live Python thread, by thread name (Linux)."""
    out = {}
    for thread in threading.enumerate():
        try:
            stat = Path(f"/proc/self/task/{thread.native_id}/stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        out[thread.name] = (int(fields[11]) + int(fields[12])) / TICKS
    return out


def pct(values, q):
    return float(np.percentile(values, q)) if values else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="measuring window")
    parser.add_argument("--pings", type=int, default=500)
    args = parser.parse_args()

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    emu = subprocess.Popen(
        [sys.executable, "-c", EMULATOR], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        text=True, env=env,
    )  # fmt: skip
    try:
        port = int(emu.stdout.readline())
        with aibo_driver.connect(f"urbi://127.0.0.1:{port}") as robot:
            return run(robot, args)
    finally:
        emu.stdin.close()
        emu.wait(timeout=10)


def run(robot, args) -> int:
    time.sleep(1.0)  # warm up: clock samples, steady streams
    stats0 = robot.stats
    cpu0, threads0, wall0 = time.process_time(), thread_cpu(), time.monotonic()
    ages, since_arrival = [], []
    while time.monotonic() - wall0 < args.seconds:
        frame = robot.wait_camera(timeout=1.0)
        if frame is None:
            continue
        ages.append(robot.time() - frame.robot_time)
        since_arrival.append(time.monotonic() - frame.received)
    wall = time.monotonic() - wall0
    cpu, threads1 = time.process_time() - cpu0, thread_cpu()
    stats = robot.stats
    driver_cpu = sum(
        threads1[name] - threads0.get(name, 0.0) for name in threads1 if name.startswith("aibo-")
    )

    slow_ages = []
    end = time.monotonic() + min(3.0, args.seconds)
    while time.monotonic() < end:  # a slow consumer: looks every 100 ms
        time.sleep(0.1)
        frame = robot.camera()
        slow_ages.append(robot.time() - frame.robot_time)

    rtts = [robot.ping() for _ in range(args.pings)]

    fps = (stats.camera_frames - stats0.camera_frames) / wall
    sensor_hz = (stats.sensor_frames - stats0.sensor_frames) / wall
    audio_hz = (stats.audio_chunks - stats0.audio_chunks) / wall
    mbps = (stats.bytes_received - stats0.bytes_received) * 8 / wall / 1e6
    ms = 1000.0
    print(f"streams: camera {fps:.1f} fps, sensors {sensor_hz:.1f} Hz, audio {audio_hz:.1f} "
          f"chunks/s ({stats.audio_gaps} gaps), {mbps:.2f} Mbit/s, "
          f"{stats.protocol_errors} malformed")  # fmt: skip
    print(f"driver CPU: {driver_cpu / wall * 100:.2f} % of a core (driver threads); "
          f"whole process {cpu / wall * 100:.2f} %")  # fmt: skip
    print(f"frame age, every frame: median {pct(ages, 50) * ms:.1f} ms, "
          f"p99 {pct(ages, 99) * ms:.1f} ms (since arrival: median "
          f"{pct(since_arrival, 50) * ms:.2f} ms)")  # fmt: skip
    print(f"frame age, 10 Hz consumer (latest wins): median {pct(slow_ages, 50) * ms:.1f} ms, "
          f"p99 {pct(slow_ages, 99) * ms:.1f} ms")  # fmt: skip
    print(f"ping RTT: median {statistics.median(rtts) * ms:.3f} ms, "
          f"p99 {pct(rtts, 99) * ms:.3f} ms over {len(rtts)} pings")  # fmt: skip
    goals = [
        ("driver CPU < 5 % of a core", driver_cpu / wall < 0.05),
        ("frame age median < 40 ms", pct(ages, 50) < 0.040),
        ("RTT median < 1 ms", statistics.median(rtts) < 0.001),
    ]
    for name, ok in goals:
        print(f"goal {name}: {'met' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
