"""``aibo tone``, ``aibo listen URL`` and ``aibo say URL (FILE.wav | --mic)``: the PC's speaker and
microphone in the play room.

* ``tone`` plays the play room's pure tone on the PC speaker (the paper's sound source, for a real
  set-up: put the PC speaker where the emulator's tone speaker is).
* ``listen`` plays the robot's two microphones on the PC, left and right.
* ``say`` sends a WAV file or a recording from the PC microphone to the robot's speaker.

Exit codes: 0 done, 1 the robot link failed, 2 bad usage, an unreadable WAV file or no audio on
this PC (sounddevice, the ``[audio]`` extra, or PortAudio missing; no device). Errors are one
line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Callable, Sequence

import numpy as np

from aibo_driver.errors import AiboError, InvalidCommand
from aibo_driver.pcaudio import sound as audio
from aibo_driver.perception.perceiver import PerceptionConfig
from protocols.extras import MissingExtra

__all__ = ["COMMANDS", "add_parser", "listen", "main", "run", "say", "tone"]

log = logging.getLogger(__name__)


def _report(message: str) -> None:
    print(message, file=sys.stderr)


# ---------------------------------------------------------------------------- the three commands


def tone(args: argparse.Namespace) -> int:
    """Play the pure tone on the PC speaker."""
    seconds = audio.play_tone(args.freq, args.seconds, args.volume, device=args.device)
    _report(f"played {seconds:.2f} s of {args.freq:g} Hz at volume {args.volume:g}")
    return 0


def listen(args: argparse.Namespace) -> int:
    """Play the robot's microphones (stereo, 16 kHz) on the PC speaker."""
    audio.require_device("output", args.device)  # fail on a PC without sound before connecting
    from aibo_driver import (
        connect,  # the driver's entry point; imported here so `aibo tone` never needs it
    )

    played = missing = 0
    rate = audio.ROBOT_RATE
    with connect(args.url) as robot, contextlib.ExitStack() as stack:
        player: audio.Player | None = None
        for chunk in robot.audio(timeout=args.timeout):
            if player is None:
                rate = int(chunk.rate)
                player = stack.enter_context(audio.Player(rate, 2, args.device))
            if chunk.gap:  # keep the time base: lost chunks play as silence
                player.write(np.zeros((chunk.gap * len(chunk.samples), 2), np.int16))
                missing += chunk.gap
            player.write(chunk.samples)
            played += len(chunk.samples)
            if args.seconds and played >= args.seconds * rate:
                break
        else:  # the iterator ends when no chunk came within the timeout
            _report(
                f"aibo listen: the robot at {args.url} sent no audio for {args.timeout:g} s "
                f"(after {played / rate:.2f} s)"
            )
            return 1
    _report(f"played {played / rate:.2f} s of robot audio ({missing} chunks missing)")
    return 0


def say(args: argparse.Namespace) -> int:
    """Send a WAV file or a PC microphone recording to the robot's speaker."""
    if args.mic:
        samples, rate = audio.record(args.seconds, device=args.device)
        source = f"{args.seconds:g} s from the microphone"
    else:
        samples, rate = audio.load_wav(args.wav)
        source = str(args.wav)
    clip = audio.to_robot_speaker(samples, rate)
    if len(clip) == 0:
        _report(f"{source}: no samples to send")
        return 2
    from aibo_driver import (
        connect,  # only once the sound is ready: a bad file never touches the robot
    )

    with connect(args.url) as robot:
        robot.play_sound(clip, rate=audio.ROBOT_RATE)
    _report(f"sent {len(clip) / audio.ROBOT_RATE:.2f} s ({source}) to the speaker at {args.url}")
    return 0


# ---------------------------------------------------------------------------- parsers


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _volume(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be 0..1, got {text}")
    return value


def _device_id(text: str) -> int | str:
    return int(text) if text.isdigit() else text  # PortAudio takes a number or part of a name


def _device(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--device",
        type=_device_id,
        default=None,
        help="PortAudio device number or name (default: the system's)",
    )


def _tone_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--freq",
        type=_positive,
        default=PerceptionConfig().tone_hz,
        help="Hz (default: the tone perception listens for, %(default)g)",
    )
    p.add_argument("--seconds", type=_positive, default=10.0, help="duration (default %(default)g)")
    p.add_argument("--volume", type=_volume, default=0.5, help="0..1 of full scale (default 0.5)")
    _device(p)


def _listen_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="robot URL: urbi://HOST[:PORT] or emulator://...")
    p.add_argument(
        "--seconds", type=_non_negative, default=0.0, help="stop after this much (0: until Ctrl-C)"
    )
    p.add_argument(
        "--timeout", type=_positive, default=2.0, help="give up after this long without audio"
    )
    _device(p)


def _say_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="robot URL: urbi://HOST[:PORT] or emulator://...")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("wav", nargs="?", help="a PCM WAV file (any rate, mono or stereo)")
    source.add_argument("--mic", action="store_true", help="record from the PC microphone")
    p.add_argument(
        "--seconds", type=_positive, default=5.0, help="--mic recording length (default 5)"
    )
    _device(p)


#: name -> (one-line help, parser setup, command). ``add_parser`` registers all three.
COMMANDS: dict[
    str,
    tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]],
] = {
    "tone": ("play the play room's pure tone on the PC speaker", _tone_parser, tone),
    "listen": ("play the robot's microphones on the PC", _listen_parser, listen),
    "say": ("send a WAV file or the PC microphone to the robot's speaker", _say_parser, say),
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``tone``, ``listen`` and ``say`` to the ``aibo`` command's subparsers."""
    for name, (text, setup, command) in COMMANDS.items():
        p = subparsers.add_parser(name, help=text, description=command.__doc__)
        setup(p)
        p.set_defaults(audio_command=command)


def run(args: argparse.Namespace) -> int:
    """Run the parsed audio subcommand; every expected failure is one line and an exit code."""
    try:
        return args.audio_command(args)
    except (audio.AudioUnavailable, audio.AudioFormatError, MissingExtra) as err:
        _report(f"aibo {args.command}: {err}")
        return 2
    except InvalidCommand as err:  # the robot refused what was sent: a robot-side failure
        _report(f"aibo {args.command}: {err}")
        return 1
    except ValueError as err:  # a bad value for the audio, e.g. a tone above the device's Nyquist
        _report(f"aibo {args.command}: {err}")
        return 2
    except AiboError as err:
        _report(f"aibo {args.command}: {err}")
        return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Standalone entry: ``python -m aibo_driver.pcaudio.cli tone|listen|say ...``."""
    parser = argparse.ArgumentParser(prog="aibo", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0)
    add_parser(parser.add_subparsers(dest="command", metavar="COMMAND", required=True))
    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
