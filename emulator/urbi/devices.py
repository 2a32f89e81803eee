"""URBI device semantics on top of the World: what ``headPan.val``, ``camera.val`` or
``robot.walk(2000)`` mean on URBI for Aibo 1.0, in wire units.

The World speaks SI; every conversion to and from URBI's units (degrees, cm) goes through
``ers7.to_wire`` / ``ers7.to_si``. Names come from the ERS-7 body model (``ers7.ini``), groups
from the memory stick's ``std.u`` / ``ers7.u``, walk helpers and their blocking times from
``motion.u``. Faults raise :class:`DeviceError`, which the server sends as a ``!!!`` line.
"""

from __future__ import annotations

import io
import math
import wave
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from emulator.errors import EmulatorError
from emulator.world.camera import Exposure, encode_jpeg, to_ycbcr
from protocols import ers7
from protocols.urbi import SAMPLE_SIGNED, SAMPLE_UNSIGNED, ImageMessage, SoundMessage
from protocols.urbi.syntax import Binary

if TYPE_CHECKING:
    from collections.abc import Callable

    from emulator.world.simulation import World

__all__ = ["CallResult", "DeviceError", "Devices", "Value"]


class DeviceError(EmulatorError):
    """A device access the robot would refuse; ``str(err)`` is the text after ``!!! ``. The kernel
    always answers it as that line; it never reaches a caller of the emulator."""


# A camera or microphone reading is the URBI message that carries it, stamped with the robot time
# of the capture and no tag; the kernel re-stamps it with its own time and the statement's tag.
Value = float | str | tuple | ImageMessage | SoundMessage  # tuple: an URBI list


@dataclass(frozen=True, slots=True)
class CallResult:
    """What a function call gives back: a value (or None), how long it blocks its statement,
    and the tag the blocking part runs under (motion.u runs the walk as ``walk: ...``) with what
    to do on the world when that tag is stopped."""

    value: Value | None = None
    wait_ms: float = 0.0
    tag: str | None = None
    on_stop: Callable[[], None] | None = None


_JOINTS = {j.name: j for j in ers7.JOINTS}
_LEDS = {d.name: d for d in ers7.LEDS}
_READ_ONLY = {d.name: d for d in (*ers7.SENSORS, *ers7.BUTTONS)}
_ALIASES = {"distanceFar": "distance"}  # compat.u
# Device.read's cache: a path as written -> (the path resolved, its device name, its attribute).
_RESOLVED: dict[tuple[str, ...], tuple[tuple[str, ...], str, str]] = {}
_RESOLVED_MAX = 4096  # names; a client inventing names must not grow it without bound
_UNKNOWN = object()  # Devices._quick: a path not looked at yet


def _per_wire(name: str, attr: str) -> float | None:
    """SI units per wire unit of a joint's or sensor's ``val``; None for anything else."""
    if attr != "val" or (name not in _JOINTS and name not in _READ_ONLY):
        return None
    return ers7.si_per_wire(_JOINTS.get(name) or _READ_ONLY[name])


def _groups() -> dict[str, tuple[str, ...]]:
    """std.u and ers7.u joint groups, plus ``motor``/``motors`` (compat.u: group motor {motors})."""
    legs = {f"leg{s}": tuple(f"leg{s}{j}" for j in (1, 2, 3)) for s in ("RF", "LF", "RH", "LH")}
    groups: dict[str, tuple[str, ...]] = dict(legs)
    groups["legs"] = tuple(n for s in ("RF", "LF", "RH", "LH") for n in legs[f"leg{s}"])
    for j in (1, 2, 3):
        groups[f"leg{j}"] = tuple(f"leg{s}{j}" for s in ("RF", "LF", "RH", "LH"))
        groups[f"legF{j}"] = (f"legRF{j}", f"legLF{j}")
        groups[f"legH{j}"] = (f"legRH{j}", f"legLH{j}")
        groups[f"legR{j}"] = (f"legRF{j}", f"legRH{j}")
        groups[f"legL{j}"] = (f"legLF{j}", f"legLH{j}")
        groups[f"legE{j}"] = (f"legLH{j}", f"legRF{j}")
        groups[f"legO{j}"] = (f"legLF{j}", f"legRH{j}")
    groups["head"] = ("neck", "headPan", "headTilt", "mouth")
    groups["tail"] = ("tailPan", "tailTilt")
    groups["ears"] = ("earR", "earL")
    all_joints = tuple(j.name for j in ers7.JOINTS)
    groups["motor"] = groups["motors"] = all_joints
    groups["ledF"] = tuple(f"ledF{i}" for i in range(1, 15))
    groups["ledHead"] = ("modeR", "modeG", "modeB", "ledHC", "ledHW")
    groups["ledBW"] = ("ledBFW", "ledBMW", "ledBRW")
    groups["ledBC"] = ("ledBFC", "ledBMC", "ledBRC")
    return groups


GROUPS = _groups()
# motion.u: sit/stand move the head in 1 s, then the body in 2 s.
_POSTURE_MS = 3000.0
# Camera settings the kernel accepts besides format/jpegfactor/resolution: (default, allowed).
# reconstruct (build the 416x320 Y image from the wavelet bands) is off unless a client sets it.
_CAMERA_KNOBS = {
    "shutter": (1, (1, 2, 3)),
    "gain": (3, (1, 2, 3)),
    "wb": (1, (1, 2, 3)),
    "reconstruct": (0, (0, 1)),
}
# Frames kept for emulator.frame(ms): the last ones taken, and the newest at the end of each of
# the last advances (a pipelined driver asks for it behind the advance computed ahead).
_EXPOSURES_KEPT = 8
_ADVANCES_KEPT = 4
# A frame taken: the camera settings then (format, resolution, jpegfactor) and the exposure.
_Taken = tuple[tuple[int, int, int], Exposure]
# std.u's camera.xfov / camera.yfov, in degrees like every URBI angle.
_CAMERA_FOV_DEG = dict(zip(("xfov", "yfov"), map(math.degrees, ers7.CAMERA.fov), strict=True))
_SOFT_OBJECTS = frozenset(("camera", "micro", "speaker", "robot", "emulator", *GROUPS))
# std.u: ``foreach dev in group hardware { alias $(dev) $(dev+".val") }``.
_HARDWARE = frozenset((*_JOINTS, *_LEDS, *_READ_ONLY, "camera", "micro", "speaker"))


def _number(value: Value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DeviceError(f"{what} needs a number")
    return float(value)


class Devices:
    """The device namespace of one robot (shared by all connections, as in the kernel)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.camera_format = ers7.CAMERA.default_format
        self.camera_jpegfactor = ers7.CAMERA.default_jpegfactor
        self.camera_resolution = ers7.CAMERA.default_resolution
        self.camera_knobs = {k: d for k, (d, _) in _CAMERA_KNOBS.items()}
        self.walkspeed_ms = 1000.0  # motion.u: robot.walkspeed = 1s
        self.turnspeed_ms = 1000.0
        self.variables: dict[tuple[str, ...], Value] = {}
        self._camera_cache: tuple[_Taken, ImageMessage] | None = None  # the last developed
        # The last frames taken, by robot ms, and the newest at the end of the last advances.
        self._exposures: dict[int, _Taken] = {}
        self._kept: dict[int, _Taken] = {}
        self._micro_cache: tuple[int, SoundMessage] | None = None
        # Paths as written -> their shortcut reader or None (see quick_reader).
        self._quick: dict[tuple[str, ...], Callable[[], float] | None] = {}

    # ------------------------------------------------------------------------- names

    @staticmethod
    def resolve(path: tuple[str, ...]) -> tuple[str, ...]:
        """Apply std.u's ``alias dev dev.val`` and compat.u's ``distanceFar``."""
        head = _ALIASES.get(path[0], path[0])
        if len(path) == 1 and head in _HARDWARE:
            return (head, "val")
        return (head, *path[1:])

    # ------------------------------------------------------------------------- reads

    def read(self, path: tuple[str, ...]) -> Value:
        quick = self.quick_reader(path)
        if quick is not None:
            return quick()
        path, name, attr = self._resolved(path)
        w = self.world
        if name in _JOINTS:  # (each joint's and sensor's val has a quick reader)
            joint = _JOINTS[name]
            if attr == "valn":
                lo, hi = joint.range_deg
                return (ers7.to_wire(joint, w.joint(name)) - lo) / (hi - lo)
            if attr == "load":
                return 1.0 if w.load(name) else 0.0
        elif name in _LEDS and attr == "val":
            return float(w.led(name))
        elif name == "camera":
            return self._read_camera(attr)
        elif name == "micro" and attr == "val":
            return self._micro()
        elif name == "speaker" and attr in ("remain", "playing"):
            remain_ms = w.speaker_remaining * 1000.0
            return remain_ms if attr == "remain" else float(remain_ms > 0)
        elif name == "robot" and attr in ("walkspeed", "turnspeed"):
            return self.walkspeed_ms if attr == "walkspeed" else self.turnspeed_ms
        elif name in GROUPS and attr in ("val", "load"):
            raise DeviceError(f"reading a whole group is not supported: {'.'.join(path)}")
        elif name not in _SOFT_OBJECTS and path in self.variables:
            return self.variables[path]
        raise DeviceError(f"Unknown identifier: {'.'.join(path)}")

    @staticmethod
    def _resolved(path: tuple[str, ...]) -> tuple[tuple[str, ...], str, str]:
        """(the path resolved, its device name, its attribute), cached: scripts read the same
        few names every cycle."""
        resolved = _RESOLVED.get(path)
        if resolved is None:
            full = Devices.resolve(path)
            resolved = (full, full[0], ".".join(full[1:]))
            if len(_RESOLVED) < _RESOLVED_MAX:
                _RESOLVED[path] = resolved
        return resolved

    def quick_reader(self, path: tuple[str, ...]) -> Callable[[], float] | None:
        """For the reads a driver repeats every cycle (34 of them: each joint's and sensor's
        ``val``), a function giving what :meth:`read` gives, without its lookups; None for
        other paths. Those names always mean the same device: no variable can shadow them."""
        quick = self._quick.get(path, _UNKNOWN)
        if quick is _UNKNOWN:
            quick = self._make_quick(*self._resolved(path)[1:])
            if len(self._quick) < _RESOLVED_MAX:
                self._quick[path] = quick
        return quick  # type: ignore[return-value]

    def _make_quick(self, name: str, attr: str) -> Callable[[], float] | None:
        """A joint's or sensor's ``val`` reader, in wire units: the world's SI value divided by
        the SI per wire unit, as ``ers7.to_wire`` divides (so the very same float)."""
        per_wire = _per_wire(name, attr)
        if per_wire is None:
            return None
        w = self.world
        value = w.joint if name in _JOINTS else w.sensor

        def quick() -> float:
            return value(name) / per_wire

        return quick

    def quick_list(self, paths: list[tuple[str, ...]]) -> Callable[[], tuple[float, ...]] | None:
        """For a sensor loop's list of joints' and sensors' ``val``: a function giving the
        tuple their quick readers give one by one, from one look at the world
        (:meth:`World.read_many`); None if any path is something else."""
        names, per_wires = [], []
        for path in paths:
            _, name, attr = self._resolved(path)
            per_wire = _per_wire(name, attr)
            if per_wire is None:
                return None
            names.append(name)
            per_wires.append(per_wire)
        key, read_many = tuple(names), self.world.read_many

        def read() -> tuple[float, ...]:
            return tuple([v / p for v, p in zip(read_many(key), per_wires, strict=True)])

        return read

    def _read_camera(self, attr: str) -> Value:
        if attr == "val":
            return self._camera()
        if attr == "format":
            return float(self.camera_format)
        if attr == "jpegfactor":
            return float(self.camera_jpegfactor)
        if attr == "resolution":
            return float(self.camera_resolution)
        if attr in ("width", "height"):
            w, h = ers7.CAMERA.resolutions[self.camera_resolution]
            return float(w if attr == "width" else h)
        if attr in self.camera_knobs:
            return float(self.camera_knobs[attr])
        if attr in _CAMERA_FOV_DEG:
            return _CAMERA_FOV_DEG[attr]
        raise DeviceError(f"Unknown identifier: camera.{attr}")

    def _camera(self) -> ImageMessage:
        """One frame in the current format; taken and rendered once per robot time and setting."""
        now = self.world.time_ms
        return self._develop(now, self._expose(now))

    def _expose(self, now: int) -> _Taken:
        """The frame taken at robot time ``now`` in the current settings (taken on the first
        ask: ``camera.val`` and ``emulator.expose()`` in one cycle share it)."""
        settings = (self.camera_format, self.camera_resolution, self.camera_jpegfactor)
        taken = self._exposures.get(now)
        if taken is None or taken[0] != settings:
            width, height = ers7.CAMERA.resolutions[self.camera_resolution]
            taken = (settings, self.world.expose(width, height))
            self._exposures.pop(now, None)
            self._exposures[now] = taken
            while len(self._exposures) > _EXPOSURES_KEPT:
                del self._exposures[next(iter(self._exposures))]
        return taken

    def keep_frame(self) -> None:
        """Keep the newest frame taken past the last few (the kernel calls it as an advance
        ends: a pipelined driver asks for that frame behind the next advance, however many
        frames that one takes)."""
        if self._exposures:
            now = next(reversed(self._exposures))
            self._kept[now] = self._exposures[now]
            while len(self._kept) > _ADVANCES_KEPT:
                del self._kept[next(iter(self._kept))]

    def _develop(self, when: int, taken: _Taken) -> ImageMessage:
        """The URBI image of an exposure taken at robot time ``when``, stamped with that time."""
        cache = self._camera_cache
        if cache is not None and cache[0] is taken:
            return cache[1]
        (fmt, _, jpegfactor), shot = taken
        bgr = self.world.develop(shot)
        if ers7.CAMERA.formats[fmt] == "jpeg":
            value = ImageMessage(when, None, "jpeg", shot.width, shot.height,
                                 encode_jpeg(bgr, jpegfactor))
        else:
            value = ImageMessage(when, None, "YCbCr", shot.width, shot.height, to_ycbcr(bgr))
        self._camera_cache = (taken, value)
        return value

    def _frame(self, ms: float) -> ImageMessage:
        """``emulator.frame(ms)``: the image of the frame taken at robot time ``ms`` (by
        ``emulator.expose()`` or ``camera.val``), byte for byte what ``camera.val`` sent or
        would have sent then: one of the last 8 taken, or the newest at the end of one of the
        last 4 advances."""
        when = int(ms) if math.isfinite(ms) and ms.is_integer() else None
        taken = None if when is None else self._exposures.get(when) or self._kept.get(when)
        if taken is None:
            kept = ", ".join(str(t) for t in sorted({*self._kept, *self._exposures})) or "none"
            raise DeviceError(f"emulator.frame: no frame taken at {ms:g} ms (kept: {kept})")
        return self._develop(when, taken)

    def _micro(self) -> SoundMessage:
        """The latest 32 ms of stereo sound: always 2048 bytes (manual 4.1.6)."""
        now = self.world.time_ms
        if self._micro_cache is not None and self._micro_cache[0] == now:
            return self._micro_cache[1]
        frames = np.asarray(self.world.microphone(), dtype="<i2")
        mic = ers7.MICROPHONE
        value = SoundMessage(
            now, None, "raw", mic.channels, mic.rate, mic.bits, SAMPLE_SIGNED, frames.tobytes()
        )
        self._micro_cache = (now, value)
        return value

    # ------------------------------------------------------------------------- writes

    def assign(
        self, path: tuple[str, ...], value: Value | Binary, modifiers: dict[str, float]
    ) -> float:
        """Set ``path``; returns how many ms the statement blocks (``time:``/``speed:``)."""
        path = self.resolve(path)
        name, attr = path[0], ".".join(path[1:])
        if name in GROUPS and attr in ("val", "load"):
            waits = [self.assign((member, attr), value, modifiers) for member in GROUPS[name]]
            return max(waits, default=0.0)
        if isinstance(value, Binary):
            if (name, attr) != ("speaker", "val"):
                raise DeviceError(f"{'.'.join(path)} does not take binary data")
            self._play(value.params, value.data)
            return 0.0
        for mod in modifiers:
            if mod not in ("time", "speed", "smooth"):
                raise DeviceError(f"the {mod}: modifier is not supported by the emulator")
        w = self.world
        if name in _JOINTS and attr in ("val", "valn"):
            joint = _JOINTS[name]
            wire = _number(value, name)
            if attr == "valn":
                lo, hi = joint.range_deg
                wire = lo + wire * (hi - lo)
            return self._move(joint, wire, modifiers)
        if name in _JOINTS and attr == "load":
            w.set_load(name, _number(value, f"{name}.load") != 0)
            return 0.0
        if name in _LEDS and attr == "val":
            w.set_led(name, min(max(_number(value, name), 0.0), 1.0))
            return modifiers.get("time", 0.0)
        if name in _READ_ONLY:
            raise DeviceError(f"{name} is a sensor and cannot be assigned")
        if name == "camera":
            self._set_camera(attr, value)
            return 0.0
        if name == "robot" and attr in ("walkspeed", "turnspeed"):
            period = _number(value, f"robot.{attr}")
            if period <= 0:
                raise DeviceError(f"robot.{attr} must be > 0 ms")
            if attr == "walkspeed":
                self.walkspeed_ms = period
            else:
                self.turnspeed_ms = period
            return 0.0
        if name in _SOFT_OBJECTS or name in _LEDS or name in _JOINTS:
            raise DeviceError(f"Unknown identifier: {'.'.join(path)}")
        if isinstance(value, ImageMessage | SoundMessage):
            raise DeviceError("binary values cannot be stored in variables")
        self.variables[path] = value
        return 0.0

    def _move(self, joint: ers7.Joint, wire: float, modifiers: dict[str, float]) -> float:
        """Send a joint toward ``wire`` (degrees; 0/1 for the ears) and say how long it takes."""
        target = ers7.to_si(joint, wire)
        duration_ms = modifiers.get("time", modifiers.get("smooth"))
        if duration_ms is not None:
            duration_ms = max(duration_ms, 0.0)
            self.world.set_joint(joint.name, target, duration=duration_ms / 1000.0)
            return duration_ms
        if "speed" in modifiers:
            speed = ers7.to_si(joint, modifiers["speed"])  # wire units per second
            if speed <= 0:
                raise DeviceError("speed: must be > 0")
            lo, hi = joint.range
            distance = abs(min(max(target, lo), hi) - self.world.joint(joint.name))
            self.world.set_joint(joint.name, target, speed=speed)
            return distance / speed * 1000.0
        self.world.set_joint(joint.name, target)
        return 0.0

    def _set_camera(self, attr: str, value: Value) -> None:
        number = _number(value, f"camera.{attr}")
        if attr == "format":
            if number not in ers7.CAMERA.formats:
                raise DeviceError("camera.format must be 0 (YCbCr) or 1 (JPEG)")
            self.camera_format = int(number)
        elif attr == "jpegfactor":
            self.camera_jpegfactor = int(min(max(number, 0), 100))
        elif attr == "resolution":
            if number not in ers7.CAMERA.resolutions:
                raise DeviceError("camera.resolution must be 0, 1 or 2")
            self.camera_resolution = int(number)
        elif attr in self.camera_knobs:
            if number not in _CAMERA_KNOBS[attr][1]:
                allowed = [str(a) for a in _CAMERA_KNOBS[attr][1]]
                choices = f"{', '.join(allowed[:-1])} or {allowed[-1]}"
                raise DeviceError(f"camera.{attr} must be {choices}")
            self.camera_knobs[attr] = int(number)  # accepted; the renderer ignores it
        else:
            raise DeviceError(f"Unknown identifier: camera.{attr}")

    def _play(self, params: tuple[Any, ...], data: bytes) -> None:
        """``speaker.val = BIN n raw ch rate bits fmt`` or ``BIN n wav`` into the room."""
        if params[:1] == ("wav",):
            try:
                with wave.open(io.BytesIO(data)) as wav:
                    channels, rate = wav.getnchannels(), wav.getframerate()
                    bits, fmt = wav.getsampwidth() * 8, SAMPLE_UNSIGNED
                    pcm = wav.readframes(wav.getnframes())
            except (wave.Error, EOFError) as exc:
                raise DeviceError(f"speaker: not a PCM wav file ({exc})") from None
            if bits == 16:
                fmt = SAMPLE_SIGNED  # RIFF: 8-bit is unsigned, 16-bit signed
        elif params[:1] == ("raw",) and len(params) == 5:
            try:
                channels, rate, bits, fmt = (int(p) for p in params[1:])
            except (TypeError, ValueError):
                raise DeviceError("speaker: BIN raw needs channels rate bits format") from None
            pcm = data
        else:
            raise DeviceError("speaker: expected BIN <n> raw <ch> <rate> <bits> <fmt> or wav")
        if (rate, bits) not in ((16000, 16), (8000, 8)):
            raise DeviceError("Aibo can only handle 16K16B or 8K8B sound")
        if channels not in (1, 2) or fmt not in (SAMPLE_SIGNED, SAMPLE_UNSIGNED):
            raise DeviceError("speaker: 1 or 2 channels, sample format 1 or 2")
        frame = channels * bits // 8
        if len(pcm) % frame:
            raise DeviceError(f"speaker: {len(pcm)} bytes is not a whole number of frames")
        if bits == 16:
            samples = np.frombuffer(pcm, dtype="<u2" if fmt == SAMPLE_UNSIGNED else "<i2")
            samples = samples.astype(np.int32) - (32768 if fmt == SAMPLE_UNSIGNED else 0)
        else:
            samples = np.frombuffer(pcm, dtype=np.uint8 if fmt == SAMPLE_UNSIGNED else np.int8)
            samples = (samples.astype(np.int32) - (128 if fmt == SAMPLE_UNSIGNED else 0)) * 256
        samples = samples.astype(np.int16)
        self.world.play(samples.reshape(-1, 2) if channels == 2 else samples, rate)

    # ------------------------------------------------------------------------- commands

    def switch(self, path: tuple[str, ...], action: str) -> None:
        """``motor on`` / ``legs off`` / ``headPan switch``: set or toggle ``.load``."""
        name = path[0] if len(path) == 1 else None
        members = GROUPS.get(name, (name,) if name in _JOINTS else None) if name else None
        if not members:
            raise DeviceError(f"Unknown identifier: {'.'.join(path)}")
        for member in members:
            if member not in _JOINTS:
                raise DeviceError(f"{name} has no motors to switch")
            on = not self.world.load(member) if action == "switch" else action == "on"
            self.world.set_load(member, on)

    def call(self, path: tuple[str, ...], args: list[Value]) -> CallResult:
        """A function of the stick's scripts: ``power()``, ``robot.walk(ms)``..."""
        name = ".".join(path)
        w = self.world
        if name == "power" and not args:
            return CallResult(float(w.battery))
        if name in ("robot.walk", "robot.turn") and len(args) == 1:
            ms = _number(args[0], name)
            if name == "robot.walk":
                w.walk(ms / 1000.0, period=self.walkspeed_ms / 1000.0)
                return CallResult(wait_ms=abs(ms), tag="walk", on_stop=w.stop_walk)
            w.turn(ms / 1000.0, period=self.turnspeed_ms / 1000.0)
            return CallResult(wait_ms=abs(ms), tag="turn", on_stop=w.stop_turn)
        if name == "emulator.expose" and not args:  # emulator-only (lockstep fetching)
            now = w.time_ms
            self._expose(now)
            return CallResult(float(now))
        if name == "emulator.frame" and len(args) == 1:
            return CallResult(self._frame(_number(args[0], name)))
        if name in ("robot.sit", "robot.stand") and not args:
            (w.sit if name == "robot.sit" else w.stand)()
            return CallResult(wait_ms=_POSTURE_MS)
        raise DeviceError(f"Unknown identifier: {name}")
