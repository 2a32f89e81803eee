"""Throughput of protocols.urbi.UrbiDecoder on ERS-7-shaped URBI streams (one core).

Streams (built with protocols.urbi.encode, so the bytes are what the emulator sends):
  * small:  sensor replies only: every 32 ms, 18 joints + 7 touch/paw + 3 IR + 3 accel numbers
  * binary: 30 fps 208x160 JPEG BINs of 4-6 KB + a 2048-byte microphone BIN every 32 ms
  * mixed:  both interleaved in time order, as a robot streams them

Each stream is fed in TCP-sized chunks (1448 B segments and 64 KiB reads). Reported figures are
medians over repetitions: small replies per second, BIN payload MB/s (1 MB = 1e6 bytes), and
for the mixed stream the share of one core needed to keep up with the robot in real time.

    python bench/bench_urbi_decoder.py [--seconds 2] [--robot-seconds 10]
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import time
from pathlib import Path

try:
    from protocols.urbi import ImageMessage, NumberMessage, SoundMessage, UrbiDecoder, encode
except ModuleNotFoundError:  # run from a checkout without `pip install -e .`
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from protocols.urbi import ImageMessage, NumberMessage, SoundMessage, UrbiDecoder, encode

JOINTS = [f"leg{leg}{i}" for leg in ("LF", "LH", "RF", "RH") for i in (1, 2, 3)] + [
    "neck",
    "headTilt",
    "headPan",
    "tailTilt",
    "tailPan",
    "mouth",
]
TOUCH = ["headSensor", "backSensorF", "backSensorM", "backSensorR", "chinSensor", "pawLF", "pawRF"]
OTHER = ["distanceNearHead", "distanceFarHead", "distanceChest", "accelX", "accelY", "accelZ"]
SENSOR_PERIOD_MS = 32
FRAME_PERIOD_MS = 1000 / 30
CHUNK_SIZES = (1448, 65536)


def build_stream(robot_seconds: float, small: bool, binary: bool, seed: int = 7) -> bytes:
    """Messages of `robot_seconds` of robot time, in time order, as one byte string."""
    rng = random.Random(seed)
    events: list[tuple[float, int, bytes]] = []
    end_ms = robot_seconds * 1000
    t = 0.0
    while t < end_ms:
        ms = int(t)
        if small:
            for name in JOINTS + OTHER:
                msg = NumberMessage(ms, name, rng.uniform(-90, 90))
                events.append((t, 0, encode(msg)))
            for name in TOUCH:
                events.append((t, 0, encode(NumberMessage(ms, name, float(rng.random() < 0.1)))))
        if binary:
            audio = rng.randbytes(2048)
            events.append((t, 1, encode(SoundMessage(ms, "usound", "raw", 2, 16000, 16, 1, audio))))
        t += SENSOR_PERIOD_MS
    if binary:
        frame = 0
        while frame * FRAME_PERIOD_MS < end_ms:
            t = frame * FRAME_PERIOD_MS
            jpeg = b"\xff\xd8" + rng.randbytes(rng.randint(4000, 6000) - 4) + b"\xff\xd9"
            image = ImageMessage(int(t), "uimg", "jpeg", 208, 160, jpeg)
            events.append((t, 2, encode(image)))
            frame += 1
    events.sort(key=lambda event: (event[0], event[1]))
    return b"".join(wire for _, _, wire in events)


def decode_all(chunks: list[bytes]) -> tuple[int, int]:
    """Decode every chunk; return (small replies, BIN payload bytes)."""
    decoder = UrbiDecoder()
    small = payload = 0
    for chunk in chunks:
        decoder.feed(chunk)
        for message in decoder.messages():
            if isinstance(message, ImageMessage | SoundMessage):
                payload += len(message.data)
            else:
                small += 1
    if decoder.buffered:
        raise RuntimeError(f"{decoder.buffered} bytes left undecoded")
    return small, payload


def measure(stream: bytes, chunk: int, budget_s: float) -> tuple[float, int, int, int]:
    """(median seconds per decode, small count, payload bytes, repetitions)."""
    chunks = [stream[i : i + chunk] for i in range(0, len(stream), chunk)]
    times = []
    started = time.perf_counter()
    while len(times) < 5 or time.perf_counter() - started < budget_s:
        t0 = time.perf_counter()
        small, payload = decode_all(chunks)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), small, payload, len(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time budget per measurement")
    parser.add_argument("--robot-seconds", type=float, default=10.0, help="robot time per stream")
    args = parser.parse_args()

    streams = {
        "small": build_stream(args.robot_seconds, small=True, binary=False),
        "binary": build_stream(args.robot_seconds, small=False, binary=True),
        "mixed": build_stream(args.robot_seconds, small=True, binary=True),
    }
    print(f"URBI decoder bench: {args.robot_seconds:g} s of robot time per stream, medians")
    for name, stream in streams.items():
        for chunk in CHUNK_SIZES:
            elapsed, small, payload, reps = measure(stream, chunk, args.seconds)
            size_mb = len(stream) / 1e6
            line = f"  {name:6s} chunk {chunk:5d} B: {size_mb:5.2f} MB in {elapsed * 1e3:6.1f} ms"
            if small:
                line += f" | {small / elapsed:10,.0f} small replies/s"
            if payload:
                line += f" | {payload / elapsed / 1e6:7.1f} MB/s BIN payload"
            if name == "mixed":
                line += f" | {100 * elapsed / args.robot_seconds:4.1f}% of a core in real time"
            print(line + f"  ({reps} reps)")
    print("  (mixed: both rates are over the same decode time, replies and BINs together)")


if __name__ == "__main__":
    main()
