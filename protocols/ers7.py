"""The Sony Aibo ERS-7 body model: the one table every other module reads.

Each joint, LED, sensor and button carries its URBI device name (from the URBI memory
stick's ``ers7.ini``), its OPEN-R locator, its Tekkotsu index (``ERS7Info.h``), its wire unit and
range, and for joints the Sony software limit and the maximum speed. Wire units are converted to
the Python API's SI units (radians, metres, m/s^2, seconds) here and nowhere else: see
:func:`to_si` and :func:`to_wire`.

Sources and confidence: ``aibo-remote-interfaces.md`` sections 1.4, 1.5, 2.8 and 3.1. Example::

    >>> from protocols import ers7
    >>> ers7.joint("headPan").limit
    (-1.53588974175501, 1.53588974175501)
    >>> ers7.to_si("headPan", 15.0)
    0.2617993877991494
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from protocols.errors import UnknownName

__all__ = [
    "AUDIO",
    "BUTTONS",
    "CAMERA",
    "JOINTS",
    "LEDS",
    "MICROPHONE",
    "SENSORS",
    "SPEAKER",
    "TEKKOTSU_JOINT_ORDER",
    "TEKKOTSU_YCBCR",
    "TIMING",
    "URBI_JOINT_ORDER",
    "URBI_YCBCR",
    "WALK",
    "Button",
    "Joint",
    "Led",
    "Sensor",
    "WalkModel",
    "YCbCrRange",
    "device",
    "joint",
    "si_per_wire",
    "to_si",
    "to_wire",
]

WireUnit = Literal["deg", "bool", "unit", "cm", "m/s2", "raw"]

# One factor per wire unit, wire value * factor = SI value. URBI distances are in cm [UNC: the URBI
# manual labels them inconsistently; the ers7.ini ranges 5.7..50 and 20..150 only make sense in cm].
_SI_PER_WIRE: dict[str, float] = {
    "deg": math.pi / 180.0,
    "cm": 0.01,
    "m/s2": 1.0,
    "bool": 1.0,
    "unit": 1.0,
    "raw": 1.0,
}


@dataclass(frozen=True, slots=True)
class Joint:
    """One actuated joint. ``range_deg`` is ers7.ini's; ``sony_limit_deg`` is Sony's software limit
    in URBI's sign convention; :attr:`limit` (radians) is what the driver clamps to."""

    name: str
    locator: str
    tekkotsu_index: int
    urbi_order: int | None  # position in the liburbi tools' 18-joint order, None for the ears
    range_deg: tuple[float, float]
    sony_limit_deg: tuple[float, float]
    max_speed: float | None  # rad/s (Tekkotsu MaxOutputSpeed); None for the on/off ears
    pid: tuple[int, int, int] | None  # ers7.ini P, I, D gains
    kind: Literal["motor", "bimotor"] = "motor"

    @property
    def unit(self) -> WireUnit:
        return "deg" if self.kind == "motor" else "bool"

    @property
    def range(self) -> tuple[float, float]:
        """ers7.ini range in SI (radians; 0..1 for the ears)."""
        return (to_si(self, self.range_deg[0]), to_si(self, self.range_deg[1]))

    @property
    def limit(self) -> tuple[float, float]:
        """The safe range in SI: ers7.ini's range intersected with Sony's software limit."""
        lo = max(self.range_deg[0], self.sony_limit_deg[0])
        hi = min(self.range_deg[1], self.sony_limit_deg[1])
        return (to_si(self, lo), to_si(self, hi))

    def clamp(self, value: float) -> float:
        """Clamp an SI target into :attr:`limit`."""
        lo, hi = self.limit
        return min(max(value, lo), hi)


@dataclass(frozen=True, slots=True)
class Led:
    """One LED. ``led`` devices take an intensity 0..1, ``biled`` devices are on/off."""

    name: str
    locator: str
    tekkotsu_index: int
    kind: Literal["led", "biled"]
    unit: WireUnit = "unit"
    range_deg: tuple[float, float] = (0.0, 1.0)  # named like Joint's for uniform table checks


@dataclass(frozen=True, slots=True)
class Sensor:
    """An analog sensor: IR distances and the accelerometer. ``wire_range`` is in ``unit``."""

    name: str
    locator: str
    tekkotsu_index: int
    unit: WireUnit
    wire_range: tuple[float, float]
    description: str

    @property
    def range(self) -> tuple[float, float]:
        return (to_si(self, self.wire_range[0]), to_si(self, self.wire_range[1]))


@dataclass(frozen=True, slots=True)
class Button:
    """A switch (paws, chin, Wi-Fi) or an electrostatic touch pad (head, back).

    Touch pads report a raw AD value; ``on_threshold``/``off_threshold`` are Sony's hysteresis
    thresholds in the same units (SONY-MI7 §3.2). Switches read 0 or 1.
    """

    name: str
    locator: str
    tekkotsu_index: int
    kind: Literal["switch", "touch"]
    wire_range: tuple[float, float]
    on_threshold: float
    off_threshold: float
    unit: WireUnit = "raw"


def _legs() -> list[Joint]:
    # URBI's ers7.ini mirrors J1 between sides (left legs -120..134, right legs -134..120) while
    # Sony limits J1 by front/rear (front -115..130, rear -130..115, Tekkotsu's convention). In
    # URBI's convention the Sony limit is therefore the ini range shrunk by ~4-5 degrees:
    # -115..130 on the left and -130..115 on the right [INF from the two tables].
    out: list[Joint] = []
    # (URBI leg, OPEN-R leg number, Tekkotsu first index, URBI order of J1, side)
    legs = [("LF", 2, 0, 0, "L"), ("LH", 3, 6, 3, "L"), ("RH", 5, 9, 6, "R"), ("RF", 4, 3, 9, "R")]
    for leg, prm, tek, order, side in legs:
        j1_range = (-120.0, 134.0) if side == "L" else (-134.0, 120.0)
        j1_sony = (-115.0, 130.0) if side == "L" else (-130.0, 115.0)
        specs = [
            (j1_range, j1_sony, 4.865, (14, 2, 1)),
            ((-9.0, 91.0), (-10.0, 88.0), 5.280, (10, 1, 1)),
            ((-29.0, 119.0), (-25.0, 122.0), 5.280, (14, 2, 1)),
        ]
        path = f"PRM:/r{prm}/c1"
        for j, (rng, sony, speed, pid) in enumerate(specs, start=1):
            if j > 1:
                path += f"/c{j}"
            out.append(
                Joint(
                    name=f"leg{leg}{j}",
                    locator=f"{path}-Joint2:{prm}{j}",
                    tekkotsu_index=tek + j - 1,
                    urbi_order=order + j - 1,
                    range_deg=rng,
                    sony_limit_deg=sony,
                    max_speed=speed,
                    pid=pid,
                )
            )
    return out


JOINTS: tuple[Joint, ...] = (
    *_legs(),
    Joint("neck", "PRM:/r1/c1-Joint2:11", 12, 12, (-79.0, 2.0), (-75.0, 0.0), 3.185, (14, 1, 2)),
    Joint(
        "headPan",
        "PRM:/r1/c1/c2-Joint2:12",
        13,
        13,
        (-91.0, 91.0),
        (-88.0, 88.0),
        10.057,
        (8, 2, 1),
    ),
    Joint(
        "headTilt",
        "PRM:/r1/c1/c2/c3-Joint2:13",
        14,
        14,
        (-16.0, 44.0),
        (-15.0, 45.0),
        5.781,
        (18, 2, 1),
    ),
    Joint("tailTilt", "PRM:/r6/c1-Joint2:61", 15, 15, (2.0, 63.0), (5.0, 60.0), 15.16, (7, 1, 1)),
    Joint(
        "tailPan", "PRM:/r6/c2-Joint2:62", 16, 16, (-59.0, 59.0), (-45.0, 45.0), 15.16, (14, 1, 1)
    ),
    Joint(
        "mouth",
        "PRM:/r1/c1/c2/c3/c4-Joint2:14",
        17,
        17,
        (-58.0, -3.0),
        (-55.0, -3.0),
        10.14,
        (8, 0, 1),
    ),
    Joint("earL", "PRM:/r1/c1/c2/c3/e5-Joint4:15", 45, None, (0, 1), (0, 1), None, None, "bimotor"),
    Joint("earR", "PRM:/r1/c1/c2/c3/e6-Joint4:16", 46, None, (0, 1), (0, 1), None, None, "bimotor"),
)

#: The 18 joints in the order liburbi's tools use (urbimirror, urbirecord).
URBI_JOINT_ORDER: tuple[str, ...] = tuple(
    j.name
    for j in sorted((j for j in JOINTS if j.urbi_order is not None), key=lambda j: j.urbi_order)
)
#: The 18 PID joints in Tekkotsu's output order (LFr, RFr, LBk, RBk, neck, tail, mouth).
TEKKOTSU_JOINT_ORDER: tuple[str, ...] = tuple(
    j.name
    for j in sorted((j for j in JOINTS if j.tekkotsu_index < 18), key=lambda j: j.tekkotsu_index)
)


def _leds() -> list[Led]:
    out = [
        Led(name, f"PRM:/r1/c1/c2/c3/l{i}-LED2:l{i}", 17 + i, "biled")
        for i, name in enumerate(["ledHC", "ledHW", "modeR", "modeG", "modeB", "ledWIFI"], start=1)
    ]
    for i in range(14):
        letter = chr(ord("a") + i)
        out.append(Led(f"ledF{i + 1}", f"PRM:/r1/c1/c2/c3/l{letter}-LED3:l{letter}", 24 + i, "led"))
    back = ["ledBFC", "ledBFW", "ledBMC", "ledBMW", "ledBRC", "ledBRW"]
    for i, name in enumerate(back):
        letter = "uvwxyz"[i]
        out.append(Led(name, f"PRM:/l{letter}-LED3:l{letter}", 38 + i, "led"))
    return out


LEDS: tuple[Led, ...] = tuple(_leds())

SENSORS: tuple[Sensor, ...] = (
    # Tekkotsu order: NearIR, FarIR, ChestIR, BAccel, LAccel, DAccel (then the power sensors).
    Sensor("distanceNear", "PRM:/r1/c1/c2/c3/p1-Sensor:p1", 0, "cm", (5.7, 50.0), "head IR, near"),
    Sensor("distance", "PRM:/r1/c1/c2/c3/p2-Sensor:p2", 1, "cm", (20.0, 150.0), "head IR, far"),
    # ers7.ini prints "197..90" (sic); the manual says 19..90 and Sony 100..900 mm.
    Sensor("distanceChest", "PRM:/p1-Sensor:p1", 2, "cm", (19.0, 90.0), "chest IR"),
    Sensor("accelX", "PRM:/a1-Sensor:a1", 3, "m/s2", (-19.6133, 19.6133), "front-back"),
    Sensor("accelY", "PRM:/a2-Sensor:a2", 4, "m/s2", (-19.6133, 19.6133), "right-left"),
    Sensor("accelZ", "PRM:/a3-Sensor:a3", 5, "m/s2", (-19.6133, 19.6133), "up-down"),
)

#: Tekkotsu's remaining sensor slots (indices 6..10): power remaining 0..1, thermo, capacity,
#: voltage, current. URBI exposes the first one as the function ``power()``.
TEKKOTSU_POWER_SENSORS: tuple[str, ...] = (
    "PowerRemain",
    "PowerThermo",
    "PowerCapacity",
    "PowerVoltage",
    "PowerCurrent",
)

BUTTONS: tuple[Button, ...] = (
    # Tekkotsu order: LFrPaw, RFrPaw, LBkPaw, RBkPaw, ChinBut, HeadBut,
    # Front/Middle/RearBackBut, WirelessSw.
    Button("pawLF", "PRM:/r2/c1/c2/c3/c4-Sensor:24", 0, "switch", (0, 1), 0.5, 0.5),
    Button("pawRF", "PRM:/r4/c1/c2/c3/c4-Sensor:44", 1, "switch", (0, 1), 0.5, 0.5),
    Button("pawLH", "PRM:/r3/c1/c2/c3/c4-Sensor:34", 2, "switch", (0, 1), 0.5, 0.5),
    Button("pawRH", "PRM:/r5/c1/c2/c3/c4-Sensor:54", 3, "switch", (0, 1), 0.5, 0.5),
    Button("chinSensor", "PRM:/r1/c1/c2/c3/c4/s5-Sensor:s5", 4, "switch", (0, 1), 0.5, 0.5),
    Button("headSensor", "PRM:/r1/c1/c2/c3/t1-Sensor:t1", 5, "touch", (0, 35), 9, 9),
    Button("backSensorF", "PRM:/t4-Sensor:t4", 6, "touch", (0, 60), 12, 12),
    Button("backSensorM", "PRM:/t3-Sensor:t3", 7, "touch", (0, 60), 14, 10),
    Button("backSensorR", "PRM:/t2-Sensor:t2", 8, "touch", (0, 60), 14, 10),
    Button("WIFIswitch", "PRM:/b1-Sensor:b1", 9, "switch", (0, 1), 0.5, 0.5),
)


@dataclass(frozen=True, slots=True)
class CameraSpec:
    locator: str
    width: int
    height: int
    fov: tuple[float, float]  # horizontal, vertical, radians
    fps: float
    #: URBI ``camera.resolution`` code -> (width, height); 0 is OPEN-R LAYER_H.
    resolutions: dict[int, tuple[int, int]]
    #: Tekkotsu's six layers, smallest first (the last is reconstructed at double size).
    tekkotsu_layers: tuple[tuple[int, int], ...]
    formats: dict[int, str]  # URBI camera.format code -> BIN image type
    default_format: int
    default_jpegfactor: int
    default_resolution: int


CAMERA = CameraSpec(
    locator="PRM:/r1/c1/c2/c3/i1-FbkImageSensor:F1",
    width=208,
    height=160,
    fov=(math.radians(56.9), math.radians(45.2)),
    fps=30.0,
    resolutions={0: (208, 160), 1: (104, 80), 2: (52, 40)},
    tekkotsu_layers=((13, 10), (26, 20), (52, 40), (104, 80), (208, 160), (416, 320)),
    formats={0: "YCbCr", 1: "jpeg"},
    default_format=1,
    default_jpegfactor=80,
    default_resolution=0,
)


#: ITU-R BT.601 luma weights of red and blue (green's is the rest).
_KR, _KB = 0.299, 0.114


@dataclass(frozen=True, slots=True)
class YCbCrRange:
    """How a firmware's raw camera bytes hold colour: ITU-R BT.601 Y, Cb, Cr, with black..white at
    ``y`` and the chroma extremes at ``c`` (128 is no colour). The one place the driver, the
    perception and the emulator take a raw frame's convention from, per firmware.

    The matrices are for OpenCV's ``cv2.transform`` on (H, W, 3) uint8 pixels (it rounds and
    saturates): :meth:`encode` maps B, G, R, 1 to Y, Cb, Cr; :meth:`decode` the other way.
    """

    name: str
    y: tuple[int, int]
    c: tuple[int, int]

    def _scales(self) -> tuple[float, float]:
        return (self.y[1] - self.y[0]) / 255.0, (self.c[1] - self.c[0]) / 255.0

    def encode(self) -> tuple[tuple[float, float, float, float], ...]:
        """Rows Y, Cb, Cr over B, G, R, 1."""
        sy, sc = self._scales()
        kg = 1.0 - _KR - _KB
        cb, cr = sc / (2.0 * (1.0 - _KB)), sc / (2.0 * (1.0 - _KR))
        return (
            (sy * _KB, sy * kg, sy * _KR, float(self.y[0])),
            (cb * (1.0 - _KB), -cb * kg, -cb * _KR, 128.0),
            (-cr * _KB, -cr * kg, cr * (1.0 - _KR), 128.0),
        )

    def decode(self) -> tuple[tuple[float, float, float, float], ...]:
        """Rows B, G, R over Y, Cb, Cr, 1 (the inverse of :meth:`encode`)."""
        sy, sc = self._scales()
        kg = 1.0 - _KR - _KB
        y0 = self.y[0] / sy
        b_cb, r_cr = 2.0 * (1.0 - _KB) / sc, 2.0 * (1.0 - _KR) / sc
        g_cb, g_cr = -_KB * b_cb / kg, -_KR * r_cr / kg
        return (
            (1.0 / sy, b_cb, 0.0, -y0 - 128.0 * b_cb),
            (1.0 / sy, g_cb, g_cr, -y0 - 128.0 * (g_cb + g_cr)),
            (1.0 / sy, 0.0, r_cr, -y0 - 128.0 * r_cr),
        )

    def from_full(self, y: float, c1: float, c2: float) -> tuple[int, int, int]:
        """Full-range (JPEG) levels Y and two chroma values as this range's levels, rounded, in
        the same channel order (e.g. a YCrCb threshold box of decoded JPEGs for raw frames)."""
        sy, sc = self._scales()
        return (
            round(self.y[0] + sy * y),
            round(128.0 + sc * (c1 - 128.0)),
            round(128.0 + sc * (c2 - 128.0)),
        )


#: URBI for Aibo's raw frames (``camera.format = 0``, ``BIN n YCbCr w h``, interleaved Y, Cb, Cr):
#: BT.601 studio range, Y 16-235 and Cb/Cr 16-240, as liburbi's converter decodes them (issue 18;
#: aibo-remote-interfaces.md 1.3 for the byte order).
URBI_YCBCR = YCbCrRange("ITU-R BT.601 studio range", (16, 235), (16, 240))
#: Tekkotsu's raw RawCam planes (Y, U = Cb, V = Cr): full range with no offset on Y, as its Java
#: monitor converts them (the JPEG formula, OpenCV's ``COLOR_BGR2YCrCb``).
TEKKOTSU_YCBCR = YCbCrRange("ITU-R BT.601 full range (JPEG)", (0, 255), (0, 255))


@dataclass(frozen=True, slots=True)
class AudioSpec:
    locator: str
    rate: int  # Hz
    bits: int
    channels: int
    buffer_bytes: int  # bytes per buffer on the wire

    @property
    def frames_per_buffer(self) -> int:
        return self.buffer_bytes // (self.channels * self.bits // 8)

    @property
    def buffer_duration(self) -> float:
        """Seconds of sound in one buffer (0.032 s for the microphones)."""
        return self.frames_per_buffer / self.rate


MICROPHONE = AudioSpec("PRM:/r1/c1/c2/c3/m1-Mic:M1", 16000, 16, 2, 2048)
# Sony's speaker is mono 8/16 kHz; URBI declares audio_out(16000, 16, 2) and mixes down [UNC].
SPEAKER = AudioSpec("PRM:/s1-Speaker:S1", 16000, 16, 1, 1024)
AUDIO = (MICROPHONE, SPEAKER)


@dataclass(frozen=True, slots=True)
class Timing:
    frame: float  # s: one OPEN-R motion/sensor frame
    frames_per_buffer: int
    cycle: float  # s: sensor and motion buffers, and the URBI work cycle [INF]

    @property
    def cycle_ms(self) -> int:
        return round(self.cycle * 1000)


TIMING = Timing(frame=0.008, frames_per_buffer=4, cycle=0.032)


@dataclass(frozen=True, slots=True)
class WalkModel:
    """The walk's speed model, shared by the driver (which turns m/s and rad/s into motion.u's
    step periods) and the emulator (which moves its robot by them).

    motion.u's Fourier walk covers a fixed stride per step period (``robot.walkspeed`` and
    ``robot.turnspeed``, ms; "the smaller the faster"), so speed is inversely proportional to the
    period, capped at the speed of the period of CMPack's ``walk.prm``:
    ``v = v_max * min(1, min_period / period)``. The maxima and the period are ``walk.prm``'s
    (``aibo-remote-interfaces.md`` section 5). [UNC on a real robot: motion.u's stride was never
    measured; calibrate these numbers on hardware.]
    """

    max_forward: float  # m/s
    max_backward: float  # m/s
    max_turn: float  # rad/s
    min_period: float  # s per step at full speed

    def max_speed(self, direction: float) -> float:
        """The maximum walking speed (m/s) ahead (``direction >= 0``) or backwards."""
        return self.max_forward if direction >= 0 else self.max_backward


WALK = WalkModel(max_forward=0.160, max_backward=0.156, max_turn=2.03, min_period=0.67)

_DEVICES: dict[str, Joint | Led | Sensor | Button] = {
    d.name: d for d in (*JOINTS, *LEDS, *SENSORS, *BUTTONS)
}
# compat.u aliases.
_ALIASES = {"distanceFar": "distance"}


def device(name: str) -> Joint | Led | Sensor | Button:
    """Look a device up by its URBI name (``headPan``, ``ledF3``, ``accelX``, ``backSensorM``).

    Raises :class:`~protocols.errors.UnknownName` (a ``KeyError``) if no ERS-7 device has that
    name (``name`` not a string included).
    """
    try:
        return _DEVICES[_ALIASES.get(name, name)]
    except (KeyError, TypeError):  # TypeError: an unhashable name
        raise UnknownName(
            f"no ERS-7 device named {name!r}; see protocols.ers7 (JOINTS, LEDS, SENSORS, BUTTONS)"
        ) from None


def joint(name: str) -> Joint:
    """Look a joint up by its URBI name.

    Raises :class:`~protocols.errors.UnknownName` (a ``KeyError``) if it is not a joint.
    """
    dev = device(name)
    if not isinstance(dev, Joint):
        names = [j.name for j in JOINTS]
        raise UnknownName(f"{name!r} is not an ERS-7 joint; the joints are {names}")
    return dev


def _unit(dev: str | Joint | Led | Sensor | Button) -> str:
    return (device(dev) if isinstance(dev, str) else dev).unit


def si_per_wire(dev: str | Joint | Led | Sensor | Button) -> float:
    """SI units per wire unit of ``dev``: ``to_si(dev, v) == v * si_per_wire(dev)``, for code
    that converts the same devices many times a second (look the factor up once)."""
    return _SI_PER_WIRE[_unit(dev)]


def to_si(dev: str | Joint | Led | Sensor | Button, wire_value: float) -> float:
    """URBI wire value (degrees, cm, raw...) of ``dev`` -> SI (radians, metres, raw...)."""
    return wire_value * _SI_PER_WIRE[_unit(dev)]


def to_wire(dev: str | Joint | Led | Sensor | Button, si_value: float) -> float:
    """SI value -> URBI wire value of ``dev``; the inverse of :func:`to_si`."""
    return si_value / _SI_PER_WIRE[_unit(dev)]


# OPEN-R reports angles in micro-radians, lengths in micrometres, accelerations in um/s^2
# (ODataFormats.h); Tekkotsu already uses radians, mm (IR) and m/s^2.
def openr_to_si(micro_units: int) -> float:
    """OPEN-R micro-units (urad, um, um/s^2) -> SI."""
    return micro_units * 1e-6


def si_to_openr(value: float) -> int:
    """SI -> OPEN-R micro-units, rounded."""
    return round(value * 1e6)
