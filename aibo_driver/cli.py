"""``aibo check URL`` and ``aibo status URL``: is this robot fit for the driver, and how is it?

Two subcommands in one module, each an ``add_*_parser(subparsers)`` / ``run_*(args) -> int``
pair (wired into the ``aibo`` command by ``aibo_cli``):

* ``check`` runs the conformance suite (``aibo_driver/conformance``, pytest) against the URL and
  prints one row per test: PASS, FAIL, ERROR or SKIP, with the reason of every non-pass.
* ``status`` connects, watches the streams for a few seconds and prints live sensors, camera
  rate and frame age, audio continuity and link figures (RTT, offset, bytes, errors).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

from aibo_driver.progress import Progress
from protocols.extras import MissingExtra

# Nothing heavy at the top: building the parser (and --help) must not wait for numpy or pytest;
# each command imports what it runs.

__all__ = ["add_check_parser", "add_status_parser", "run_check", "run_status"]

_DEFAULT_URL = "emulator://"
_SUITE = Path(__file__).resolve().parent / "conformance"


# ------------------------------------------------------------------------------------- check


def add_check_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "check",
        help="run the conformance suite against a robot and print a pass/fail table",
        description="Run aibo_driver/conformance against URL (the robot moves: give it room).",
    )
    p.add_argument("url", nargs="?", default=_DEFAULT_URL, help=f"robot URL ({_DEFAULT_URL})")
    p.add_argument("-k", dest="keyword", help="only tests matching this pytest -k expression")
    p.add_argument("-x", dest="exitfirst", action="store_true", help="stop at the first failure")
    p.add_argument("--suite", type=Path, default=_SUITE, help="conformance tests directory")
    return p


class _Collector:
    """A pytest plugin that keeps one row per test."""

    def __init__(self, progress: Progress | None = None) -> None:
        self.rows: list[tuple[str, str, float, str]] = []
        self._progress = progress
        self._total: int | None = None

    def pytest_collection_finish(self, session) -> None:
        self._total = len(session.items)
        if self._progress is not None:
            self._progress.set_total(self._total)

    def pytest_runtest_logfinish(self, nodeid, location) -> None:
        if self._progress is not None:
            bad = sum(1 for r in self.rows if r[1] in ("FAIL", "ERROR"))
            done = len({r[0] for r in self.rows})
            self._progress.update(done, f"{bad} failed" if bad else "")

    def pytest_runtest_logreport(self, report) -> None:
        if report.when == "call" or (report.when != "call" and not report.passed):
            if report.passed:
                outcome, note = "PASS", ""
            elif report.skipped:
                reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else ""
                outcome, note = "SKIP", str(reason).removeprefix("Skipped: ")
            elif report.when == "call":
                outcome, note = "FAIL", _first_line(report)
            else:
                outcome, note = "ERROR", _first_line(report)
            name = report.nodeid.split("::", 1)[-1]
            module = Path(report.nodeid.split("::", 1)[0]).stem.removeprefix("test_")
            self.rows.append((f"{module}: {name}", outcome, report.duration, note))

    def pytest_collectreport(self, report) -> None:
        if report.failed:
            self.rows.append((report.nodeid or "collection", "ERROR", 0.0, _first_line(report)))


def _first_line(report) -> str:
    crash = getattr(report.longrepr, "reprcrash", None)
    text = crash.message if crash is not None else str(report.longrepr)
    return text.strip().splitlines()[0][:100] if text.strip() else ""


def _suite_args(suite: Path, url: str) -> list[str]:
    """pytest's arguments for the conformance suite in ``suite`` against ``url``, wherever the
    suite is installed and whatever the current directory holds.

    No configuration file (``-c`` the null device) and the suite itself as rootdir and
    confcutdir: a pytest.ini, pyproject.toml or conftest.py of the user's directory (or of the
    project around a virtual environment) can neither change the run nor hide the suite's own
    conftest, which adds ``--robot``.
    """
    home = str(suite.resolve())
    return [home, "--robot", url, "-c", os.devnull, "--rootdir", home, "--confcutdir", home]


def run_check(args: argparse.Namespace) -> int:
    """``aibo check``: 0 if every test passed, 1 if one did not, 2 on a usage error (no suite,
    no test matching ``-k``, or pytest, the ``[check]`` extra, not installed)."""
    try:
        import pytest
    except ModuleNotFoundError:
        missing = MissingExtra("check", "pytest", "the conformance suite")
        print(f"aibo check: {missing}", file=sys.stderr)
        return 2
    suite = Path(args.suite)
    if not suite.is_dir():
        print(f"aibo check: no conformance suite at {suite} (use --suite)", file=sys.stderr)
        return 2
    argv = [*_suite_args(suite, args.url), "-p", "no:cacheprovider"]
    argv += ["-p", "no:terminal"]  # our table replaces pytest's report
    if args.keyword:
        argv += ["-k", args.keyword]
    if args.exitfirst:
        argv.append("-x")
    print(f"conformance of {args.url} ({suite})")
    t0 = time.monotonic()
    with Progress("check", None, unit="tests") as progress:
        collector = _Collector(progress)
        code = pytest.main(argv, plugins=[collector])
    rows = collector.rows
    width = max([len(r[0]) for r in rows] + [20])
    print(f"{'test':<{width}}  result  time")
    for name, outcome, duration, note in rows:
        extra = f"  {note}" if note else ""
        print(f"{name:<{width}}  {outcome:<6}  {duration:5.2f}s{extra}")
    counts = {k: sum(1 for r in rows if r[1] == k) for k in ("PASS", "FAIL", "ERROR", "SKIP")}
    print(
        f"{counts['PASS']} passed, {counts['FAIL']} failed, {counts['ERROR']} errors, "
        f"{counts['SKIP']} skipped in {time.monotonic() - t0:.1f} s"
    )
    if not rows:
        print("no tests ran (check -k)", file=sys.stderr)
        return 2
    return 0 if int(code) == 0 else 1


# ------------------------------------------------------------------------------------ status


def add_status_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "status",
        help="live sensors, camera rate and link figures of a robot",
        description="Connect to URL, watch its streams for a while and print what they say.",
    )
    p.add_argument("url", nargs="?", default=_DEFAULT_URL, help=f"robot URL ({_DEFAULT_URL})")
    p.add_argument("--seconds", type=float, default=3.0, help="how long to watch (robot time)")
    p.add_argument("--pings", type=int, default=20, help="pings for the round-trip figures")
    return p


def _percentile(values: list[float], q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q)) if values else float("nan")


def run_status(args: argparse.Namespace) -> int:
    from aibo_driver import AiboError, connect

    try:
        robot = connect(args.url)
    except AiboError as err:
        print(f"aibo status: {err}", file=sys.stderr)
        return 1
    with robot:
        rtts = [robot.ping() for _ in range(max(1, args.pings))]
        list(robot.audio(timeout=0))
        ages: list[float] = []
        t_robot0, t_pc0 = robot.time(), time.monotonic()
        cam0 = robot.stats.camera_frames
        while robot.time() - t_robot0 < args.seconds:
            if robot.lockstep:
                robot.advance(0.032)
                frame = robot.camera()
            else:
                frame = robot.wait_camera(timeout=1.0)
                if frame is None and time.monotonic() - t_pc0 > args.seconds + 2:
                    break
            if frame is not None:
                ages.append(robot.time() - frame.robot_time)
        span = max(robot.time() - t_robot0, 1e-9)
        chunks = list(robot.audio(timeout=0))
        stats = robot.stats
        sensors = robot.sensors()
        camera = robot.camera()
        _print_status(robot, stats, sensors, camera, chunks, rtts, ages, span, cam0)
    return 0


def _print_status(robot, stats, sensors, camera, chunks, rtts, ages, span, cam0) -> None:
    import numpy as np

    ms = 1000.0
    print(f"robot     {robot.url.text}  kernel id {stats.kernel_id or '?'}")
    first = stats.banner[0] if stats.banner else "?"  # a Tekkotsu robot's: its menu
    version = next((line for line in stats.banner if "Kernel version" in line), first)
    print(f"kernel    {version.strip()}")
    mode = "lockstep" if robot.lockstep else "real time"
    offset = robot.clock.offset  # None until a ping met the robot's clock (Tekkotsu: ~2 s in)
    print(
        f"clock     {mode}; robot time {robot.time():.3f} s; offset "
        f"{'?' if offset is None else f'{offset:+.3f} s'}; "
        f"RTT median {statistics.median(rtts) * ms:.2f} ms, p99 {_percentile(rtts, 99) * ms:.2f} ms"
    )
    if camera is not None:
        fps = (stats.camera_frames - cam0) / span
        median, p99 = _percentile(ages, 50) * ms, _percentile(ages, 99) * ms
        print(
            f"camera    {camera.format} {camera.width}x{camera.height}, "
            f"{len(camera.data)} B/frame, {fps:.1f} fps; "
            f"frame age median {median:.0f} ms, p99 {p99:.0f} ms"
        )
    else:
        print("camera    no frames")
    level = (
        np.sqrt(np.mean(np.concatenate([c.samples for c in chunks]).astype(float) ** 2))
        if chunks
        else 0.0
    )
    gaps = sum(c.gap for c in chunks)
    print(
        f"audio     {len(chunks) / span:.1f} chunks/s, {gaps} missing, RMS level {level:.0f}; "
        f"total gaps {stats.audio_gaps}, overflows {stats.audio_overflows}"
    )
    battery = "?" if sensors.battery is None else f"{sensors.battery * 100:.0f} %"
    print(f"sensors   seq {sensors.seq} at {sensors.robot_time:.3f} s; battery {battery}")
    joints = "  ".join(f"{k} {np.degrees(v):+.0f}" for k, v in sensors.joints.items())
    print(f"joints    (deg) {joints}")
    touch = "  ".join(f"{k} {v:.0f}" for k, v in sensors.touch.items())
    pressed = [k for k, v in sensors.buttons.items() if v] or ["none"]
    print(f"touch     {touch}; pressed: {', '.join(pressed)}")
    dist = "  ".join(f"{k} {v:.2f} m" for k, v in sensors.distances.items())
    accel = ", ".join(f"{a:+.2f}" for a in sensors.accel)
    print(f"range     {dist}; accel ({accel}) m/s^2")
    print(
        f"link      {stats.bytes_received / 1024:.0f} KiB in {stats.messages} messages; "
        f"{stats.protocol_errors} malformed, {stats.robot_errors} robot errors, "
        f"{stats.unsolicited} unsolicited, {stats.reconnects} reconnects"
        + (f"; last error: {stats.last_error}" if stats.last_error else "")
    )
