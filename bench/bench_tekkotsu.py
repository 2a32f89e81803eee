"""The rates of the emulator's Tekkotsu servers in real time, every stream at once.

Starts a :class:`~emulator.tekkotsu.TekkotsuEmulator` (real time, every server started), then
four client threads on loopback: WorldState (10031), RawCam over TCP and over UDP (10011, the
UDP one after ``connection request``) and the microphone (10070). Each decodes with
:mod:`protocols.tekkotsu` (and checks every JPEG) and counts what arrives per wall second after a
warm-up. Prints packets/s per stream (goals, issue 19: WorldState 31.25, RawCam >= 25 over TCP
and UDP, microphone 31.25), the JPEG size, and the process CPU per wall second.

    python bench/bench_tekkotsu.py [--seconds 10] [--repeats 3]
"""

from __future__ import annotations

import argparse
import socket
import statistics
import threading
import time

import cv2
import numpy as np

from emulator.tekkotsu import TekkotsuEmulator
from protocols.tekkotsu import (
    ImageDecoder,
    ImagePacket,
    MicDecoder,
    WorldStateDecoder,
    decode_datagram,
)
from protocols.tekkotsu.image import CONNECTION_REQUEST

HOST = "127.0.0.1"
WARMUP = 1.0


def _check(packet: ImagePacket) -> int:
    data = packet.channels[0].data
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if image is None or image.shape != (160, 208, 3):
        raise SystemExit(f"bad RawCam JPEG: {None if image is None else image.shape}")
    return len(data)


def _tcp(port: int, decoder, until: float, counts: dict, name: str, check=None) -> None:
    sock = socket.create_connection((HOST, port), timeout=5)
    start = time.monotonic() + WARMUP
    n, sizes = 0, []
    try:
        while (now := time.monotonic()) < until:
            data = sock.recv(1 << 16)
            if not data:
                break
            decoder.feed(data)
            for message in decoder.messages():
                if now >= start:
                    n += 1
                    if check is not None:
                        sizes.append(check(message))
    finally:
        sock.close()
    counts[name] = (n / (until - start), sizes)


def _udp(port: int, until: float, counts: dict) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(5)
    sock.sendto(CONNECTION_REQUEST, (HOST, port))
    start = time.monotonic() + WARMUP
    n, sizes = 0, []
    try:
        while time.monotonic() < until:
            packet = decode_datagram(sock.recv(1 << 16))
            if time.monotonic() >= start:
                n += 1
                sizes.append(_check(packet))
    finally:
        sock.close()
    counts["rawcam_udp"] = (n / (until - start), sizes)


def run_once(seconds: float) -> dict[str, float]:
    with TekkotsuEmulator(free_ports=True, autostart=True) as emu:
        until = time.monotonic() + WARMUP + seconds
        counts: dict = {}
        jobs = [
            (_tcp, (emu.port("world_state"), WorldStateDecoder(), until, counts, "world_state")),
            (_tcp, (emu.port("rawcam"), ImageDecoder(), until, counts, "rawcam_tcp", _check)),
            (_udp, (emu.port("rawcam"), until, counts)),
            (_tcp, (emu.port("microphone"), MicDecoder(), until, counts, "microphone")),
        ]
        cpu0 = time.process_time()
        threads = [threading.Thread(target=fn, args=args) for fn, args in jobs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        cpu = (time.process_time() - cpu0) / (WARMUP + seconds)
    out = {name: rate for name, (rate, _) in counts.items()}
    out["jpeg_bytes"] = statistics.median(counts["rawcam_tcp"][1])
    out["cpu_per_s"] = cpu
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = [run_once(args.seconds) for _ in range(args.repeats)]
    goals = {"world_state": 31.25, "rawcam_tcp": 25, "rawcam_udp": 25, "microphone": 31.25}
    for key in ("world_state", "rawcam_tcp", "rawcam_udp", "microphone"):
        values = [r[key] for r in runs]
        each = ", ".join(f"{v:.2f}" for v in values)
        print(f"{key:12s} {statistics.median(values):6.2f} /s (runs {each}; goal {goals[key]})")
    print(f"JPEG 208x160 {statistics.median(r['jpeg_bytes'] for r in runs):.0f} bytes (median)")
    print(
        f"CPU (emulator and the four clients, one process) "
        f"{statistics.median(r['cpu_per_s'] for r in runs) * 1000:.0f} ms per wall second"
    )


if __name__ == "__main__":
    main()
