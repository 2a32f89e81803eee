"""Bad values to the PC-audio functions raise BadArgument (also ValueError) before any device is
touched, and the audio commands report them as a usage error (exit 2), the robot's as 1."""

import argparse

import numpy as np
import pytest

from aibo_driver.errors import InvalidCommand, LinkLost
from aibo_driver.pcaudio import cli
from aibo_driver.pcaudio import sound as audio
from protocols.errors import BadArgument
from protocols.extras import MissingExtra


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: audio.tone(9000.0, 1.0, rate=16000), "half the sample rate 16000 Hz"),
        (lambda: audio.tone(1000.0, 1.0, volume=-0.1), "volume must be 0..1"),
        (lambda: audio.tone(1000.0, 0.0), "seconds"),
        (lambda: next(audio.tone_blocks(0.0, 0.5, 16000)), "tone frequency"),
        (lambda: audio.resample(np.zeros(10), 0, 16000), "sample rates must be > 0"),
        (lambda: audio.to_robot_speaker(np.zeros(10, np.int16), -1), "sample rates"),
        (lambda: audio.play_tone(1000.0, -1.0), "seconds"),
        (lambda: audio.record(0.0), "recording length"),
    ],
)
def test_bad_values_raise_bad_argument(call, match):
    with pytest.raises(BadArgument, match=match) as caught:
        call()
    assert isinstance(caught.value, ValueError)


def fails_with(error):
    def command(args):
        raise error

    return command


@pytest.mark.parametrize(
    ("error", "code"),
    [
        (BadArgument("tone frequency must be between 0 and 24000 Hz"), 2),  # bad usage
        (audio.AudioUnavailable("no audio output device"), 2),
        (MissingExtra("audio", "sounddevice", "PC audio"), 2),
        (InvalidCommand("speaker clip too long"), 1),  # the robot refused: robot-side
        (LinkLost("urbi://aibo", "connection reset"), 1),
    ],
)
def test_audio_commands_map_errors_to_exit_codes(error, code, capsys):
    args = argparse.Namespace(command="tone", audio_command=fails_with(error))
    assert cli.run(args) == code
    assert capsys.readouterr().err.startswith("aibo tone: ")
