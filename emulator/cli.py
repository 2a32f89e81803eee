"""``aibo emulator``: run the URBI emulator in the foreground until Ctrl-C.

``--firmware tekkotsu`` serves Tekkotsu's servers instead (10011-10071, shifted by
``--port-offset``), ``--firmware both`` both on one World.

A parent program can run it as a child: ``--print-port`` writes ``port N`` on stdout once
clients can connect (``--port 0`` picks a free one), and ``--exit-on-eof`` stops it when its
stdin closes, which happens by itself when the parent dies, so no orphan keeps running.

The lead wires :func:`add_parser` / :func:`run` into the ``aibo`` entry point; ``python -m
emulator.cli`` (or :func:`main`) runs it on its own.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING

from emulator.options import EmulatorOptions, add_arguments, add_firmware_arguments
from emulator.urbi.server import DEFAULT_PORT, Emulator

if TYPE_CHECKING:
    from emulator.tekkotsu import TekkotsuEmulator

__all__ = ["add_parser", "build_parser", "main", "run"]

log = logging.getLogger(__name__)


def _configure(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_PORT,
        help=f"TCP port (default {DEFAULT_PORT}, the robot's; 0 = any free port)",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow binding a non-loopback address (anyone on the network can "
        "then drive the emulated robot)",
    )
    add_arguments(parser)  # seed, light, speed | lockstep, the link impairments
    add_firmware_arguments(parser)  # --firmware urbi | tekkotsu | both, Tekkotsu's ports
    parser.add_argument(
        "--print-port",
        action="store_true",
        help="print 'port N' on stdout once listening (for a parent process)",
    )
    parser.add_argument(
        "--exit-on-eof",
        action="store_true",
        help="stop when stdin reaches end of file (the parent closed it or died)",
    )
    noise = parser.add_mutually_exclusive_group()
    noise.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    noise.add_argument("-q", "--quiet", action="store_true", help="log warnings and errors only")
    parser.set_defaults(func=run)
    return parser


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``emulator`` sub-command to an ``aibo`` argument parser."""
    return _configure(
        subparsers.add_parser(
            "emulator",
            help="run a socket-level ERS-7 (URBI 1.0 on TCP 54000, or Tekkotsu's servers)",
            description=__doc__.splitlines()[0],
        )
    )


def build_parser() -> argparse.ArgumentParser:
    """The stand-alone ``aibo emulator`` parser (:func:`main` uses it)."""
    return _configure(argparse.ArgumentParser(prog="aibo emulator", description=__doc__))


def run(args: argparse.Namespace) -> int:
    """Start the emulator from parsed arguments and block until SIGINT/SIGTERM."""
    if not logging.getLogger().handlers:
        quiet = getattr(args, "quiet", False)
        logging.basicConfig(
            level=logging.DEBUG if args.verbose else logging.WARNING if quiet else logging.INFO,
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        )
    firmware = getattr(args, "firmware", "urbi")
    emulator = tekkotsu = None
    try:
        options = EmulatorOptions.from_args(args)
        if firmware != "tekkotsu":
            emulator = Emulator(
                port=args.port, host=args.host, allow_remote=args.allow_remote, **options.kwargs()
            )
            emulator.start()
        if firmware != "urbi":
            tekkotsu = _start_tekkotsu(args, options, emulator)
    except (ValueError, OSError) as exc:
        log.error("cannot start the emulator: %s", exc)
        if emulator is not None:
            emulator.stop()
        return 2
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    if getattr(args, "exit_on_eof", False):
        threading.Thread(target=_watch_stdin, args=(stop,), name="stdin-eof", daemon=True).start()
    if getattr(args, "print_port", False):
        if emulator is not None:
            print(f"port {emulator.port}", flush=True)
        if tekkotsu is not None:
            ports = " ".join(f"{name}={n}" for name, n in tekkotsu.ports.items())
            print(f"tekkotsu {ports}", flush=True)
    try:
        while not stop.wait(0.5):
            pass
        log.info("stopping")
    finally:
        if tekkotsu is not None:
            tekkotsu.stop()
        if emulator is not None:
            emulator.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


def _start_tekkotsu(
    args: argparse.Namespace, options: EmulatorOptions, urbi: Emulator | None
) -> TekkotsuEmulator:
    """Tekkotsu's servers, on their own World or beside the started URBI emulator ``urbi``."""
    from emulator.tekkotsu import TekkotsuEmulator  # only when asked for

    impaired = (
        options.bandwidth is not None
        or options.small_write_delay
        or options.latency
        or options.latency_to_client
        or options.latency_from_client
        or options.jitter
        or options.loss
    )
    if impaired:
        log.warning("the link impairments apply to the URBI port only")
    return TekkotsuEmulator(
        seed=options.seed,
        light=options.light,
        host=args.host,
        speed=options.speed,
        lockstep=options.lockstep,
        port_offset=args.port_offset,
        layout=args.tekkotsu_layout,
        autostart=args.tekkotsu_autostart,
        urbi=urbi,
        allow_remote=args.allow_remote,
    ).start()


def _watch_stdin(stop: threading.Event) -> None:
    """Set ``stop`` once stdin is at end of file (whatever is written to it is ignored)."""
    try:
        while sys.stdin.buffer.read1(4096):
            pass
    except (OSError, ValueError):
        pass
    stop.set()


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run; the exit status. A bad flag is argparse's usage error
    (``SystemExit`` with status 2) naming the flag and what it takes."""
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
