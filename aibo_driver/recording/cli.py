"""``aibo record URL OUT.mcap [--seconds S]``: record every stream of a robot to MCAP.

A lockstep robot (``emulator://?lockstep=1``) is advanced cycle by cycle as fast as the PC goes,
so ``--seconds`` (robot time) is required; any other robot is recorded in real time until
``--seconds`` of robot time have passed, or Ctrl-C / SIGTERM. The file is flushed every
``--flush-interval`` seconds, so even a recorder that is killed leaves a readable file.

Exit codes: 0 recorded, 1 the robot link failed, 2 bad usage (existing file, bad options).
Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

__all__ = ["add_parser", "main", "run"]


def _report(message: str) -> None:
    print(message, file=sys.stderr)


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "record",
        help="record every stream of a robot to an MCAP file (opens in Foxglove)",
        description="Record camera, sensors, microphones and observations of URL to OUT.mcap.",
    )
    _arguments(p)
    return p


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="robot URL (urbi://HOST, emulator://?lockstep=1, link://...)")
    p.add_argument("out", type=Path, help="the MCAP file to write")
    p.add_argument("--seconds", type=float, help="stop after this much robot time")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument(
        "--flush-interval", type=float, default=1.0, help="seconds between flushes (1.0)"
    )
    p.add_argument(
        "--no-observations", action="store_true", help="do not record observation vectors"
    )


def run(args: argparse.Namespace) -> int:
    from aibo_driver import AiboError, connect
    from aibo_driver.recording.writer import Recorder

    out: Path = args.out
    if out.exists() and not args.force:
        _report(f"aibo record: {out} exists; pass --force to overwrite it")
        return 2
    if args.seconds is not None and not (args.seconds > 0 and math.isfinite(args.seconds)):
        _report(f"aibo record: --seconds must be a finite number > 0, got {args.seconds}")
        return 2
    stop = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():  # SIGTERM ends it cleanly too
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        try:
            robot = connect(args.url)
        except AiboError as err:
            _report(f"aibo record: {err}")
            return 1
        with robot:
            if robot.lockstep and args.seconds is None:
                _report(
                    "aibo record: a lockstep robot records as fast as the PC goes; give --seconds"
                )
                return 2
            try:
                recorder = Recorder(
                    robot,
                    out,
                    url=args.url,
                    observations=not args.no_observations,
                    compression=args.compression,
                    flush_interval=args.flush_interval,
                )
            except (AiboError, OSError) as err:
                _report(f"aibo record: {err}")
                return 2
            try:
                _record(robot, recorder, args.seconds, stop)
            except KeyboardInterrupt:
                pass  # Ctrl-C is how a real-time recording normally ends
            except AiboError as err:
                _report(f"aibo record: stopped early: {err}")
                return 1
            finally:
                recorder.close()  # writes the summary, so the file is complete
                _summary(recorder, out)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _record(robot, recorder, seconds: float | None, stop: threading.Event) -> None:
    if robot.lockstep:  # whole milliseconds, as advance() counts them
        left = max(1, round(seconds * 1000))
        while left > 0 and not stop.is_set():
            step = min(1000, left)
            recorder.advance(step / 1000)
            left -= step
        return
    start = robot.time()
    recorder.start()
    while not stop.is_set():
        if seconds is not None and robot.time() - start >= seconds:
            return
        stop.wait(0.05)


def _summary(recorder, out: Path) -> None:
    s = recorder.stats
    span = max(s.last_time - s.start_time, 0.0)
    counts = ", ".join(f"{n} {topic}" for topic, n in sorted(s.messages.items()))
    rate = s.bytes_written / span / 1024 if span > 0 else 0.0
    _report(
        f"recorded {span:.1f} s of robot time to {out}: {counts or 'no messages'}; "
        f"{s.bytes_written / 1e6:.1f} MB ({rate:.0f} KiB per robot second); "
        f"{s.audio_gaps} audio chunks missing, {s.errors} errors"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m aibo_driver.recording.cli URL OUT.mcap ...`` (the same as ``aibo record``)."""
    import logging

    parser = argparse.ArgumentParser(prog="aibo record", description=__doc__.splitlines()[0])
    _arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    with contextlib.suppress(KeyboardInterrupt):
        return run(args)
    return 130


if __name__ == "__main__":
    sys.exit(main())
