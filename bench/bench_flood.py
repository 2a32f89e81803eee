"""One URBI connection floods the emulator with background jobs; does another keep its service?

An emulator runs in real time in its own process (``python -m emulator.cli``, as ``aibo
emulator`` would) on a loopback port. A driver (``urbi://``) connects and measures, for
``--seconds`` wall s, its camera rate (frames that arrive per wall s) and its ping round trip
(``robot.ping()`` every 20 ms: median and max). Then a raw socket sends ``--jobs`` background
jobs in one burst (half ``loop { ... },``, half ``every(32) { ... },``, each adding to a
variable), and the driver measures again. The flooder counts the ``!!! job limit`` lines it gets
back: the jobs past its cap (``max_jobs``, 1000 by default).

``--compare`` runs it twice, side by side: with the emulator's defaults (its job cap and its
per-connection step budget per work cycle) and with both lifted (``--max-jobs 1000000
--job-steps 1000000``: the kernel before issue 17). Acceptance (issue 17): under a 6000-job
flood, >= 29 fps camera and a round-trip median under 2 ms with the defaults.

    python bench/bench_flood.py [--jobs 6000] [--seconds 4] [--compare]
                                [--max-jobs N] [--job-steps N]

Bounded: loopback only, everything stops by itself (well under a minute with ``--compare``).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import aibo_driver  # noqa: E402
from aibo_driver.urbi.embedded import EmulatorProcess  # noqa: E402
from emulator.options import EmulatorOptions  # noqa: E402

log = logging.getLogger("bench_flood")
UNBOUNDED = 1_000_000


def flood_statements(jobs: int) -> bytes:
    """``jobs`` background statements: loops and everys, each adding to its own variable."""
    out = [b"flx = 0; fly = 0;\n"]
    for i in range(jobs):
        if i % 2:
            out.append(b"every(32) { fly = fly + 1 },\n")
        else:
            out.append(b"loop { flx = flx + 1 },\n")
    return b"".join(out)


class Flooder:
    """A raw URBI connection that floods and counts the job-limit errors it gets back."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.refused = 0
        self.errors = 0
        self._tail = b""
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while data := self.sock.recv(1 << 16):
                lines = (self._tail + data).split(b"\n")
                self._tail = lines.pop()
                for line in lines:
                    if b"!!!" in line:
                        self.errors += 1
                        self.refused += b"job limit" in line
        except OSError:
            pass

    def flood(self, jobs: int) -> None:
        self.sock.sendall(flood_statements(jobs))

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes the reader
        self._thread.join(timeout=2.0)
        self.sock.close()


def measure(robot, seconds: float) -> dict[str, float]:
    """Camera frames per wall s and ping round trips (ms) over ``seconds``."""
    first = robot.camera()
    seq0 = first.seq if first is not None else 0
    rtts: list[float] = []
    start = time.monotonic()
    while time.monotonic() - start < seconds:
        rtts.append(robot.ping(timeout=5.0) * 1000.0)
        time.sleep(0.02)
    elapsed = time.monotonic() - start
    last = robot.camera()
    frames = (last.seq - seq0) if last is not None else 0
    return {
        "fps": frames / elapsed,
        "rtt_median": statistics.median(rtts),
        "rtt_max": max(rtts),
        "pings": len(rtts),
    }


def run(jobs: int, seconds: float, max_jobs: int | None, job_steps: int | None) -> dict:
    extra = {}
    if max_jobs is not None:
        extra["max_jobs"] = max_jobs
        extra["max_jobs_total"] = max(max_jobs, 10000)
    if job_steps is not None:
        extra["job_steps"] = job_steps
    options = EmulatorOptions(seed=1, **extra)
    child = EmulatorProcess(options)
    try:
        with aibo_driver.connect(f"urbi://127.0.0.1:{child.port}") as robot:
            robot.wait_camera(timeout=5.0)
            quiet = measure(robot, seconds / 2)
            flooder = Flooder(child.port)
            try:
                t0 = time.monotonic()
                flooder.flood(jobs)
                time.sleep(1.0)  # the burst is parsed and its jobs are running
                flooded = measure(robot, seconds)
                flooded["flood_s"] = time.monotonic() - t0
            finally:
                refused, errors = flooder.refused, flooder.errors
                flooder.close()
    finally:
        child.stop()
    return {
        "options": options,
        "quiet": quiet,
        "flooded": flooded,
        "refused": refused,
        "errors": errors,
    }


def report(name: str, result: dict, jobs: int) -> str:
    q, f = result["quiet"], result["flooded"]
    return (
        f"{name}: quiet {q['fps']:.1f} fps, rtt median {q['rtt_median']:.2f} ms "
        f"(max {q['rtt_max']:.1f}); under {jobs} jobs {f['fps']:.1f} fps, rtt median "
        f"{f['rtt_median']:.2f} ms (max {f['rtt_max']:.1f}, {f['pings']} pings); flooder: "
        f"{result['refused']} refused at the job limit ({result['errors']} !!! lines)"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=6000, help="jobs the flooder starts")
    parser.add_argument("--seconds", type=float, default=4.0, help="measuring window (wall s)")
    parser.add_argument("--max-jobs", type=int, default=None, help="the emulator's max_jobs")
    parser.add_argument("--job-steps", type=int, default=None, help="the emulator's job_steps")
    parser.add_argument(
        "--compare", action="store_true", help="also run with the job cap and budget lifted"
    )
    args = parser.parse_args()
    if not 1 <= args.jobs <= 100_000 or not 0.5 <= args.seconds <= 20:
        parser.error("--jobs 1..100000 and --seconds 0.5..20")
    logging.basicConfig(level=logging.WARNING)
    result = run(args.jobs, args.seconds, args.max_jobs, args.job_steps)
    print(report("bounded" if args.max_jobs is None else "as given", result, args.jobs))
    if args.compare:
        lifted = run(args.jobs, args.seconds, UNBOUNDED, UNBOUNDED)
        print(report("lifted (no cap, no budget)", lifted, args.jobs))
    f = result["flooded"]
    ok = f["fps"] >= 29.0 and f["rtt_median"] < 2.0
    verdict = "met" if ok else "NOT met"
    print(f"acceptance (>= 29 fps, rtt median < 2 ms under the flood): {verdict}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
