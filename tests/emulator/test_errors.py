"""Bad input to the emulator's public functions gives errors of the one hierarchy (ConfigError for
its settings, the generic BadArgument / UnknownName / WrongType / WrongState for calls), while the
kernel keeps answering URBI clients' mistakes with the very same ``!!!`` lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.clock import check_advance, check_speed
from emulator.errors import ConfigError, EmulatorError
from emulator.impairments import check_bandwidth, check_small_write_delay
from emulator.urbi.devices import DeviceError
from emulator.urbi.kernel import Kernel
from emulator.urbi.server import Emulator
from emulator.world.camera import encode_jpeg, to_ycbcr
from emulator.world.config import RoomConfig
from emulator.world.simulation import World, check_light, check_seed
from protocols.errors import (
    BadArgument,
    PersistentError,
    UnknownName,
    WrongState,
    WrongType,
)
from tests.emulator.test_server import Recorder


def test_the_emulator_errors_are_in_the_hierarchy():
    assert issubclass(ConfigError, EmulatorError) and issubclass(ConfigError, BadArgument)
    assert issubclass(ConfigError, ValueError) and issubclass(EmulatorError, PersistentError)
    # DeviceError is not a ValueError: the kernel's `except (..., ValueError)` never swallows it.
    assert issubclass(DeviceError, EmulatorError) and not issubclass(DeviceError, ValueError)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"seed": -1},
        {"seed": "1"},
        {"seed": 1.5},
        {"seed": True},
        {"light": "neon"},
        {"light": None},
        {"light": ["bright"]},
        {"speed": 0},
        {"speed": -2.0},
        {"speed": math.nan},
        {"speed": "fast"},
        {"bandwidth": 0},
        {"bandwidth": "2e6"},
        {"small_write_delay": -0.1},
        {"small_write_delay": 11.0},
        {"small_write_delay": None},
        {"port": 70000},
        {"port": "54000"},
        {"host": None},
        {"host": "192.0.2.1"},  # not loopback, and allow_remote not given
    ],
)
def test_bad_emulator_settings_are_config_errors_before_any_thread(kwargs):
    with pytest.raises(ConfigError) as info:
        Emulator(**kwargs)
    assert isinstance(info.value, ValueError)
    assert next(iter(kwargs)) in str(info.value) or "loopback" in str(info.value)


def test_an_emulator_that_is_not_running_is_in_the_wrong_state():
    emu = Emulator(lockstep=True)
    with pytest.raises(WrongState, match="not started"):
        _ = emu.port
    with pytest.raises(WrongState, match="not started"):
        emu.advance(32)
    with pytest.raises(WrongState, match="lockstep"):
        Emulator().advance(32)
    with emu:
        with pytest.raises(WrongState, match="already started"):
            emu.start()
        with pytest.raises(BadArgument):
            emu.advance(-1)
        with pytest.raises(BadArgument):
            emu.advance("32")  # type: ignore[arg-type]
        assert emu.advance(32) == 32


def test_the_setting_checks_accept_what_they_accepted():
    assert check_seed(0) == 0 and check_seed(np.int64(7)) == 7 and check_light("dim") == "dim"
    assert check_speed(2.5) == 2.5 and check_advance(0.0) == 0.0 and check_bandwidth(None) is None
    assert check_small_write_delay(0.2) == 0.2


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size": 0.1},
        {"size": "big"},
        {"robot_start": (9.0, 0.5, 0.0)},
        {"robot_start": None},
        {"tone_hz": 9000.0},
        {"tone_hz": None},
        {"lights": {}},
        {"free_ball_after": 0.0},
    ],
)
def test_bad_room_configs_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        RoomConfig(**kwargs)


def test_world_settings_are_config_errors():
    with pytest.raises(ConfigError, match="seed"):
        World(seed=-3)
    with pytest.raises(ConfigError, match="known: \\['bright', 'dim'\\]"):
        World(light="neon")
    world = World(seed=1)
    with pytest.raises(ConfigError):
        world.light = "neon"
    world.light = "dim"
    assert world.light == "dim"


def test_world_calls_with_unknown_names_are_unknown_names():
    world = World(seed=1)
    calls = [
        lambda: world.joint("nose"),
        lambda: world.set_joint("ledF1", 0.0),
        lambda: world.led("headPan"),
        lambda: world.set_led("accelX", 1.0),
        lambda: world.press("headPan", 1.0),
        lambda: world.sensor("headPan"),
        lambda: world.sensor("ledF1"),
        lambda: world.read_many(("headPan", "nose")),
    ]
    for call in calls:
        with pytest.raises(UnknownName) as info:
            call()
        assert isinstance(info.value, KeyError)
        assert str(info.value) == info.value.args[0]  # the message, not KeyError's repr of it


@pytest.mark.parametrize(
    ("call", "error"),
    [
        (lambda w: w.set_joint("headPan", math.nan), BadArgument),
        (lambda w: w.set_joint("headPan", "up"), BadArgument),
        (lambda w: w.set_joint("headPan", None), WrongType),
        (lambda w: w.set_joint("headPan", 0.1, duration=1.0, speed=1.0), BadArgument),
        (lambda w: w.set_joint("headPan", 0.1, duration=-1.0), BadArgument),
        (lambda w: w.set_joint("headPan", 0.1, speed=0.0), BadArgument),
        (lambda w: w.set_led("ledF1", math.inf), BadArgument),
        (lambda w: w.set_led("ledF1", []), WrongType),
        (lambda w: w.walk(math.nan), BadArgument),
        (lambda w: w.turn(1.0, period=0.0), BadArgument),
        (lambda w: w.walk(1.0, period=None), WrongType),
        (lambda w: w.press("headSensor", -1.0), BadArgument),
        (lambda w: w.press("headSensor", 1.0, 10**6), BadArgument),
        (lambda w: w.step(0), BadArgument),
        (lambda w: w.step(8.0), BadArgument),
        (lambda w: w.camera(20.5, 16), BadArgument),
        (lambda w: w.camera(0, 16), BadArgument),
        (lambda w: w.play(np.array([np.nan]), 16000), BadArgument),
        (lambda w: w.play(np.zeros(4, np.int16), 100), BadArgument),
        (lambda w: w.play(np.zeros((4, 3), np.int16), 16000), BadArgument),
    ],
)
def test_world_calls_with_bad_values_give_typed_errors(call, error):
    with pytest.raises(error):
        call(World(seed=2))


def test_frame_encoders_refuse_bad_frames_and_qualities():
    frame = np.zeros((4, 4, 3), np.uint8)
    for bad in (frame[:, :, 0], frame.astype(np.float32), None):
        with pytest.raises(BadArgument):
            encode_jpeg(bad, 50)  # type: ignore[arg-type]
        with pytest.raises(BadArgument):
            to_ycbcr(bad)  # type: ignore[arg-type]
    for quality in (-1, 101, 50.0, True):
        with pytest.raises(BadArgument):
            encode_jpeg(frame, quality)  # type: ignore[arg-type]


def test_the_kernel_answers_bad_script_with_the_same_lines():
    """The errors the kernel turns into ``!!!`` lines keep their text (these are the bytes a
    robot's client sees; emulator/ERRORS.md lists them)."""
    kernel = Kernel(World(seed=3), lockstep=True, battery_monitor=False)
    out = Recorder()
    session = kernel.connect(out)
    del out.data[:]
    kernel.receive(
        session,
        b'foo; 1 + ; a: 1 / 0; b: ledF1.val = inf; c: accelX.val = 1; d: wait("x");'
        b' e: camera.format = 5; f: headPan.val = "up"; g: robot.walk("x");'
        b" h: headPan.val = 1 speed:0; i: 2 ^ 0.5 ^ 1e308 ^ 2;",
    )
    assert bytes(out.data).decode().splitlines() == [
        "[00000000:notag] !!! Unknown identifier: foo",
        "[00000000:error] !!! Parse error: unexpected ';' at byte 9",
        "[00000000:a] !!! Division by zero",
        "[00000000:b] !!! cannot assign an infinite or undefined number",
        "[00000000:c] !!! accelX is a sensor and cannot be assigned",
        "[00000000:d] !!! a number was expected",
        "[00000000:e] !!! camera.format must be 0 (YCbCr) or 1 (JPEG)",
        "[00000000:f] !!! headPan needs a number",
        "[00000000:g] !!! robot.walk needs a number",
        "[00000000:h] !!! speed: must be > 0",
        "[00000000:i] !!! EXPR evaluation failed ((34, 'Numerical result out of range'))",
    ]
