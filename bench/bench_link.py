"""Aibo Link figures measured side by side with bare pyzmq on the same payloads, in one run.

Every publisher and server runs in its own process (as ``aibo serve`` would), the consumer in
this one, so the two sides do not share a GIL. The camera payloads are real emulator frames
(208x160 JPEG, and raw YCbCr): the Link's source is a robot whose camera replays them
(``FrameSource``), served by ``LinkServer`` and read by ``link://``; the baseline sends the same
bytes (behind an 8-byte timestamp) on a plain PUB to a plain SUB.

Figures (bare and Link windows interleaved, so that load changes hit both alike):
* camera throughput, source unpaced, both publishers with a 64-frame send queue: frames per
  second that *arrive* at the consumer's socket (bare: its recv loop; Link: the client's
  receiver thread), and that are *decoded* (Link: the client decodes only the newest frame of
  each batch into its latest-frame slot; skipping the rest is the point of latest-wins);
* camera age at 30 fps: from the frame's creation at the source to the consumer holding it
  (Link: ``wait_camera()`` returns; bare: ``recv()`` returns), on the shared monotonic clock,
  for an idle consumer and for one that thinks 50 ms (pure Python) per frame;
* command round trip: ``LinkRobot.ping()`` (answered by the server's I/O thread) and
  ``set_led`` (run by the server's worker on a lockstep emulated ERS-7), against a plain
  DEALER/ROUTER echo of a request of the same size.

Goals: Link throughput >= 0.5 x bare, Link round trip <= 2 x bare.

    python bench/bench_link.py [--seconds 2] [--runs 3] [--pings 1000]
"""

from __future__ import annotations

import argparse
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zmq  # noqa: E402

import aibo_driver  # noqa: E402
from aibo_driver.clock import RobotClock  # noqa: E402
from aibo_driver.errors import Timeout  # noqa: E402
from aibo_driver.types import CameraFrame, LinkStats  # noqa: E402
from protocols.link import Request, pack  # noqa: E402

STAMP = struct.Struct("<d")


# ---------------------------------------------------------------------------- the source robot


class FrameSource:
    """A robot whose only stream is a camera replaying captured frames, ``fps`` per second
    (0: as fast as the server takes them). Each frame's robot time is the monotonic clock at
    its creation (one clock for every process on this machine), so consumers can age it."""

    lockstep = False
    connected = True
    estop_active = False
    command_expiry = 0.5
    url = "bench://camera"

    def __init__(self, frames: list[bytes], fmt: str, fps: float) -> None:
        self.frames, self.format, self.fps = frames, fmt, fps
        self.clock = RobotClock()
        self.stats = LinkStats(connected=True)
        self._n = 0
        self._latest: CameraFrame | None = None
        self._next = time.monotonic()

    def time(self) -> float:
        return time.monotonic()

    def wait_camera(self, timeout: float = 1.0) -> CameraFrame:
        if self.fps:
            self._next += 1.0 / self.fps
            time.sleep(max(0.0, self._next - time.monotonic()))
        self._n += 1
        data = self.frames[self._n % len(self.frames)]
        self._latest = CameraFrame(time.monotonic(), self._n, 208, 160, self.format, data)
        return self._latest

    def camera(self) -> CameraFrame | None:
        return self._latest

    def wait_sensors(self, timeout: float = 1.0) -> None:
        time.sleep(timeout)

    def sensors(self, timeout: float = 2.0):
        raise Timeout("sensors (this source has a camera only)", timeout, self.url)

    def audio(self, timeout: float = 1.0):
        time.sleep(timeout)
        return iter(())


# ---------------------------------------------------------------------------- child processes


def child(role: str, payload: str, fmt: str, fps: float) -> None:
    """Run one publisher/server until stdin closes; print its address first."""
    frames = Path(payload).read_bytes().split(b"\0FRAME\0") if role.endswith("camera") else []
    ctx = zmq.Context()
    if role == "link-camera":
        from aibo_driver.serve import LinkServer

        with LinkServer(FrameSource(frames, fmt, fps), "tcp://127.0.0.1:0") as server:
            print(server.url, flush=True)
            sys.stdin.read()
        return
    if role == "emulator":  # the robot, in a process of its own as a real robot would be
        from emulator import Emulator

        with Emulator(seed=0, lockstep=True) as emu:
            print(emu.port, flush=True)
            sys.stdin.read()
        return
    if role == "link-urbi":
        from aibo_driver.serve import LinkServer

        with (
            aibo_driver.connect(payload) as robot,
            LinkServer(robot, "tcp://127.0.0.1:0") as server,
        ):
            print(server.url, flush=True)
            sys.stdin.read()
        return
    if role == "bare-echo":
        sock = ctx.socket(zmq.ROUTER)
        sock.linger = 0
        print(sock.bind_to_random_port("tcp://127.0.0.1"), flush=True)
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        poller.register(sys.stdin, zmq.POLLIN)
        while True:
            events = dict(poller.poll())
            if sock in events:
                sock.send_multipart(sock.recv_multipart())
            if sys.stdin.fileno() in events:
                return
    if role == "bare-camera":
        sock = ctx.socket(zmq.PUB)
        sock.linger = 0
        sock.sndhwm = 64  # as the Link's camera socket
        print(sock.bind_to_random_port("tcp://127.0.0.1"), flush=True)
        sys.stdin.readline()  # "go": the subscriber has joined
        interval = 1.0 / fps if fps else 0.0
        next_send = time.monotonic()
        n = 0
        stdin = zmq.Poller()
        stdin.register(sys.stdin, zmq.POLLIN)
        while not (n % 64 == 0 and stdin.poll(0)):
            if interval:
                next_send += interval
                time.sleep(max(0.0, next_send - time.monotonic()))
            n += 1
            sock.send(STAMP.pack(time.monotonic()) + frames[n % len(frames)], copy=False)


class Child:
    def __init__(self, role: str, payload: str = "", fmt: str = "jpeg", fps: float = 0.0):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--child", role, payload, fmt, str(fps)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.address = self.proc.stdout.readline().strip()

    def say(self, text: str) -> None:
        self.proc.stdin.write(text)
        self.proc.stdin.flush()

    def close(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()

    def __enter__(self) -> Child:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------- measurements


def busy(seconds: float) -> None:
    """A brain thinking (pure Python, holding the GIL) for ``seconds``."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


class BareCamera:
    """A plain SUB on a bare-camera child (started before the first window)."""

    def __init__(self, ctx, payload: str, fmt: str, fps: float) -> None:
        self.child = Child("bare-camera", payload, fmt, fps)
        self.sub = ctx.socket(zmq.SUB)
        self.sub.linger = 0
        self.sub.rcvhwm = 64  # the same queues as the Link's camera sockets
        self.sub.subscribe(b"")
        self.sub.connect(f"tcp://127.0.0.1:{self.child.address}")
        time.sleep(0.3)  # the slow joiner
        self.child.say("go\n")
        self.sub.recv()

    def _age(self, msg) -> float:
        return time.monotonic() - STAMP.unpack_from(msg.buffer)[0]

    def drain(self) -> None:
        """Forget what queued while the other side was measured."""
        while self.sub.poll(0):
            self.sub.recv(copy=False)

    def throughput(self, seconds: float) -> dict[str, float]:
        self.drain()
        count, start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            if self.sub.poll(100):
                self.sub.recv(copy=False)
                count += 1
        rate = count / (time.monotonic() - start)
        return {"arrived": rate, "decoded": rate}

    def ages(self, seconds: float, work: float = 0.0) -> list[float]:
        self.drain()
        out, start = [], time.monotonic()
        while time.monotonic() - start < seconds:
            if self.sub.poll(100):
                out.append(self._age(self.sub.recv(copy=False)))
                busy(work)
        return out

    def close(self) -> None:
        self.sub.close()
        self.child.close()


class LinkCamera:
    """A link:// client of a LinkServer child serving a FrameSource."""

    def __init__(self, payload: str, fmt: str, fps: float) -> None:
        self.child = Child("link-camera", payload, fmt, fps)
        self.robot = aibo_driver.connect(self.child.address)
        self.robot.wait_camera(2.0)

    def throughput(self, seconds: float) -> dict[str, float]:
        s0, start = self.robot.stats, time.monotonic()
        time.sleep(seconds)  # the receiver thread works; the consumer reads camera() when it wants
        s1, elapsed = self.robot.stats, time.monotonic() - start
        return {
            "arrived": (s1.messages - s0.messages) / elapsed,  # camera frames into the client
            "decoded": (s1.camera_frames - s0.camera_frames) / elapsed,  # the newest of each batch
        }

    def ages(self, seconds: float, work: float = 0.0) -> list[float]:
        out, start = [], time.monotonic()
        while time.monotonic() - start < seconds:
            frame = self.robot.camera() if work else self.robot.wait_camera(0.5)
            if frame is not None:
                out.append(time.monotonic() - frame.robot_time)
                busy(work)
        return out

    def close(self) -> None:
        self.robot.close()
        self.child.close()


def round_trips(ctx, count: int) -> dict[str, list[float]]:
    """Round trips, alternating call by call between a bare DEALER/ROUTER echo and the Link
    (so that both see the same machine), to an emulated ERS-7 in a process of its own served
    by a LinkServer in another: ``ping`` (answered by the server's I/O thread) and ``set_led``
    (run by its worker on the robot; robot time advances one work cycle between calls,
    untimed, which keeps the robot's rate limiter, in robot time, from refusing them)."""
    size = len(pack(Request("0123456789abcdef", "0123456789abcdef", "ping", {}, 2.0)))
    request = b"\0" * size
    out: dict[str, list[float]] = {"bare": [], "ping": [], "set_led": []}
    with (
        Child("bare-echo") as echo,
        Child("emulator") as emu,
        Child("link-urbi", f"urbi://127.0.0.1:{emu.address}?lockstep=1") as server,
        aibo_driver.connect(server.address) as robot,
    ):
        robot.motors_on()
        sock = ctx.socket(zmq.DEALER)
        sock.linger = 0
        sock.connect(f"tcp://127.0.0.1:{echo.address}")
        calls = {
            "bare": lambda: (sock.send(request), sock.recv()),
            "ping": robot.ping,
            "set_led": lambda: robot.set_led("ledF1", 1.0),
        }
        for i in range(count + 50):
            for name, call in calls.items():
                t0 = time.perf_counter()
                call()
                if i >= 50:
                    out[name].append(time.perf_counter() - t0)
            robot.advance(0.032)
        sock.close()
    return out


def capture_frames(directory: Path) -> dict[str, Path]:
    """Real camera frames of the emulator, 30 of each format, written for the children."""
    out = {}
    with aibo_driver.connect("emulator://?lockstep=1&seed=1") as robot:
        for fmt in ("jpeg", "YCbCr"):
            robot.configure_camera(fmt, 0)
            frames = []
            while len(frames) < 30:
                robot.advance(0.032)
                frame = robot.camera()
                if frame is not None and frame.format == fmt:
                    frames.append(frame.data)
            path = directory / f"{fmt}.bin"
            path.write_bytes(b"\0FRAME\0".join(frames))
            out[fmt] = path
    return out


def ms(values: list[float], q: float = 0.5) -> float:
    """The q-quantile of ``values`` in milliseconds."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] * 1000


def row(label: str, bare: list[float], link: list[float]) -> str:
    b, k = ms(bare), ms(link)
    return (
        f"  {label:<36} {b:>9.3f} {k:>9.3f} {k / b:>9.2f} {ms(bare, 0.9):>9.3f} "
        f"{ms(link, 0.9):>9.3f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="per measuring window")
    parser.add_argument("--runs", type=int, default=3, help="windows per figure")
    parser.add_argument("--pings", type=int, default=1000, help="round trips of each kind")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        role, payload, fmt, fps = args.child
        child(role, payload, fmt, float(fps))
        return

    ctx = zmq.Context()
    head = f"{'bare':>9} {'link':>9} {'link/bare':>9} {'bare p90':>9} {'link p90':>9}"
    with tempfile.TemporaryDirectory() as tmp:
        payloads = capture_frames(Path(tmp))
        print(f"camera, source unpaced (frames/s){'':<6}{'bare':>9} {'link':>9} {'link/bare':>9}")
        for fmt, path in payloads.items():
            size = statistics.median(len(f) for f in path.read_bytes().split(b"\0FRAME\0"))
            bare, link = BareCamera(ctx, str(path), fmt, 0), LinkCamera(str(path), fmt, 0)
            got = {"bare": [], "link": []}
            for _ in range(args.runs):  # interleaved, so that load changes hit both alike
                got["bare"].append(bare.throughput(args.seconds))
                got["link"].append(link.throughput(args.seconds))
            bare.close()
            link.close()
            for kind in ("arrived", "decoded"):
                b = statistics.median(r[kind] for r in got["bare"])
                k = statistics.median(r[kind] for r in got["link"])
                label = f"{fmt} {size / 1000:.1f} KB, {kind}"
                print(f"  {label:<36} {b:>9.0f} {k:>9.0f} {k / b:>9.2f}")
        for title, work in (
            ("camera age at 30 fps (ms)", 0.0),
            ("... consumer busy 50 ms/frame", 0.05),
        ):
            print(f"{title:<38} {head}")
            for fmt, path in payloads.items():
                bare, link = BareCamera(ctx, str(path), fmt, 30.0), LinkCamera(str(path), fmt, 30.0)
                bare_ages, link_ages = [], []
                for _ in range(args.runs):
                    bare_ages += bare.ages(args.seconds, work)
                    link_ages += link.ages(args.seconds, work)
                bare.close()
                link.close()
                print(row(fmt, bare_ages, link_ages))
        print(f"{'command round trip (ms)':<38} {head}")
        rtt = round_trips(ctx, args.pings)
        print(row("ping (server I/O thread)", rtt["bare"], rtt["ping"]))
        print(row("set_led (worker, served robot)", rtt["bare"], rtt["set_led"]))
    ctx.term()


if __name__ == "__main__":
    main()
