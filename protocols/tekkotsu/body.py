"""The ERS-7 as Tekkotsu numbers it (``Shared/ERS7Info.h``): output, sensor and button order.

Facts: ``aibo-remote-interfaces.md`` sections 2.3 and 2.8. The devices themselves (limits, units,
locators) are :mod:`protocols.ers7`'s, whose ``tekkotsu_index`` fields give this order; this
module only lays them out as Tekkotsu's arrays do and names the slots ers7 has no device for
(the virtual ``ABmod`` LED and the five power sensors). Names are ers7's (URBI's) names.
"""

from __future__ import annotations

from protocols import ers7
from protocols.errors import UnknownName

__all__ = [
    "BACK_BUTTON_SCALE",
    "BUTTON_NAMES",
    "DUTY_SCALE",
    "HEAD_BUTTON_SCALE",
    "NUM_BUTTONS",
    "NUM_OUTPUTS",
    "NUM_PID_JOINTS",
    "NUM_SENSORS",
    "OUTPUT_NAMES",
    "PID_JOINT_NAMES",
    "SENSOR_NAMES",
    "button_index",
    "output_index",
    "sensor_index",
]

NUM_OUTPUTS = 47
NUM_SENSORS = 11
NUM_BUTTONS = 10
NUM_PID_JOINTS = 18

#: Output 44: the virtual LED that switches the face between its A and B modes.
AB_MODE = "ABmod"


def _ordered(devices, size: int, extra: dict[int, str]) -> tuple[str, ...]:
    slots: list[str | None] = [None] * size
    for dev in devices:
        if dev.tekkotsu_index < size:
            slots[dev.tekkotsu_index] = dev.name
    for index, name in extra.items():
        slots[index] = name
    if None in slots:  # ers7's table and ERS7Info.h disagree: fail at import, not on the wire
        raise RuntimeError(f"Tekkotsu slots without an ers7 device: {slots}")
    return tuple(slots)  # type: ignore[arg-type]


#: The 47 outputs: 0-17 the PID joints (legs LFr, RFr, LBk, RBk {rotor, elevator, knee}; neck
#: tilt, pan, nod; tail tilt, pan; mouth), 18-44 the LEDs, 45-46 the ears.
OUTPUT_NAMES: tuple[str, ...] = _ordered((*ers7.JOINTS, *ers7.LEDS), NUM_OUTPUTS, {44: AB_MODE})
#: The 18 PID joints, the first 18 outputs (the order of the duties and of the PID stream).
PID_JOINT_NAMES: tuple[str, ...] = OUTPUT_NAMES[:NUM_PID_JOINTS]
#: NearIR, FarIR, ChestIR (mm), BAccel, LAccel, DAccel (m/s^2), then the power sensors.
SENSOR_NAMES: tuple[str, ...] = _ordered(
    ers7.SENSORS,
    NUM_SENSORS,
    {6 + i: name for i, name in enumerate(ers7.TEKKOTSU_POWER_SENSORS)},
)
#: LFrPaw, RFrPaw, LBkPaw, RBkPaw, ChinBut, HeadBut, Front/Middle/RearBackBut, WirelessSw.
BUTTON_NAMES: tuple[str, ...] = _ordered(ers7.BUTTONS, NUM_BUTTONS, {})

# How Tekkotsu's WorldState scales OPEN-R's raw values (Shared/WorldState.cc): a PID duty is
# pwmDuty / 512; the head touch pad raw / 120, the back pads raw / 150 (chin, paws and the
# wireless switch are passed through as 0/1). Joints, IR and acceleration come in radians, mm and
# m/s^2 (ers7.openr_to_si, and mm = um / 1000).
DUTY_SCALE = 512
HEAD_BUTTON_SCALE = 120
BACK_BUTTON_SCALE = 150

_OUTPUTS = {name: i for i, name in enumerate(OUTPUT_NAMES)}
_SENSORS = {name: i for i, name in enumerate(SENSOR_NAMES)}
_BUTTONS = {name: i for i, name in enumerate(BUTTON_NAMES)}


def _index(table: dict[str, int], name: str, what: str) -> int:
    try:
        return table[name]
    except (KeyError, TypeError):
        raise UnknownName(f"no ERS-7 Tekkotsu {what} named {name!r}; see {list(table)}") from None


def output_index(name: str) -> int:
    """The index of an output (``"headPan"``, ``"ledF3"``, ``"earL"``, ``"ABmod"``) in
    WorldState's outputs; raises :class:`~protocols.errors.UnknownName`."""
    return _index(_OUTPUTS, name, "output")


def sensor_index(name: str) -> int:
    """The index of a sensor (``"distanceNear"``, ``"accelZ"``, ``"PowerVoltage"``); raises
    :class:`~protocols.errors.UnknownName`."""
    return _index(_SENSORS, name, "sensor")


def button_index(name: str) -> int:
    """The index of a button (``"pawLF"``, ``"headSensor"``, ``"WIFIswitch"``); raises
    :class:`~protocols.errors.UnknownName`."""
    return _index(_BUTTONS, name, "button")
