"""``aibo view URL``: watch a robot live in Foxglove (or Lichtblick) over its WebSocket protocol.

    aibo view 'emulator://?seed=1'                 # ws://127.0.0.1:8765, until Ctrl-C
    aibo view urbi://aibo.local --host 0.0.0.0     # open it to the network (loopback by default)
    aibo view 'replay://run.mcap' --seconds 30     # a recording, played in real time

The same channels as a recording (camera, sensors, microphones, their /meta companions) and
``/perception``. A lockstep robot is advanced here at real-time pace. Open Foxglove, *Open
connection*, *Foxglove WebSocket*, ``ws://127.0.0.1:8765``; the layout is
``docs/foxglove/aibo-layout.json`` (docs/VIEW.md).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time

from aibo_driver.view.server import DEFAULT_PORT
from protocols.ers7 import TIMING

__all__ = ["add_parser", "main", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "view", help="a live Foxglove WebSocket view of a robot", description=__doc__
    )
    _arguments(p)
    return p


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="robot URL (emulator://, urbi://, tekkotsu://, link://, replay://)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"port (default {DEFAULT_PORT}, Foxglove's; 0: any free port)")
    p.add_argument("--seconds", type=float, default=None,
                   help="stop after this many seconds (default: until Ctrl-C)")


def run(args: argparse.Namespace) -> int:
    from aibo_driver import AiboError, connect
    from aibo_driver.view.publisher import StreamTap, ViewSink
    from aibo_driver.view.server import ViewServer

    if args.seconds is not None and not (args.seconds > 0 and math.isfinite(args.seconds)):
        print(f"aibo view: --seconds must be a finite number > 0, got {args.seconds}",
              file=sys.stderr)
        return 2
    stop = threading.Event()
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        try:
            server = ViewServer(args.host, args.port)
        except AiboError as err:
            print(f"aibo view: {err}", file=sys.stderr)
            return 2
        with server:
            try:
                robot = connect(args.url)
            except AiboError as err:
                print(f"aibo view: {err}", file=sys.stderr)
                return 1
            with robot, StreamTap(robot, [ViewSink(server)]):
                print(f"aibo view: {args.url} on {server.url} (Ctrl-C ends)", file=sys.stderr)
                try:
                    _serve(robot, args.seconds, stop)
                except AiboError as err:  # the link lost, the emulator gone: one line, not a trace
                    print(f"aibo view: {args.url}: {err}", file=sys.stderr)
                    return 1
    except KeyboardInterrupt:
        pass
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


#: Cycles a lockstep robot may fall behind real time (a stall) before the pace restarts from
#: now instead of racing to catch up.
_RESYNC_CYCLES = 4


def _serve(robot, seconds: float | None, stop: threading.Event) -> None:
    """Until ``seconds`` of PC time pass or ``stop``; a lockstep robot is advanced one work
    cycle (32 ms) per cycle of PC time (nothing else moves it). Raises what
    ``robot.advance`` raises (:class:`~aibo_driver.errors.LinkLost`...)."""
    start = time.monotonic()
    cycle = TIMING.cycle
    next_tick = start
    while not stop.is_set():
        if seconds is not None and time.monotonic() - start >= seconds:
            return
        if robot.lockstep:
            robot.advance(cycle)
            next_tick += cycle  # on a fixed grid: the advance's own time is not added per cycle
            now = time.monotonic()
            if now - next_tick > _RESYNC_CYCLES * cycle:
                next_tick = now
            stop.wait(max(0.0, next_tick - now))
        else:
            stop.wait(0.1)
        for _ in robot.audio(timeout=0):  # the tap hears its own queue; keep this one empty
            pass


def main(argv: list[str] | None = None) -> int:
    """``python -m aibo_driver.view.cli URL ...`` (the same as ``aibo view``)."""
    import logging

    parser = argparse.ArgumentParser(prog="aibo view", description=__doc__.splitlines()[0])
    _arguments(parser)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
