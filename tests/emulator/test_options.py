"""The emulator's options: one table behind the CLI flags, the URL query and a child's argv."""

from __future__ import annotations

import inspect

import pytest

from emulator import Emulator
from emulator.cli import build_parser
from emulator.options import OPTIONS, BadOption, EmulatorOptions
from protocols.errors import BadArgument, UnknownName, WrongType


def test_the_table_is_emulators_keyword_arguments_with_their_defaults() -> None:
    params = inspect.signature(Emulator).parameters
    for opt in OPTIONS:
        assert params[opt.name].default == opt.default, opt.name
    assert EmulatorOptions().kwargs() == {opt.name: opt.default for opt in OPTIONS}


@pytest.mark.parametrize(
    "options",
    [
        EmulatorOptions(),
        EmulatorOptions(seed=7, light="dim", lockstep=True),
        EmulatorOptions(speed=2.5, bandwidth=2e6, small_write_delay=0.2),
    ],
)
def test_a_childs_argv_parses_back_to_the_same_options(options: EmulatorOptions) -> None:
    args = build_parser().parse_args(["--port", "0", *options.argv()])
    assert EmulatorOptions.from_args(args) == options


def test_argv_leaves_out_defaults_and_speed_under_lockstep() -> None:
    assert EmulatorOptions().argv() == []
    assert EmulatorOptions(seed=3, speed=2.0, lockstep=True).argv() == ["--seed", "3", "--lockstep"]
    assert EmulatorOptions(speed=2).argv() == ["--speed", "2.0"]


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"seed": -1}, "seed must be an integer >= 0"),
        ({"seed": 1.5}, "seed=1.5 is not an integer"),
        ({"light": "purple"}, "light='purple'; use bright or dim"),
        ({"speed": 0.0}, "speed must be a number > 0"),
        ({"speed": float("inf")}, "speed must be a number > 0"),
        ({"lockstep": 1}, "lockstep is 0 or 1"),
        ({"bandwidth": -5.0}, "bandwidth must be a number > 0"),
        ({"small_write_delay": 10.5}, "small_write_delay must be a number >= 0 and <= 10"),
    ],
)
def test_bad_values_are_bad_options_naming_the_option_and_its_range(changes, words) -> None:
    with pytest.raises(BadOption) as info:
        EmulatorOptions(**changes)
    assert isinstance(info.value, BadArgument) and isinstance(info.value, ValueError)
    assert info.value.option == next(iter(changes)) and words in str(info.value)


def test_text_values_and_unknown_names() -> None:
    assert EmulatorOptions.from_text({"seed": "4", "speed": "0.5"}) == EmulatorOptions(
        seed=4, speed=0.5
    )
    with pytest.raises(UnknownName, match=r"unknown option\(s\) colour; known: \['bandwidth'"):
        EmulatorOptions.from_text({"colour": "red"})
    with pytest.raises(BadOption, match="speed='fast' is not a number > 0"):
        EmulatorOptions.from_text({"speed": "fast"})
    with pytest.raises(WrongType, match="switch"):
        EmulatorOptions.from_text({"lockstep": "1"})


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--speed", "0"], "argument --speed: speed must be a number > 0"),
        (["--seed", "x"], "argument --seed: seed='x' is not an integer >= 0"),
        (["--light", "purple"], "argument --light: light='purple'; use bright or dim"),
        (["--small-write-delay", "11"], "argument --small-write-delay: small_write_delay must"),
        (["--lockstep", "--speed", "2"], "not allowed with argument --lockstep"),
    ],
)
def test_bad_flags_are_argparse_errors(argv, words, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(argv)
    assert info.value.code == 2 and words in capsys.readouterr().err
