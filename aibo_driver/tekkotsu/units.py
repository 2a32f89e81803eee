"""Tekkotsu's numbers to the driver's and back, in one place: joint order, units, command scales.

Tekkotsu already speaks radians and m/s^2, but orders its arrays its own way
(:mod:`protocols.tekkotsu.body`), reports IR distances in mm and the touch pads scaled (head
raw / 120, back raw / 150), and takes walk and head commands as -1..1 fractions
(:mod:`protocols.tekkotsu.commands`). Here, and nowhere else in the driver:

* a WorldState packet (either layout) -> the values of a :class:`~aibo_driver.types.SensorFrame`
  (joints in URBI's order, rad; touch raw AD as URBI reports it; distances m; battery 0..1);
* forward (m/s) and turn (rad/s) -> the walk's ``f`` and ``r`` fractions, and the speeds they
  realise;
* a head joint target (rad) -> its code and -1..1 value (``|v|`` times the limit on that side);
* a camera resolution (URBI's 0, 1, 2) -> RawCam's layer skip;
* one device of a WorldState packet in SI (``Robot.read`` on a Tekkotsu robot).
"""

from __future__ import annotations

import struct

from aibo_driver.errors import InvalidCommand
from protocols import ers7
from protocols.tekkotsu import body
from protocols.tekkotsu.commands import (
    HEAD_NOD,
    HEAD_PAN,
    HEAD_TILT,
    WALK_MAX_FORWARD,
    WALK_MAX_TURN,
)
from protocols.tekkotsu.worldstate import WorldState, WorldState2005

__all__ = [
    "HEAD_CODES",
    "SensorValues",
    "camera_skip",
    "device_value",
    "head_value",
    "sensor_values",
    "walk_fractions",
]

_TOUCH = ("headSensor", "backSensorF", "backSensorM", "backSensorR")
_SWITCHES = ("pawLF", "pawLH", "pawRF", "pawRH", "chinSensor", "WIFIswitch")
_DISTANCES = ("distanceNear", "distance", "distanceChest")
_ACCEL = ("accelX", "accelY", "accelZ")
_MM = 0.001  # Tekkotsu's IR readings are mm
_TOUCH_SCALE = {
    "headSensor": body.HEAD_BUTTON_SCALE,
    **dict.fromkeys(_TOUCH[1:], body.BACK_BUTTON_SCALE),
}
_JOINT_AT = tuple(body.output_index(n) for n in ers7.URBI_JOINT_ORDER)  # < 18: the PID joints
_TOUCH_AT = tuple((n, body.button_index(n), _TOUCH_SCALE[n]) for n in _TOUCH)
_SWITCH_AT = tuple((n, body.button_index(n)) for n in _SWITCHES)
_DISTANCE_AT = tuple((n, body.sensor_index(n)) for n in _DISTANCES)
_ACCEL_AT = tuple(body.sensor_index(n) for n in _ACCEL)
_POWER_AT = body.sensor_index("PowerRemain")
_HALF = 0.5  # a switch reads pressed at >= 0.5, as over URBI

#: The head server's code for each head joint (ERS-7: neck tilt, pan, nod = outputs 12..14).
HEAD_CODES: dict[str, str] = {
    body.OUTPUT_NAMES[12]: HEAD_TILT,
    body.OUTPUT_NAMES[13]: HEAD_PAN,
    body.OUTPUT_NAMES[14]: HEAD_NOD,
}
# The fastest the walk goes each way: Tekkotsu's maxima, within the body model's.
_FORWARD_MAX = min(WALK_MAX_FORWARD, ers7.WALK.max_forward)
_BACKWARD_MAX = min(WALK_MAX_FORWARD, ers7.WALK.max_backward)
_TURN_MAX = min(WALK_MAX_TURN, ers7.WALK.max_turn)
_F32 = struct.Struct("<f")

SensorValues = tuple[
    dict[str, float], dict[str, float], dict[str, bool], dict[str, float], tuple[float, ...], float
]


def sensor_values(packet: WorldState | WorldState2005) -> SensorValues:
    """(joints rad, touch raw, switches, distances m, accel m/s^2, battery 0..1) of a packet.

    Raises :class:`ValueError` if its arrays are too short for an ERS-7 (another model).
    """
    joints_src = packet.outputs if isinstance(packet, WorldState) else packet.positions
    sensors, buttons = packet.sensors, packet.buttons
    if (
        len(joints_src) < body.NUM_PID_JOINTS
        or len(sensors) < body.NUM_SENSORS
        or len(buttons) < body.NUM_BUTTONS
    ):
        raise ValueError(
            f"not an ERS-7 packet: {len(joints_src)} joints, {len(sensors)} sensors, "
            f"{len(buttons)} buttons"
        )
    joints = dict(zip(ers7.URBI_JOINT_ORDER, (joints_src[i] for i in _JOINT_AT), strict=True))
    touch = {name: buttons[i] * scale for name, i, scale in _TOUCH_AT}
    switches = {name: buttons[i] >= _HALF for name, i in _SWITCH_AT}
    distances = {name: sensors[i] * _MM for name, i in _DISTANCE_AT}
    accel = tuple(sensors[i] for i in _ACCEL_AT)
    return joints, touch, switches, distances, accel, min(max(sensors[_POWER_AT], 0.0), 1.0)


def device_value(packet: WorldState | WorldState2005, name: str) -> float:
    """One device's value in a packet, in SI as ``Robot.read`` gives it (joints rad, ears 0/1,
    LEDs 0..1, distances m, acceleration m/s^2, touch pads raw AD, switches 0/1).

    Raises :class:`~protocols.errors.UnknownName` (a ``KeyError``) for a device the ERS-7 lacks
    and :class:`LookupError` for one the packet does not carry (the 2005 layout has only the
    PID joints' outputs).
    """
    dev = ers7.device(name)
    if isinstance(dev, ers7.Sensor):
        value = packet.sensors[body.sensor_index(dev.name)]
        return value * _MM if dev.name in _DISTANCES else value
    if isinstance(dev, ers7.Button):
        return packet.buttons[body.button_index(dev.name)] * _TOUCH_SCALE.get(dev.name, 1)
    index = body.output_index(dev.name)
    if isinstance(packet, WorldState):
        return packet.outputs[index]
    if index >= len(packet.positions):
        raise LookupError(f"the 2005 WorldState layout carries no {dev.name!r}")
    return packet.positions[index]


def _f32(value: float) -> float:
    return _F32.unpack(_F32.pack(value))[0]


def walk_fractions(forward: float, turn: float) -> tuple[float, float, float, float]:
    """(f, r, realised forward m/s, realised turn rad/s) for a walk request (+ ahead, + left).

    The request is clamped to the walk's range; f and r are what the wire carries (float32),
    and the realised speeds are theirs.
    """
    forward = min(max(forward, -_BACKWARD_MAX), _FORWARD_MAX)
    turn = min(max(turn, -_TURN_MAX), _TURN_MAX)
    f, r = _f32(forward / WALK_MAX_FORWARD), _f32(turn / WALK_MAX_TURN)
    return f, r, f * WALK_MAX_FORWARD, r * WALK_MAX_TURN


def head_value(joint: str, angle: float) -> tuple[str, float]:
    """(code, -1..1 value) of a head joint's target angle (rad, already clamped): the head
    server goes to ``|v|`` times the joint's limit on ``v``'s side.

    Raises :class:`~aibo_driver.errors.InvalidCommand` for a joint the head server does not move.
    """
    code = HEAD_CODES.get(joint)
    if code is None:
        raise InvalidCommand(f"{joint!r} is not a head joint ({sorted(HEAD_CODES)})")
    low, high = ers7.joint(joint).limit
    if angle > 0.0 and high > 0.0:
        return code, min(angle / high, 1.0)
    if angle < 0.0 and low < 0.0:
        return code, -min(angle / low, 1.0)
    return code, 0.0


def camera_skip(resolution: int) -> int:
    """RawCam's ``y_skip`` (layers down from the 416x320 top) for URBI's camera resolution code
    (0: 208x160, 1: 104x80, 2: 52x40). Raises :class:`~aibo_driver.errors.InvalidCommand`."""
    size = ers7.CAMERA.resolutions.get(resolution)
    layers = ers7.CAMERA.tekkotsu_layers
    if size is None or size not in layers:
        raise InvalidCommand(f"no camera resolution {resolution!r}: use 0, 1 or 2")
    return len(layers) - 1 - layers.index(size)
