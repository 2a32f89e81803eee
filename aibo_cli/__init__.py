"""The ``aibo`` command line: one entry point whose subcommands live with the packages they drive.

This is the application layer on top of the libraries, the one place allowed to import every
package (``emulator``, ``aibo_driver``, ``brain``); each subcommand module is imported only when
its command runs, so ``aibo emulator`` never loads the brain.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# subcommand -> (module providing add_parser(subparsers) and run(args) -> int, one-line help)
_COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("aibo_cli.demo", "a short experiment 2 on the embedded emulator, with plots"),
    "emulator": ("emulator.cli", "run the socket-level ERS-7 emulator (URBI on TCP)"),
    "tone": ("aibo_driver.audio_cli", "play the play room's pure tone on the PC speaker"),
    "listen": ("aibo_driver.audio_cli", "play a robot's microphones on the PC"),
    "say": ("aibo_driver.audio_cli", "send a WAV file or the PC microphone to a robot's speaker"),
}


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aibo", description="Aibo ERS-7 driver, emulator and IMRL"
    )
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Import only the module of the chosen command; list the others by name so --help shows them.
    wanted = next((a for a in argv if not a.startswith("-")), None)
    if wanted in _COMMANDS:
        mod = importlib.import_module(_COMMANDS[wanted][0])
        mod.add_parser(sub)  # one module may add several commands (audio_cli: tone, listen, say)
        parser.set_defaults(func=mod.run)
    for name, (_, help_text) in _COMMANDS.items():
        if name not in sub.choices:
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _build_parser(argv).parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130
