"""``aibo record URL OUT.mcap [--seconds S]``: record every stream of a robot to MCAP.

A lockstep robot (``emulator://?lockstep=1``) is advanced cycle by cycle as fast as the PC goes,
so ``--seconds`` (robot time) is required; any other robot is recorded in real time until
``--seconds`` of robot time have passed, or Ctrl-C / SIGTERM. The file is flushed every
``--flush-interval`` seconds, so even a recorder that is killed leaves a readable file.

With ``--segment-seconds S`` and/or ``--segment-bytes SIZE`` OUT is a directory of segments
(``OUT/NAME_0000.mcap``, ...), each closed with its summary and index before the next opens, so
a killed recorder loses at most its open segment; ``replay://OUT`` plays them as one.
``aibo record --recover PATH`` rewrites a torn MCAP file (or every torn segment of a directory)
complete, keeping the torn original as ``PATH.torn``.

Exit codes: 0 recorded (or recovered), 1 the robot link failed, 2 bad usage (existing file, bad
options, not a recording). Errors are one line on stderr, never a traceback.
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
    p.add_argument(
        "url", nargs="?", help="robot URL (urbi://HOST, emulator://?lockstep=1, link://...)"
    )
    p.add_argument(
        "out", nargs="?", type=Path, help="the MCAP file (a directory, if segmented) to write"
    )
    p.add_argument("--seconds", type=float, help="stop after this much robot time")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    p.add_argument(
        "--flush-interval", type=float, default=1.0, help="seconds between flushes (1.0)"
    )
    p.add_argument(
        "--no-observations", action="store_true", help="do not record observation vectors"
    )
    p.add_argument(
        "--segment-seconds",
        type=float,
        metavar="S",
        help="segmented: a new segment every S seconds of robot time (OUT is a directory)",
    )
    p.add_argument(
        "--segment-bytes",
        metavar="SIZE",
        help="segmented: a new segment once one reaches SIZE bytes (100M, 512K, 1G)",
    )
    p.add_argument(
        "--recover",
        type=Path,
        metavar="PATH",
        help="rewrite the torn MCAP file PATH (or the torn segments in the directory PATH) "
        "complete, keeping the original as PATH.torn; no URL or OUT",
    )


def run(args: argparse.Namespace) -> int:
    from aibo_driver import AiboError, connect
    from aibo_driver.recording.segments import (
        SegmentPolicy,
        holds_recording,
        parse_size,
        remove_recording,
    )
    from aibo_driver.recording.writer import LogLines, Recorder

    if args.recover is not None:
        if args.url is not None or args.out is not None:
            _report("aibo record: --recover PATH takes no URL or OUT")
            return 2
        return _recover(args.recover)
    if args.url is None or args.out is None:
        _report("aibo record: give URL and OUT (or --recover PATH)")
        return 2
    out: Path = args.out
    segmented = args.segment_seconds is not None or args.segment_bytes is not None
    if segmented:
        try:
            segment_bytes = None if args.segment_bytes is None else parse_size(args.segment_bytes)
            SegmentPolicy(args.segment_seconds, segment_bytes)  # checked before connecting
        except AiboError as err:
            _report(f"aibo record: --segment-seconds/--segment-bytes: {err}")
            return 2
        if out.suffix == ".mcap" or (out.exists() and not out.is_dir()):
            _report(f"aibo record: a segmented recording is a directory, not the file {out}")
            return 2
        if holds_recording(out):
            if not args.force:
                _report(f"aibo record: {out} holds a recording; pass --force to overwrite it")
                return 2
            remove_recording(out)
    else:
        segment_bytes = None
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
                    segment_seconds=args.segment_seconds,
                    segment_bytes=segment_bytes,
                )
            except (AiboError, OSError) as err:
                _report(f"aibo record: {err}")
                return 2
            try:
                with LogLines(recorder):  # the driver's log lines, as foxglove.Log on /log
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


def _recover(path: Path) -> int:
    """``--recover PATH``: a torn file, or every torn segment of a directory, made complete."""
    from aibo_driver import AiboError
    from aibo_driver.recording.segments import list_segments, recover_in_place

    if not path.exists():
        _report(f"aibo record: no such file or directory: {path}")
        return 2
    try:
        files = list_segments(path) if path.is_dir() else [str(path)]
        for file in files:
            done = recover_in_place(file)
            if done is None:
                _report(f"{file}: complete, nothing to recover")
            else:
                _report(f"{file}: recovered {done[0]} messages (the torn original: {done[1]})")
    except AiboError as err:
        _report(f"aibo record: {err}")
        return 2
    return 0


def _record(robot, recorder, seconds: float | None, stop: threading.Event) -> None:
    from aibo_driver.progress import Progress

    with Progress("record", seconds) as progress:

        def show() -> None:
            s = recorder.stats
            progress.update(max(0.0, s.last_time - s.start_time),
                            f"{sum(s.messages.values())} messages, {s.bytes_written / 1e6:.1f} MB")

        if robot.lockstep:  # whole milliseconds, as advance() counts them
            left = max(1, round(seconds * 1000))
            while left > 0 and not stop.is_set():
                step = min(200, left)
                recorder.advance(step / 1000)
                left -= step
                show()
            return
        start = robot.time()
        recorder.start()
        while not stop.is_set():
            if seconds is not None and robot.time() - start >= seconds:
                return
            stop.wait(0.05)
            show()


def _summary(recorder, out: Path) -> None:
    s = recorder.stats
    span = max(s.last_time - s.start_time, 0.0)
    counts = ", ".join(f"{n} {topic}" for topic, n in sorted(s.messages.items()))
    rate = s.bytes_written / span / 1024 if span > 0 else 0.0
    where = f"{len(recorder.segments)} segments in {out}" if recorder.segments else str(out)
    _report(
        f"recorded {span:.1f} s of robot time to {where}: {counts or 'no messages'}; "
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
