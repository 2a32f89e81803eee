"""The operations ``aibo serve`` runs on the served robot, one handler per op of the Link's
table (``protocols.link.OPS``): the arguments of a request, checked, in; the reply's result out
(or the error it raised, as :func:`error_info` puts it in the reply).

The values are checked here only as far as a peer that is not our client could get them wrong
(types); the served robot checks and clamps them as it does for a local brain.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from aibo_driver.api import RobotAPI
from aibo_driver.errors import AiboError, InvalidCommand, Unsupported
from protocols import ers7
from protocols.link import ErrorInfo

__all__ = ["HANDLERS", "error_info"]

Handler = Callable[[RobotAPI, dict[str, Any], bytes], dict[str, Any]]


def _number(args: dict[str, Any], key: str, default: float | None = None) -> float:
    value = args.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InvalidCommand(f"{key} must be a number: {value!r}")
    return float(value)


def _text(args: dict[str, Any], key: str) -> str:
    value = args.get(key)
    if not isinstance(value, str):
        raise InvalidCommand(f"{key} must be a string: {value!r}")
    return value


def _optional(robot: RobotAPI, name: str) -> Callable[..., Any]:
    method = getattr(robot, name, None)
    if method is None:
        raise Unsupported(f"the served robot has no {name}()")
    return method


def _set_joints(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    duration = args.get("duration", 0.5)
    if duration is not None:
        duration = _number(args, "duration")
    targets = args["targets"]
    if not isinstance(targets, dict):
        raise InvalidCommand(f"targets must be an object name -> rad: {targets!r}")
    robot.set_joints({str(k): v for k, v in targets.items()}, duration)
    return {}


def _walk(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    forward, turn = robot.walk(_number(args, "forward", 0.0), _number(args, "turn", 0.0))
    return {"forward": forward, "turn": turn}


def _set_led(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    robot.set_led(_text(args, "name"), _number(args, "value"))
    return {}


def _play_sound(robot: RobotAPI, args: dict[str, Any], blob: bytes) -> dict[str, Any]:
    rate = args.get("rate", ers7.SPEAKER.rate)
    if isinstance(rate, bool) or not isinstance(rate, int):
        raise InvalidCommand(f"rate must be an integer (Hz): {rate!r}")
    if len(blob) % 2:
        raise InvalidCommand("play_sound data must be whole int16 samples")
    samples = np.frombuffer(blob, dtype="<i2").astype(np.int16)
    return {"duration": robot.play_sound(samples, rate)}


def _advance(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    return {"robot_time": robot.advance(_number(args, "dt"))}  # the server adds the marks


def _set_expiry(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    try:
        robot.command_expiry = _number(args, "seconds")  # type: ignore[misc]
    except AttributeError:
        raise Unsupported("the served robot's command expiry cannot be changed") from None
    return {"expiry": robot.command_expiry}


def _read(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    return {"value": _optional(robot, "read")(_text(args, "device"))}


def _configure_camera(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
    resolution = args["resolution"]
    if isinstance(resolution, bool) or not isinstance(resolution, int):
        raise InvalidCommand(f"resolution must be an integer: {resolution!r}")
    _optional(robot, "configure_camera")(_text(args, "format"), resolution)
    return {}


def _simple(name: str) -> Handler:
    def run(robot: RobotAPI, args: dict[str, Any], _: bytes) -> dict[str, Any]:
        getattr(robot, name)()
        return {}

    return run


HANDLERS: dict[str, Handler] = {
    "motors_on": _simple("motors_on"),
    "motors_off": _simple("motors_off"),
    "stop": _simple("stop"),
    "release_estop": _simple("release_estop"),
    "set_joints": _set_joints,
    "walk": _walk,
    "set_led": _set_led,
    "play_sound": _play_sound,
    "advance": _advance,
    "set_expiry": _set_expiry,
    "read": _read,
    "configure_camera": _configure_camera,
}


def error_info(err: AiboError) -> ErrorInfo:
    """A request's error as the reply carries it, for the client to raise it again: class
    name, message (at most 4000 characters) and the plain attributes."""
    plain = (str, int, float, bool)
    attrs = {
        k: v
        for k, v in vars(err).items()
        if isinstance(v, plain) and not (isinstance(v, float) and not math.isfinite(v))
    }
    return ErrorInfo(type(err).__name__, str(err)[:4000], attrs)
