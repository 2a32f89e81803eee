"""What a recording and the live view add to a robot's streams: the emulator's ground truth,
touch events and LED commands.

:class:`Derived` is used by both :class:`~aibo_driver.recording.writer.Recorder` (when it reads
the robot itself) and :class:`~aibo_driver.view.publisher.StreamTap`:

* ``/tf`` (``foxglove.FrameTransforms``): where the robot, its head and camera, the ball, the
  speaker and the experimenter are, at most every ``pose_interval`` s of robot time (sampled
  with the camera frames), stamped with the world's own robot time. Known only on an embedded
  emulator in this process (``emulator://``, ``tekkotsu://`` embedded: ``robot.emulator``
  runs a function on its world, in its own thread); on a real robot, a child-process
  emulator, a ``link://`` or ``replay://`` robot there is no ground truth and no ``/tf``.
  Nothing of it goes over the robot's wire protocols.
* ``/touch`` (``aibo.Touch``): presses and releases of the head, chin and back sensors, from
  the sensor frames (:class:`~aibo_driver.perception.touch.TouchEdges`).
* ``/leds`` (``aibo.Led``): every LED command sent through this robot object's ``set_led``
  (its ``on_led`` hook), stamped with the robot's time when it went out. Commands another
  client sends (another program, a ``link://`` client of a served robot) are not seen here.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from aibo_driver.errors import AiboError, InvalidCommand
from aibo_driver.recording.messages import (
    LEDS_TOPIC,
    NS,
    TF_TOPIC,
    TOUCH_TOPIC,
    Record,
    ground_truth_record,
    led_record,
    to_ns,
    touch_record,
)
from protocols.errors import WrongState

if TYPE_CHECKING:
    from aibo_driver.api import RobotAPI
    from aibo_driver.types import CameraFrame, SensorFrame

__all__ = ["POSE_INTERVAL", "Derived", "ground_truth_reader"]

log = logging.getLogger(__name__)

#: Robot seconds between two ``/tf`` messages (10 Hz: the room moves slowly).
POSE_INTERVAL = 0.1
_WORLD_TIMEOUT = 2.0  # s to wait for the emulator's thread before a sample is skipped


def ground_truth_reader(robot: RobotAPI) -> Callable[[], Any] | None:
    """A function returning the emulator's ground truth now
    (:meth:`emulator.world.simulation.World.ground_truth`), or None where the pose is not
    known (anything but an emulator embedded in this process). The function raises
    ``TimeoutError`` if the emulator's thread has not answered within 2 s."""
    with_world = getattr(getattr(robot, "emulator", None), "with_world", None)
    if with_world is None:
        return None

    def read() -> Any:
        return with_world(lambda world: world.ground_truth(), timeout=_WORLD_TIMEOUT)

    return read


class Derived:
    """The ``/tf``, ``/touch`` and ``/leds`` records of ``robot`` (see the module docstring).
    :meth:`sensors` and :meth:`camera` return the records a frame brings; an LED command is
    handed to ``emit`` as it is sent (nothing is hooked without ``emit``). ``pose_interval``:
    robot seconds between ``/tf`` samples. Raises :class:`~aibo_driver.errors.InvalidCommand`
    if it is not a finite number > 0. Thread-safe; :meth:`close` unhooks the LEDs."""

    def __init__(
        self,
        robot: RobotAPI,
        *,
        emit: Callable[[Record], None] | None = None,
        pose_interval: float = POSE_INTERVAL,
    ) -> None:
        from aibo_driver.perception.touch import TouchEdges

        if not (isinstance(pose_interval, int | float) and 0 < pose_interval < math.inf):
            raise InvalidCommand(f"pose_interval must be a finite number > 0 s: {pose_interval!r}")
        self._robot = robot
        self._emit = emit
        self._lock = threading.Lock()
        self._edges = TouchEdges()
        self._truth = ground_truth_reader(robot)
        self._interval = round(pose_interval * NS)
        self._next_pose_ns = 0
        self._last_pose_ns = -1
        self._seq = dict.fromkeys((TF_TOPIC, TOUCH_TOPIC, LEDS_TOPIC), 0)
        self._last_led_ns = 0
        self.pose_errors = 0
        self._hooks = getattr(robot, "on_led", None) if emit is not None else None
        if self._hooks is not None:
            self._hooks.append(self._on_led)

    @property
    def pose_known(self) -> bool:
        """Whether this robot's ground truth is known (so ``/tf`` is published)."""
        return self._truth is not None

    def sensors(self, frame: SensorFrame) -> list[Record]:
        """The ``/touch`` records of ``frame``'s presses and releases. Raises what
        :meth:`TouchEdges.update <aibo_driver.perception.touch.TouchEdges.update>` raises."""
        with self._lock:
            records = []
            for edge in self._edges.update(frame):
                records.append(touch_record(edge, self._next_seq(TOUCH_TOPIC)))
            return records

    def camera(self, frame: CameraFrame) -> list[Record]:
        """The ``/tf`` record due with ``frame`` (one per ``pose_interval`` of robot time, when
        the pose is known), else nothing. A world that does not answer (a restarting emulator)
        is logged and skipped."""
        if self._truth is None:
            return []
        ns = to_ns(frame.robot_time)
        with self._lock:
            if ns < self._next_pose_ns:
                return []
            # on a grid of pose_interval (10 Hz on average, whatever the frame rate), never
            # catching up on a gap in the frames
            self._next_pose_ns = max(self._next_pose_ns + self._interval, ns - self._interval)
            while self._next_pose_ns <= ns:
                self._next_pose_ns += self._interval
        try:
            truth = self._truth()
        except (WrongState, TimeoutError) as err:  # stopped, restarting, or a stuck emulator
            self.pose_errors += 1
            log.debug("no ground truth now: %s", err)
            return []
        except Exception:  # a world that cannot say where it is must not stop the recording
            self.pose_errors += 1
            if self.pose_errors == 1:
                log.exception("no ground truth now")
            return []
        with self._lock:
            record = ground_truth_record(truth, self._seq[TF_TOPIC])
            if record.ns <= self._last_pose_ns:  # two samples of one world cycle
                return []
            self._last_pose_ns = record.ns
            self._seq[TF_TOPIC] += 1
            return [record]

    def _on_led(self, name: str, value: float) -> None:
        try:
            robot_time = max(0.0, float(self._robot.time()))
        except AiboError:
            return
        with self._lock:
            ns = max(to_ns(robot_time), self._last_led_ns)  # never back on the channel
            self._last_led_ns = ns
            record = led_record(ns / NS, name, value, self._next_seq(LEDS_TOPIC))
        if self._emit is not None:
            try:
                self._emit(record)
            except AiboError as err:  # the sink is closed: the command went out all the same
                log.debug("an LED command not recorded: %s", err)

    def _next_seq(self, topic: str) -> int:
        seq = self._seq[topic]
        self._seq[topic] = seq + 1
        return seq

    def close(self) -> None:
        """Stop hearing LED commands (idempotent)."""
        if self._hooks is not None:
            with contextlib.suppress(ValueError):
                self._hooks.remove(self._on_led)
            self._hooks = None
