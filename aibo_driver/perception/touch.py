"""Touch: the press and release of the head, chin and back sensors, from the sensor stream.

One place for the rule: a touch pad (head, back) is pressed at or above Sony's
``on_threshold`` and released again below its ``off_threshold`` (SONY-MI7 §3.2, the
hysteresis of :class:`protocols.ers7.Button`); the chin is a switch. :func:`pad_pressed` is
what :class:`~aibo_driver.perception.perceiver.Perception` applies to the pads, and
:class:`TouchEdges` turns a stream of :class:`~aibo_driver.types.SensorFrame` s into
:class:`TouchEdge` events (the recording's and the live view's ``/touch``). Pure: no OpenCV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from aibo_driver.errors import InvalidCommand
from aibo_driver.types import SensorFrame
from protocols import ers7

__all__ = ["CHIN", "TOUCH_PADS", "TOUCH_SENSORS", "TouchEdge", "TouchEdges", "pad_pressed"]

#: The electrostatic pads (raw AD in ``SensorFrame.touch``).
TOUCH_PADS: tuple[str, ...] = tuple(b.name for b in ers7.BUTTONS if b.kind == "touch")
# By name (ers7.device raises for a name the ERS-7 does not have), not by position in BUTTONS.
_HEAD = ers7.device("headSensor").name
#: The chin switch (in ``SensorFrame.buttons``, a bool).
CHIN = ers7.device("chinSensor").name
#: Every sensor a person touches: the head pad, the chin switch, then the back pads.
TOUCH_SENSORS: tuple[str, ...] = (_HEAD, CHIN, *(p for p in TOUCH_PADS if p != _HEAD))
# Sony's hysteresis per pad: (off below, on at or above).
_THRESHOLDS = {n: (ers7.device(n).off_threshold, ers7.device(n).on_threshold) for n in TOUCH_PADS}


def pad_pressed(name: str, value: float, was: bool) -> bool:
    """Whether the pad ``name`` reading ``value`` (raw AD) is pressed, given that it ``was``:
    on at >= its on-threshold, off again below its off-threshold. Raises ``KeyError`` for a
    name that is not a pad."""
    off, on = _THRESHOLDS[name]
    return value >= (off if was else on)


@dataclass(frozen=True, slots=True)
class TouchEdge:
    """One press (``pressed`` True) or release of ``sensor`` at ``robot_time`` (s): ``value``
    is the reading that changed it (raw AD for a pad, 0/1 for the chin), ``held`` the seconds
    since the press (a release only; None for a press)."""

    robot_time: float
    sensor: str
    pressed: bool
    value: float
    held: float | None = None


class TouchEdges:
    """The edge detector: :meth:`update` with each sensor frame gives the presses and releases
    it brings. Every sensor starts released (so one already pressed in the first frame is a
    press then). A reading missing from a frame, or not finite, leaves that sensor as it was; a
    frame older than the newest one seen changes nothing (times never go back on ``/touch``)."""

    def __init__(self) -> None:
        self._pressed = dict.fromkeys(TOUCH_SENSORS, False)
        self._since: dict[str, float] = {}
        self._last = -math.inf
        self.stale = 0  # frames ignored because they were older than one seen

    @property
    def pressed(self) -> dict[str, bool]:
        """Each sensor's state after the last frame (a copy)."""
        return dict(self._pressed)

    def update(self, frame: SensorFrame) -> list[TouchEdge]:
        """The presses and releases ``frame`` brings, in :data:`TOUCH_SENSORS` order. Raises
        :class:`~aibo_driver.errors.InvalidCommand` (and changes nothing) if ``frame`` is not a
        SensorFrame, its robot time is not a finite number >= 0, or a reading of a touch sensor
        is not a number (pads) or a bool (the chin)."""
        if not isinstance(frame, SensorFrame):
            raise InvalidCommand(f"TouchEdges takes SensorFrames, got {type(frame).__name__}")
        t = frame.robot_time
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t) or t < 0:
            raise InvalidCommand(f"a sensor frame's robot time must be finite and >= 0: {t!r}")
        readings: dict[str, float] = {}
        for name in TOUCH_SENSORS:
            source = frame.buttons if name == CHIN else frame.touch
            if name not in source:
                continue
            value = source[name]
            if name == CHIN:
                if not isinstance(value, bool):
                    raise InvalidCommand(f"{CHIN} must be true/false: {value!r}")
            elif isinstance(value, bool) or not isinstance(value, int | float):
                raise InvalidCommand(f"{name} must be a number (raw AD): {value!r}")
            if math.isfinite(value):
                readings[name] = float(value)
        if t < self._last:
            self.stale += 1
            return []
        self._last = float(t)
        edges: list[TouchEdge] = []
        for name, value in readings.items():
            was = self._pressed[name]
            now = bool(value) if name == CHIN else pad_pressed(name, value, was)
            if now == was:
                continue
            self._pressed[name] = now
            if now:
                self._since[name] = float(t)
                edges.append(TouchEdge(float(t), name, True, value))
            else:
                held = round(float(t) - self._since.pop(name, float(t)), 9)  # whole ns
                edges.append(TouchEdge(float(t), name, False, value, held))
        return edges
