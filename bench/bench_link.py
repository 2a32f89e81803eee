"""Aibo Link figures measured side by side with bare pyzmq on the same payloads, in one run.

Every publisher and server runs in its own process (as ``aibo serve`` would), the consumer in
this one, so the two sides do not share a GIL. The camera payloads are real emulator frames
(208x160 JPEG, and raw YCbCr): the Link's source is a robot whose camera replays them
(``FrameSource``), served by ``LinkServer`` and read by ``link://``; the baseline sends the same
bytes (behind an 8-byte timestamp) on a plain PUB to a plain SUB.

Figures (bare and Link windows interleaved, so that load changes hit both alike):
* camera throughput: the source sends 1000..16000 frames/s (the same pacing code on both
  sides; both publishers with a 64-frame send queue); frames per second that *arrive* at the
  consumer (bare: its recv loop; Link: the client's receiver thread; best of ``--runs``
  windows), and the highest rate at which >= 95 % arrive. The Link client also reports the
  frames it *decoded*: only the newest of each batch goes into its latest-frame slot (skipping
  the rest is the point of latest wins). (An unpaced source would measure how a spinning
  publisher starves its own ZeroMQ I/O thread of CPU, not the Link.)
* camera age at 30 fps: from the frame's creation at the source to the consumer holding it
  (Link: ``wait_camera()`` returns; bare: ``recv()`` returns), on the shared monotonic clock,
  for an idle consumer and for one that thinks 50 ms (pure Python) per frame;
* command round trip: ``LinkRobot.ping()`` (answered by the server's I/O thread) and
  ``set_led`` (run on a lockstep emulated ERS-7 by the server's I/O thread), against a plain
  DEALER/ROUTER echo of a request of the same size.

Goals: Link throughput >= 0.5 x bare, Link round trip <= 2 x bare.

``--only flood`` measures something else: a server under a flood of ``--hellos`` HELLOs with
distinct client ids from one raw peer (issue 17), served from its own process with its default
limits but ``client_timeout`` = ``--idle``: its RSS and the median ``ping`` round trip of a
``link://`` client that stays connected, before the flood, right after it and after ``--idle``
+ 1 s (the flood's ids quiet by then), and how many hellos were welcomed or refused.

    python bench/bench_link.py [--seconds 2] [--runs 3] [--pings 1000] [--only camera|rtt|flood]
                               [--robot-nice 10] [--hellos 50000] [--idle 30]
"""

from __future__ import annotations

import argparse
import inspect
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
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
#: Offered camera rates (frames/s) per payload for the throughput sweep.
RATES = {"jpeg": (1000, 2000, 4000, 8000, 16000), "YCbCr": (500, 1000, 2000, 4000, 8000)}


# ---------------------------------------------------------------------------- the source robot


class FrameSource:
    """A robot whose only stream is a camera replaying captured frames, ``fps`` per second
    (0: paused). Each frame's robot time is the monotonic clock at its creation (one clock for
    every process on this machine), so consumers can age it."""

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

    def wait_camera(self, timeout: float = 1.0) -> CameraFrame | None:
        if not self.fps:  # paused
            time.sleep(min(timeout, 0.05))
            self._next = time.monotonic()
            return None
        self._next = max(self._next + 1.0 / self.fps, time.monotonic() - 0.1)  # no long bursts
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


def child(role: str, payload: str) -> None:
    """Run one publisher/server until stdin closes; print its address first. Camera children
    send ``fps`` frames per second as the lines ``fps N`` on stdin say (0, the start: paused),
    so that the side not being measured does not use the CPU."""
    ctx = zmq.Context()
    if role == "link-flood":
        source = FrameSource([b""], "jpeg", 0.0)  # paused: only the control side runs
    if role.endswith("camera"):
        frames = Path(payload).read_bytes().split(b"\0FRAME\0")
        source = FrameSource(frames, Path(payload).stem, 0.0)  # capture_frames names the file

        def listen() -> None:
            for line in sys.stdin:
                source.fps = float(line.split()[1])
            source.fps = -1.0  # stdin closed: stop

        threading.Thread(target=listen, daemon=True).start()
    if role == "link-camera":
        from aibo_driver.link.server import LinkServer

        with LinkServer(source, "tcp://127.0.0.1:0") as server:
            print(server.url, flush=True)
            while source.fps >= 0:
                time.sleep(0.1)
        return
    if role == "link-flood":  # payload: the client timeout (s)
        from aibo_driver.link.server import LinkServer

        kwargs = {"client_timeout": float(payload)}
        with LinkServer(source, "tcp://127.0.0.1:0", **kwargs) as server:
            print(server.url, flush=True)
            sys.stdin.read()
        return
    if role == "bare-camera":
        sock = ctx.socket(zmq.PUB)
        sock.linger = 0
        sock.sndhwm = 64  # as the Link's camera socket
        print(sock.bind_to_random_port("tcp://127.0.0.1"), flush=True)
        while source.fps >= 0:
            frame = source.wait_camera(0.05)  # the same pacing as the Link's source
            if frame is not None:
                sock.send(STAMP.pack(frame.robot_time) + frame.data, copy=False)
        return
    if role == "emulator":  # the robot, in a process of its own as a real robot would be
        import os

        from emulator import Emulator

        os.nice(int(payload or 0))  # see round_trips()

        with Emulator(seed=0, lockstep=True) as emu:
            print(emu.port, flush=True)
            sys.stdin.read()
        return
    if role == "link-urbi":
        from aibo_driver.link.server import LinkServer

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


class Child:
    def __init__(self, role: str, payload: str = "", stderr=None):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--child", role, payload],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=stderr,
            text=True,
        )
        self.address = self.proc.stdout.readline().strip()

    def rate(self, fps: float) -> None:
        """Camera children: send ``fps`` frames per second from now on (0: pause)."""
        self.proc.stdin.write(f"fps {fps}\n")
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
    """A plain SUB on a bare-camera child."""

    def __init__(self, ctx, payload: str) -> None:
        self.child = Child("bare-camera", payload)
        self.sub = ctx.socket(zmq.SUB)
        self.sub.linger = 0
        self.sub.rcvhwm = 64  # the same queues as the Link's camera sockets
        self.sub.subscribe(b"")
        self.sub.connect(f"tcp://127.0.0.1:{self.child.address}")
        time.sleep(0.3)  # the slow joiner

    def _drain(self, quiet: float = 0.0) -> None:
        """Forget what is queued (with ``quiet``: until nothing came for that long, which
        only ends while the source is paused)."""
        while self.sub.poll(int(quiet * 1000)):
            self.sub.recv(copy=False)

    def arrivals(self, fps: float, seconds: float) -> float:
        """Frames per second that arrive while the source sends ``fps``."""
        self._drain(quiet=0.05)  # the backlog of earlier windows
        self.child.rate(fps)
        warm = time.monotonic() + 0.3
        while time.monotonic() < warm:  # receive all along, as the Link client's thread does
            if self.sub.poll(10):
                self.sub.recv(copy=False)
        count, start = 0, time.monotonic()
        while time.monotonic() - start < seconds:
            if self.sub.poll(100):
                self.sub.recv(copy=False)
                count += 1
        rate = count / (time.monotonic() - start)
        self.child.rate(0)
        return rate

    def ages(self, seconds: float, work: float = 0.0) -> list[float]:
        """Frame ages (s) at 30 fps for a consumer that thinks ``work`` s per frame."""
        self._drain(quiet=0.05)
        self.child.rate(30)
        warm = time.monotonic() + 0.3
        while time.monotonic() < warm:
            if self.sub.poll(10):
                self.sub.recv(copy=False)
        out, start = [], time.monotonic()
        while time.monotonic() - start < seconds:
            if self.sub.poll(100):
                msg = self.sub.recv(copy=False)
                out.append(time.monotonic() - STAMP.unpack_from(msg.buffer)[0])
                busy(work)
        self.child.rate(0)
        return out

    def close(self) -> None:
        self.sub.close()
        self.child.close()


class LinkCamera:
    """A link:// client of a LinkServer child serving a FrameSource."""

    def __init__(self, payload: str) -> None:
        self.child = Child("link-camera", payload)
        self.robot = aibo_driver.connect(self.child.address)
        self.decoded = 0.0

    def arrivals(self, fps: float, seconds: float) -> float:
        """Frames per second that arrive at the client (``decoded``: into its camera slot)."""
        self.child.rate(fps)
        time.sleep(0.3)
        s0, start = self.robot.stats, time.monotonic()
        time.sleep(seconds)  # the receiver thread works; a consumer would read camera()
        s1, elapsed = self.robot.stats, time.monotonic() - start
        self.child.rate(0)
        self.decoded = (s1.camera_frames - s0.camera_frames) / elapsed
        return (s1.messages - s0.messages) / elapsed

    def ages(self, seconds: float, work: float = 0.0) -> list[float]:
        self.child.rate(30)
        time.sleep(0.3)
        out, start = [], time.monotonic()
        while time.monotonic() - start < seconds:
            frame = self.robot.camera() if work else self.robot.wait_camera(0.5)
            if frame is not None:
                out.append(time.monotonic() - frame.robot_time)
                busy(work)
        self.child.rate(0)
        return out

    def close(self) -> None:
        self.robot.close()
        self.child.close()


def round_trips(ctx, count: int, robot_nice: int = 10) -> dict[str, list[float]]:
    """Round trips, alternating call by call between a bare DEALER/ROUTER echo and the Link
    (so that both see the same machine), to an emulated ERS-7 in a process of its own served
    by a LinkServer in another: ``ping`` (answered by the server's I/O thread) and ``set_led``
    (run on the robot by its I/O thread; robot time advances one work cycle between calls,
    untimed, which keeps the robot's rate limiter, in robot time, from refusing them).

    A real robot handles a command on its own CPU; the emulated one shares this machine's cores,
    and on a busy 2-core machine its handling of the LED command (it wakes as the server sends)
    competes with the server's reply for a core. So the emulator runs at ``robot_nice`` (10:
    it yields to the Link's threads; 0: the same priority as everything else)."""
    size = len(pack(Request("0123456789abcdef", "0123456789abcdef", "ping", {}, 2.0)))
    request = b"\0" * size
    out: dict[str, list[float]] = {"bare": [], "ping": [], "set_led": []}
    with (
        Child("bare-echo") as echo,
        Child("emulator", str(robot_nice)) as emu,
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
            list(robot.audio(timeout=0))  # nobody listens here: keep the queue short
        sock.close()
    return out


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` (MB, from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def hello_flood(ctx, url: str, count: int) -> tuple[float, int, int]:
    """``count`` HELLOs with distinct client ids from one DEALER, as fast as the server takes
    them; waits for every answer. Returns the seconds it took, the welcomes and the refusals."""
    from protocols.link import Hello, Refused, Welcome, unpack

    sock = ctx.socket(zmq.DEALER)
    sock.linger = 0
    sock.connect(url.replace("link://", "tcp://"))
    answers: list[bytes] = []
    t0 = time.perf_counter()
    for i in range(count):
        sock.send(pack(Hello(f"flood{i:08d}", ""), seq=i + 1))
        while sock.poll(0):
            answers.append(sock.recv())
    while len(answers) < count and sock.poll(10_000):
        answers.append(sock.recv())
    took = time.perf_counter() - t0
    sock.close()
    bodies = [unpack(a).body for a in answers]
    welcomed = sum(isinstance(b, Welcome) for b in bodies)
    return took, welcomed, sum(isinstance(b, Refused) for b in bodies)


def flood_figures(ctx, args) -> None:
    """RSS and ping round trip of a server before a HELLO flood, after it and after the idle
    timeout (see the module docstring)."""
    from aibo_driver.link.server import LinkServer

    with tempfile.TemporaryFile("w+") as log:  # the server's log (WARNING and up: the default)
        with (
            Child("link-flood", str(args.idle), stderr=log) as server,
            aibo_driver.connect(server.address) as robot,
        ):
            pid = server.proc.pid

            def pings() -> str:
                times = []
                for _ in range(args.pings):
                    t0 = time.perf_counter()
                    robot.ping()
                    times.append(time.perf_counter() - t0)
                return f"ping median {ms(times):7.3f} ms  p90 {ms(times, 0.9):7.3f} ms"

            limit = inspect.signature(LinkServer).parameters.get("max_clients")  # of this tree
            print(
                f"HELLO flood: {args.hellos} distinct client ids, client timeout {args.idle:g} "
                f"s, max_clients {limit.default if limit else 'none'}"
            )
            time.sleep(1.0)  # the client's first heartbeats and subscriptions settle
            print(f"  before      RSS {rss_mb(pid):7.1f} MB  {pings()}")
            took, welcomed, refused = hello_flood(ctx, server.address, args.hellos)
            print(f"  flood       {took:.1f} s: {welcomed} welcomed, {refused} refused")
            print(f"  right after RSS {rss_mb(pid):7.1f} MB  {pings()}")
            time.sleep(args.idle + 1.0)
            print(f"  after idle  RSS {rss_mb(pid):7.1f} MB  {pings()}")
        log.seek(0)
        print(f"  the server logged {len(log.readlines())} lines")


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
    parser.add_argument(
        "--only",
        choices=("camera", "rtt", "flood"),
        help="measure only the camera, the round trips, or a server under a HELLO flood",
    )
    parser.add_argument("--hellos", type=int, default=50_000, help="HELLOs of the flood")
    parser.add_argument(
        "--idle", type=float, default=30.0, help="the flooded server's client timeout (s)"
    )
    parser.add_argument(
        "--robot-nice",
        type=int,
        default=10,
        help="niceness of the emulated robot's process in the round trips (0: none)",
    )
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return

    ctx = zmq.Context()
    if args.only == "flood":
        flood_figures(ctx, args)
        ctx.term()
        return
    head = f"{'bare':>9} {'link':>9} {'link/bare':>9} {'bare p90':>9} {'link p90':>9}"
    if args.only != "rtt":
        camera_figures(ctx, args, head)
    if args.only != "camera":
        print(f"{'command round trip (ms)':<38} {head}   (robot at nice {args.robot_nice})")
        rtt = round_trips(ctx, args.pings, args.robot_nice)
        print(row("ping (server I/O thread)", rtt["bare"], rtt["ping"]))
        print(row("set_led (served robot)", rtt["bare"], rtt["set_led"]))
    ctx.term()


def camera_figures(ctx, args, head: str) -> None:
    """Camera throughput and age, bare PUB/SUB against serve -> link://."""
    with tempfile.TemporaryDirectory() as tmp:
        payloads = capture_frames(Path(tmp))
        cameras = {
            fmt: (BareCamera(ctx, str(path)), LinkCamera(str(path)))
            for fmt, path in payloads.items()
        }
        sustained = {}
        print("camera throughput: frames/s arriving at the consumer (share of those sent)")
        for fmt, (bare, link) in cameras.items():
            size = statistics.median(len(f) for f in payloads[fmt].read_bytes().split(b"\0FRAME\0"))
            head_row = f"{'bare':>16} {'link':>16} {'link decoded':>13}"
            print(f"  {fmt} {size / 1000:.1f} KB   sent {head_row}")
            best = {"bare": 0.0, "link": 0.0}
            for fps in RATES[fmt]:
                got = {"bare": 0.0, "link": 0.0}
                decoded = 0.0
                for _ in range(args.runs):  # interleaved; the best window (load only slows down)
                    got["bare"] = max(got["bare"], bare.arrivals(fps, args.seconds))
                    got["link"] = max(got["link"], link.arrivals(fps, args.seconds))
                    decoded = max(decoded, link.decoded)
                cells = []
                for side, rate in got.items():
                    share = rate / fps
                    if share >= 0.95:
                        best[side] = max(best[side], fps)
                    cells.append(f"{rate:>9.0f} ({share:>4.0%})")
                print(f"  {'':<16}{fps:>7} {cells[0]:>16} {cells[1]:>16} {decoded:>13.0f}")
            sustained[fmt] = best
        for fmt, best in sustained.items():
            ratio = best["link"] / best["bare"] if best["bare"] else float("nan")
            print(
                f"  {fmt}: sustained (>= 95% arrive) bare {best['bare']:.0f}, link "
                f"{best['link']:.0f} frames/s: link/bare {ratio:.2f}"
            )
        for title, work in (
            ("camera age at 30 fps (ms)", 0.0),
            ("... consumer busy 50 ms/frame", 0.05),
        ):
            print(f"{title:<38} {head}")
            for fmt, (bare, link) in cameras.items():
                bare_ages, link_ages = [], []
                for _ in range(args.runs):  # interleaved, so that load changes hit both alike
                    bare_ages += bare.ages(args.seconds, work)
                    link_ages += link.ages(args.seconds, work)
                print(row(fmt, bare_ages, link_ages))
        for bare, link in cameras.values():
            bare.close()
            link.close()


if __name__ == "__main__":
    main()
