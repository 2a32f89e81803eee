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

# subcommand -> module providing add_parser(subparsers) and run(args) -> int
_COMMANDS: dict[str, str] = {
    "emulator": "emulator.cli",
    "demo": "aibo_cli.demo",
}


def _build_parser(argv: Sequence[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="aibo", description=__doc__.splitlines()[0])
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more logging (-vv: debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Import only the module of the chosen command; list the others by name so --help shows them.
    wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, module in _COMMANDS.items():
        if name == wanted:
            mod = importlib.import_module(module)
            mod.add_parser(sub)
            parser.set_defaults(func=mod.run)
        else:
            sub.add_parser(name, help=f"(run 'aibo {name} --help')", add_help=False)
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
