"""How fast the URBI emulator runs in lockstep with a client streaming everything.

One client on a loopback socket streams ``camera.val`` (208x160 JPEG at the default
jpegfactor) and ``micro.val`` in loops and polls ten sensors every 32 ms cycle, then advances
robot time one second at a time with ``emulator.advance(1000);``. Prints medians: robot seconds
per wall second (goal >= 30) and JPEG bytes per frame, and the CPU time the process spent per
robot second (steadier than wall time on a machine shared with other work).

    python bench/bench_emulator.py [--seconds 12] [--profile]

``--profile`` also runs the same script on the kernel without sockets under cProfile and prints
the top functions (the server's hot path, apart from rendering).

The experiment's own traffic can be replayed too, without sockets or the brain, so that the
emulator's side of a lockstep experiment is timed (and profiled) alone and reproducibly:

    python bench/bench_emulator.py --record TRACE [--minutes 2] [--seed 1] [--frames fetch]
    python bench/bench_emulator.py --replay TRACE [--repeats 3] [--profile]

``--record`` runs experiment 2 on the embedded lockstep emulator and writes what the kernel was
given, in order (connections, the driver's bytes, work cycles, finished advances), with a digest
of every byte it sent. ``--replay`` feeds that to a fresh kernel and prints the CPU per robot
second and the digest of what it sent, which must match the recording's: changes to the
emulator that keep its output identical keep the digest. With ``--profile`` it replays once more
under cProfile and prints the top functions by cumulative and by own time.

    python bench/bench_emulator.py --replay TRACE --socket [--repeats 3]

``--socket`` replays it into the experiment's own emulator child instead (``python -m
emulator.cli`` in lockstep, as ``emulator://?pipeline=1`` starts it) over a loopback socket, the
trace's bytes sent as the driver sent them and each advance's reply waited for, and prints the
child's CPU per robot second: in all (start-up and shutdown included, as the experiment counts
it) and while it served the traffic (the kernel, the asyncio server and the socket writes), and
the digest of what it sent, which must match the recording's too.
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import math
import os
import pickle
import pstats
import resource
import socket
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from bench_experiment import print_profile

from aibo_driver.urbi.embedded import EmulatorProcess
from emulator.options import EmulatorOptions
from emulator.urbi.kernel import Kernel
from emulator.urbi.server import Emulator
from emulator.world.simulation import World
from protocols.urbi import ImageMessage, SoundMessage, SystemMessage, UrbiDecoder
from protocols.urbi.script import ScriptParser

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


class _DigestLink(_NullLink):
    """A null link that hashes what it is sent."""

    def __init__(self, digest: Any) -> None:
        super().__init__()
        self.digest = digest

    def send(self, data: bytes) -> bool:
        self.digest.update(data)
        return super().send(data)


def record(path: str, minutes: float, seed: int, frames: str = "stream") -> None:
    """Run experiment 2 on the embedded lockstep emulator, logging what its kernel is given
    (``frames``: the driver's ``frames=`` option, stream or fetch)."""
    from brain.aibo.experiments import run_experiment  # only the recording needs the brain

    log: list[tuple[Any, ...]] = []
    digest = hashlib.sha256()
    kernel_init, connect, receive = Kernel.__init__, Kernel.connect, Kernel.receive
    cycle, request_advance = Kernel.cycle, Kernel.request_advance

    def init_(self: Kernel, world: World, **options: Any) -> None:
        log.append(("kernel", world.light, options))
        kernel_init(self, world, **options)

    def connect_(self: Kernel, link: Any) -> Any:
        send = link.send
        link.send = lambda data: (digest.update(data), send(data))[1]
        session = connect(self, link)
        log.append(("connect", session.number))
        return session

    def receive_(self: Kernel, session: Any, data: bytes) -> None:
        log.append(("rx", session.number, bytes(data)))
        receive(self, session, data)

    def cycle_(self: Kernel) -> None:
        log.append(("cycle",))
        cycle(self)

    def request_advance_(self: Kernel, ms: float, done: Any) -> None:
        def done_() -> None:
            log.append(("done",))
            done()

        request_advance(self, ms, done_)

    patches = {"__init__": init_, "connect": connect_, "receive": receive_, "cycle": cycle_,
               "request_advance": request_advance_}
    for name, fn in patches.items():
        setattr(Kernel, name, fn)
    try:
        with tempfile.TemporaryDirectory(prefix="bench-emu-") as out:
            url = f"emulator://?lockstep=1&seed={seed}&light=bright&frames={frames}"
            run_experiment("2", out, seed=seed, minutes=minutes, robot=url)
    finally:
        for name, fn in (("__init__", kernel_init), ("connect", connect), ("receive", receive),
                         ("cycle", cycle), ("request_advance", request_advance)):
            setattr(Kernel, name, fn)
    kernels = [e for e in log if e[0] == "kernel"]
    if len(kernels) != 1:
        raise SystemExit(f"expected one emulator kernel in the run, saw {len(kernels)}")
    with open(path, "wb") as f:
        pickle.dump({"seed": seed, "log": log, "digest": digest.hexdigest()}, f)
    cycles = sum(1 for e in log if e[0] == "cycle")
    print(f"recorded {cycles} cycles ({cycles * 0.032:.1f} robot s) to {path}; "
          f"output {digest.hexdigest()[:16]}")


def replay(trace: dict[str, Any], prof: cProfile.Profile | None = None) -> tuple[float, str]:
    """Feed a recording to a fresh kernel: (CPU s, sha256 of everything it sent)."""
    log = trace["log"]
    _, light, options = log[0]
    kernel = Kernel(World(seed=trace["seed"], light=light), **options)
    digest = hashlib.sha256()
    sessions = {}
    c0 = time.process_time()
    if prof is not None:
        prof.enable()
    for event in log[1:]:
        kind = event[0]
        if kind == "cycle":
            kernel.cycle()
        elif kind == "rx":
            kernel.receive(sessions[event[1]], event[2])
        elif kind == "done":
            kernel.advances.popleft()[1]()
        elif kind == "connect":
            sessions[event[1]] = kernel.connect(_DigestLink(digest))  # type: ignore[arg-type]
    if prof is not None:
        prof.disable()
    return time.process_time() - c0, digest.hexdigest()


SOCKET_TIMEOUT = 60.0  # s a socket replay waits for one reply
END_TAG = "benchEnd"  # the ping after the trace: its pong ends the child's output
_TAIL = 256  # bytes; longer than the pong line


def _child_cpu(pid: int) -> float:
    """CPU seconds (user + system) a live process has used so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _reaped_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def socket_replay(trace: dict[str, Any]) -> tuple[float, float, str]:
    """Feed a recording to the experiment's emulator child over a loopback socket: (the child's
    CPU s in all, of which while serving the trace, sha256 of everything it sent before the
    closing pong). Raises SystemExit for a trace the child cannot replay (not lockstep, or
    without the battery monitor, which the child always runs) or a reply that never comes."""
    log = trace["log"]
    _, light, options = log[0]
    if not options.get("lockstep") or not options.get("battery_monitor", True):
        raise SystemExit("--socket replays lockstep traces with the battery monitor on")
    reaped = _reaped_cpu()
    child = EmulatorProcess(EmulatorOptions(seed=trace["seed"], light=light, lockstep=True))
    digest, decoder = hashlib.sha256(), UrbiDecoder()
    tail = b""  # the last bytes received, not hashed yet: they may hold the closing pong
    advanced = done = 0
    sock: socket.socket | None = None
    serving = 0.0

    def receive(advances: float) -> None:
        """Read until ``advances`` advances have been answered or the closing pong arrives."""
        nonlocal tail, advanced
        assert sock is not None
        while advanced < advances:
            data = sock.recv(1 << 20)
            if not data:
                raise SystemExit("the emulator child closed the connection")
            tail += data
            digest.update(tail[:-_TAIL])
            tail = tail[-_TAIL:]
            decoder.feed(data)
            while (msg := decoder.next_message()) is not None:
                if isinstance(msg, SystemMessage) and msg.text.startswith("advanced "):
                    advanced += 1
                elif isinstance(msg, SystemMessage) and msg.tag == END_TAG:
                    return

    try:
        for event in log[1:]:
            kind = event[0]
            if kind == "connect":
                if sock is not None:
                    raise SystemExit("--socket replays one connection")
                sock = socket.create_connection(("127.0.0.1", child.port), SOCKET_TIMEOUT)
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                serving = _child_cpu(child.pid)
            elif kind == "rx":
                assert sock is not None
                sock.sendall(event[2])
            elif kind == "done":
                done += 1
                receive(done)
        if sock is None:
            raise SystemExit("the trace has no connection")
        sock.sendall(f"{END_TAG}: ping;\n".encode())
        receive(math.inf)  # returns at the pong, the last line
        serving = _child_cpu(child.pid) - serving
        pong = tail.rfind(f":{END_TAG}] ".encode())
        digest.update(tail[: tail.rfind(b"[", 0, pong)])
    except TimeoutError:
        raise SystemExit(f"no reply from the emulator child in {SOCKET_TIMEOUT:g} s") from None
    finally:
        if sock is not None:
            sock.close()
        child.stop()
    return _reaped_cpu() - reaped, serving, digest.hexdigest()


def socket_main(path: str, repeats: int) -> None:
    with open(path, "rb") as f:
        trace = pickle.load(f)  # our own recording
    robot_s = sum(1 for e in trace["log"] if e[0] == "cycle") * 0.032
    whole, serving, digests = [], [], set()
    for _ in range(repeats):
        cpu, served, digest = socket_replay(trace)
        whole.append(1000 * cpu / robot_s)
        serving.append(1000 * served / robot_s)
        digests.add(digest)
    same = digests == {trace["digest"]}
    verdict = "same as recorded" if same else "DIFFERS from the recording " + trace["digest"][:16]
    print(f"socket replay of {path}: {robot_s:.1f} robot s x {repeats}: emulator child CPU "
          f"median {statistics.median(whole):.1f} ms per robot s in all, "
          f"{statistics.median(serving):.1f} while serving (runs: "
          f"{', '.join(f'{w:.1f}/{v:.1f}' for w, v in zip(whole, serving, strict=True))}); "
          f"output {', '.join(d[:16] for d in sorted(digests))} ({verdict})")


def replay_main(path: str, repeats: int, profile_it: bool) -> None:
    with open(path, "rb") as f:
        trace = pickle.load(f)  # our own recording
    robot_s = sum(1 for e in trace["log"] if e[0] == "cycle") * 0.032
    cpus, digests = [], set()
    for _ in range(repeats):
        cpu, digest = replay(trace)
        cpus.append(cpu)
        digests.add(digest)
    same = digests == {trace["digest"]}
    verdict = "same as recorded" if same else "DIFFERS from the recording " + trace["digest"][:16]
    print(f"replay of {path}: {robot_s:.1f} robot s x {repeats}: CPU median "
          f"{1000 * statistics.median(cpus) / robot_s:.1f} ms per robot s "
          f"(min {1000 * min(cpus) / robot_s:.1f}); output "
          f"{', '.join(d[:16] for d in sorted(digests))} "
          f"({verdict})")
    if profile_it:
        prof = cProfile.Profile()  # one thread: its wall clock costs less than a CPU clock
        cpu, _ = replay(trace, prof)
        print(f"replayed under cProfile: {1000 * cpu / robot_s:.1f} ms CPU per robot s")
        print_profile(pstats.Stats(prof))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=12, help="robot seconds (default 12)")
    parser.add_argument("--seed", type=int, default=None, help="world seed (0; 1 to --record)")
    parser.add_argument("--profile", action="store_true", help="also profile the kernel")
    parser.add_argument("--record", metavar="TRACE", help="record experiment 2's emulator input")
    parser.add_argument("--minutes", type=float, default=2.0, help="robot minutes to --record")
    parser.add_argument("--frames", choices=("stream", "fetch"), default="stream",
                        help="--record with the driver's frames= option (default stream)")
    parser.add_argument("--replay", metavar="TRACE", help="replay a --record'ed trace")
    parser.add_argument("--repeats", type=int, default=3, help="replays (default 3)")
    parser.add_argument("--socket", action="store_true",
                        help="--replay into an emulator child over a socket")
    args = parser.parse_args()
    if args.record:
        record(args.record, args.minutes, 1 if args.seed is None else args.seed, args.frames)
        return
    if args.replay and args.socket:
        if args.profile:
            parser.error("--socket times the child: leave out --profile")
        socket_main(args.replay, args.repeats)
        return
    if args.replay:
        replay_main(args.replay, args.repeats, args.profile)
        return
    args.seed = args.seed or 0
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
