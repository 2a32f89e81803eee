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

# subcommand -> (module providing add_parser(subparsers) and run(args) -> int, one-line help);
# "module:name" names a module that provides several: add_<name>_parser and run_<name>.
_COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("aibo_cli.demo", "a short experiment 2 on the embedded emulator, with plots"),
    "experiment": ("brain.aibo.cli", "run the paper's experiments 1, 2, 3 or the lighting study"),
    "plot": ("brain.aibo.cli:plot", "draw Figs. 5-8 from experiment results"),
    "report": ("brain.aibo.cli:report", "the findings (effects, 95%% CIs) of experiment results"),
    "ablation": ("brain.aibo.cli:ablation", "findings of learner settings side by side"),
    "compare": ("brain.aibo.cli:compare", "findings of result directories, each on its seeds"),
    "emulator": ("emulator.cli", "run the socket-level ERS-7 emulator (URBI on TCP)"),
    "check": ("aibo_driver.cli:check", "run the conformance suite against a robot URL"),
    "status": ("aibo_driver.cli:status", "live sensors, camera rate and link figures of a robot"),
    "serve": ("aibo_driver.link.cli:serve", "share a robot on the Aibo Link (ZeroMQ)"),
    "keys": ("aibo_driver.link.cli:keys", "make CURVE keys for a Link server and its clients"),
    "record": (
        "aibo_driver.recording.cli",
        "record every stream of a robot to an MCAP file (Foxglove)",
    ),
    "view": ("aibo_driver.view.cli", "a live Foxglove WebSocket view of a robot (and the brain)"),
    "tone": ("aibo_driver.pcaudio.cli", "play the play room's pure tone on the PC speaker"),
    "listen": ("aibo_driver.pcaudio.cli", "play a robot's microphones on the PC"),
    "say": ("aibo_driver.pcaudio.cli", "send a WAV file or the PC microphone to a robot's speaker"),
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
        module, _, name = _COMMANDS[wanted][0].partition(":")
        mod = importlib.import_module(module)
        # One module may add several commands (aibo_driver.pcaudio.cli: tone, listen, say).
        getattr(mod, f"add_{name}_parser" if name else "add_parser")(sub)
        parser.set_defaults(func=getattr(mod, f"run_{name}" if name else "run"))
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
