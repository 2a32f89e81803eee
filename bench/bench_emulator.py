"""How fast the URBI emulator runs in lockstep with a client streaming everything.

One client on a loopback socket streams ``camera.val`` (208x160 JPEG at the default
jpegfactor) and ``micro.val`` in loops and polls ten sensors every 32 ms cycle, then advances
robot time one second at a time with ``emulator.advance(1000);``. Prints medians: robot seconds
per wall second (goal >= 30) and JPEG bytes per frame, and the CPU time the process spent per
robot second (steadier than wall time on a machine shared with other work).

    python bench/bench_emulator.py [--seconds 12] [--profile]

``--profile`` also runs the same script on the kernel without sockets under cProfile and prints
the top functions (the server's hot path, apart from rendering).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import socket
import statistics
import time

from emulator.kernel import Kernel
from emulator.server import Emulator
from emulator.world import World
from protocols.urbi import ImageMessage, SoundMessage, UrbiDecoder
from protocols.urbi_script import ScriptParser

SENSORS = (
    "accelX",
    "accelY",
    "accelZ",
    "distance",
    "distanceNear",
    "distanceChest",
    "pawLF",
    "headSensor",
    "backSensorM",
    "headPan",
)
SCRIPT = (
    "motor on;"
    "cam: loop {img: camera.val},"
    "snd: loop {mic: micro.val},"
    "sens: loop {" + " & ".join(f"s{i}: {name}.val" for i, name in enumerate(SENSORS)) + "},"
    "robot.walk(100000),"
).encode()


def stream(seconds: int, seed: int) -> tuple[list[float], list[float], list[int], int, float]:
    """Per-second wall and process CPU times, JPEG sizes, sound-buffer count, client decoding
    time (s)."""
    walls: list[float] = []
    cpus: list[float] = []
    decoding = 0.0
    jpeg_sizes: list[int] = []
    sounds = 0
    with Emulator(seed=seed, lockstep=True) as emu:
        sock = socket.create_connection(emu.address, timeout=60)
        decoder = UrbiDecoder()
        sock.sendall(SCRIPT)
        for second in range(seconds):
            t0, c0 = time.perf_counter(), time.process_time()
            sock.sendall(f"adv{second}: emulator.advance(1000);".encode())
            done = False
            while not done:
                data = sock.recv(1 << 18)
                t1 = time.perf_counter()
                decoder.feed(data)
                while (msg := decoder.next_message()) is not None:
                    if isinstance(msg, ImageMessage):
                        jpeg_sizes.append(len(msg.data))
                    elif isinstance(msg, SoundMessage):
                        sounds += 1
                    elif msg.tag == f"adv{second}":
                        done = True
                decoding += time.perf_counter() - t1
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        sock.close()
    return walls, cpus, jpeg_sizes, sounds, decoding


class _NullLink:
    """A link that accepts everything, for timing the kernel without sockets."""

    queue_limit = 1 << 20
    pending = 0

    def __init__(self) -> None:
        self.bytes = 0

    def send(self, data: bytes) -> bool:
        self.bytes += len(data)
        return True

    def close(self) -> None:
        pass


def profile(seconds: int, seed: int) -> None:
    kernel = Kernel(World(seed=seed), seed=seed, lockstep=True)
    session = kernel.connect(_NullLink())  # type: ignore[arg-type]
    kernel.receive(session, SCRIPT)
    assert isinstance(session.parser, ScriptParser)
    cycles = seconds * 1000 // 32
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    for _ in range(cycles):
        kernel.cycle()
    prof.disable()
    wall = time.perf_counter() - t0
    print(f"kernel without sockets, under cProfile: {cycles} cycles in {wall:.2f} s")
    pstats.Stats(prof).sort_stats("tottime").print_stats(18)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=12, help="robot seconds (default 12)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="also profile the kernel")
    args = parser.parse_args()
    walls, cpus, sizes, sounds, decoding = stream(args.seconds, args.seed)
    rates = [1.0 / w for w in walls]
    print(f"robot seconds: {args.seconds}, camera frames: {len(sizes)}, micro buffers: {sounds}")
    print(
        f"the client's decoding (same process, same GIL) took {decoding / sum(walls):.0%} "
        "of the wall time"
    )
    print(
        f"robot seconds per wall second (median of {len(rates)}): {statistics.median(rates):.1f}"
        f"  (min {min(rates):.1f}, max {max(rates):.1f}; goal >= 30)"
    )
    print(
        f"CPU per robot second, emulator and client threads (median): "
        f"{statistics.median(cpus) * 1000:.1f} ms (so at most {1 / statistics.median(cpus):.0f}x "
        "on one free core)"
    )
    print(f"JPEG bytes per 208x160 frame at jpegfactor 80 (median): {statistics.median(sizes):.0f}")
    if args.profile:
        profile(min(args.seconds, 5), args.seed)


if __name__ == "__main__":
    main()
