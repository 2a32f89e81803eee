"""What every backend of the Robot API shares: :class:`StreamingRobot`.

A robot backend receives streams (sensor frames, camera frames, microphone chunks) on some
transport and sends commands on another. Everything between the caller and those two
transports is the same for every backend, and is written once here:

* the streams API over the latest frames: latest-wins slots for sensors and camera, a
  gap-checked fan-out for audio (:mod:`aibo_driver.streams`), and ``observe()`` through an
  :class:`~aibo_driver.observing.ObservationFeeder`;
* the command front end: argument checks and clamping (:mod:`aibo_driver.safety`), ``head()``
  in terms of ``set_joints()``, and the read-only refusal of a backend that takes no commands;
* time: lockstep robot time, the clock estimate otherwise, ``ping()`` and ``advance()``;
* the lifecycle: the context manager, an idempotent ``close()`` that stops the backend's
  threads, reconnecting with backoff and announcing it, and the counters in ``stats``.

A backend supplies the transport through a few hooks (the ``_send_*`` commands, ``_step``,
``_round_trip``, ``_shut_down``, ``_counters``) and whatever is its own (the e-stop's latch,
where the command expiry lives, the lease of a shared robot). Where the safety rules are
enforced is the backend's choice: :class:`~aibo_driver.robot.Robot` enforces them itself (e-stop,
rate limit, walk expiry); a ``link://`` client leaves them to the served Robot.
"""

from __future__ import annotations

import logging
import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Self, TypeVar

import numpy as np

from aibo_driver.clock import RobotClock
from aibo_driver.errors import AiboError, CorruptFrame, InvalidCommand, Timeout, Unsupported
from aibo_driver.observing import ObservationFeeder
from aibo_driver.safety import Backoff, check_sound, clamp_joints, clamp_led
from aibo_driver.streams import AudioStream, AudioSubscription, LatestSlot
from aibo_driver.types import AudioChunk, CameraFrame, HeldFrame, LinkStats, SensorFrame

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = ["StreamingRobot"]

T = TypeVar("T")


class StreamingRobot(ABC):
    """The shared part of every backend of :class:`~aibo_driver.api.RobotAPI` (see the module
    docstring). A StreamingRobot is a context manager; ``where`` names it in errors and logs
    (its URL), ``clock`` is its robot clock."""

    #: The embedded Emulator behind an ``emulator://`` URL (for fault injection), else None.
    emulator = None
    #: Why this backend takes no commands at all (a replay), or None.
    _read_only: str | None = None
    #: The message of :class:`Unsupported` when ``advance()`` is called in real time.
    _ADVANCE_NEEDS = "advance() needs a lockstep robot, not {url}"

    lockstep: bool

    def __init__(
        self,
        where: str,
        clock: RobotClock,
        *,
        sensors: LatestSlot[SensorFrame] | None = None,
        camera: LatestSlot[CameraFrame | HeldFrame] | None = None,
        audio: AudioStream | None = None,
        on_corrupt: Callable[[CorruptFrame], None] | None = None,
    ) -> None:
        self._where = where
        self.clock = clock
        self.on_reconnect: list[Callable[[int], None]] = []
        # Told of every LED command once sent: (name, value as clamped); a recorder's /leds.
        self.on_led: list[Callable[[str, float], None]] = []
        # the backend's own logger, so that a line keeps its name whichever class writes it
        self._log = logging.getLogger(type(self).__module__)
        self._sensors: LatestSlot[SensorFrame] = sensors if sensors is not None else LatestSlot()
        self._camera: LatestSlot[CameraFrame | HeldFrame] = (
            camera if camera is not None else LatestSlot()
        )
        self._audio = audio if audio is not None else AudioStream()
        self._audio_sub = self._audio.subscribe()
        self._feeder = ObservationFeeder(
            self._sensors, self._camera, self._audio, on_corrupt=on_corrupt
        )
        self._robot_now = 0.0  # lockstep: robot time after the last advance
        self._closing = False
        self._wake = threading.Condition()  # wakes the backend's threads (commands, closing)
        self._threads: list[threading.Thread] = []
        self._backoff = Backoff()
        self._reconnects = 0

    # ------------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Stop the backend's threads, the streams and the transport (idempotent): a robot
        stops walking and disconnects, a Link client leaves its server, a replay closes its
        file."""
        if self._closing:
            return
        self._closing = True
        with self._wake:
            self._wake.notify_all()
        for thread in self._threads:
            thread.join(timeout=5.0)
        self._shut_down()
        self._audio_sub.close()
        self._feeder.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def reconnects(self) -> int:
        """How many times the link was re-established since :meth:`open`."""
        return self._reconnects

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the counters: the transport's, and the streams' frames and chunks."""
        snap = self._counters()
        snap.connected = self.connected
        snap.reconnects = self._reconnects
        snap.audio_gaps = self._audio.gaps
        snap.audio_overflows = self._audio.overflows
        snap.camera_frames = self._camera.version
        snap.sensor_frames = self._sensors.version
        snap.audio_chunks = self._audio.chunks
        return snap

    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        """Start a daemon thread that :meth:`close` joins."""
        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        self._threads.append(thread)

    def _pause(self, seconds: float) -> None:
        """Sleep up to ``seconds`` on the backend's thread; :meth:`close` cuts it short."""
        with self._wake:
            if not self._closing:
                self._wake.wait(seconds)

    def _retry(self, attempt_once: Callable[[int], T | None]) -> tuple[T, int] | None:
        """Reconnect with backoff: call ``attempt_once(attempt)`` until it returns a value (it
        may raise :class:`AiboError` or return None to try again). Returns the value and the
        number of attempts, or None once closing."""
        attempt = 0
        while not self._closing:
            self._pause(self._backoff.next_delay())
            if self._closing:
                return None
            attempt += 1
            try:
                result = attempt_once(attempt)
            except AiboError as err:
                self._log.info(
                    "reconnect attempt %d to %s failed: %s", attempt, self._where, err
                )
                continue
            if result is not None:
                self._backoff.reset()
                return result, attempt
        return None

    def _announce_reconnect(self, attempt: int, reason: str | None, note: str = "") -> None:
        """Count a reconnect, log it and call every :attr:`on_reconnect` callback."""
        self._reconnects += 1
        self._log.warning(
            "reconnected to %s after %d attempt(s) (reconnect #%d; link had dropped: %s)%s",
            self._where,
            attempt,
            self._reconnects,
            reason,
            note,
        )
        for callback in list(self.on_reconnect):
            try:
                callback(self._reconnects)
            except Exception:
                self._log.exception("on_reconnect callback failed")

    # ------------------------------------------------------------------------ streams

    def sensors(self, timeout: float = 2.0) -> SensorFrame:
        """The latest sensor frame (waits up to ``timeout`` s for the very first one). While
        the link is down this stays the last frame received: check ``robot_time`` or
        :attr:`connected`. Raises :class:`~aibo_driver.errors.Timeout` if no frame arrived
        within ``timeout`` s."""
        frame = self._sensors.get()
        if frame is None:
            frame = self._sensors.wait_newer(0, timeout)
            if frame is None:
                raise Timeout("the first sensor frame", timeout, self._where)
        return frame

    def wait_sensors(self, timeout: float = 1.0) -> SensorFrame | None:
        """The next sensor frame that arrives after this call, None on timeout."""
        return self._sensors.wait_newer(self._sensors.version, timeout)

    def camera(self) -> CameraFrame | None:
        """The latest camera frame (latest wins), None if none arrived yet. With
        ``frames=fetch`` it is fetched from the robot now: raises
        :class:`~aibo_driver.errors.CorruptFrame` if that fails."""
        return _fetched(self._camera.get())

    def wait_camera(self, timeout: float = 1.0) -> CameraFrame | None:
        """The next camera frame that arrives after this call, None on timeout (raises as
        :meth:`camera`)."""
        return _fetched(self._camera.wait_newer(self._camera.version, timeout))

    def audio(self, timeout: float = 1.0) -> Iterator[AudioChunk]:
        """Iterate over the microphone chunks, oldest first: those queued since the last call,
        then each new one as it arrives. The iterator ends when no chunk arrives within
        ``timeout`` s (0: only what is queued now), so in real time it runs for as long as the
        robot streams. Chunks are never dropped silently: see :attr:`AudioChunk.gap`."""
        return self._audio_sub.iterate(timeout)

    def subscribe_audio(self, maxlen: int = 64) -> AudioSubscription:
        """A microphone queue of the caller's own, receiving every chunk from now on (its
        ``iterate(timeout)`` as :meth:`audio`; beyond ``maxlen`` chunks the oldest go, without a
        warning): for a viewer beside a program that reads :meth:`audio`. ``close()`` it."""
        return self._audio.subscribe(maxlen, warn=False)

    def observe(self) -> Observation:
        """Feed the latest streams to this robot's Perception and return its observation
        (latest sensors, latest camera, every audio chunk since the previous call)."""
        return self._feeder.observe()

    # ------------------------------------------------------------------------ time

    def time(self) -> float:
        """The current robot time (s): after the last advance in lockstep, else estimated."""
        if self.lockstep:
            return self._robot_now
        now = self.clock.now()
        return self._time_before_clock() if now is None else now

    def _time_before_clock(self) -> float:
        """Robot time before the clock has a sample: the newest frame's, else 0."""
        frame = self._sensors.get()
        return frame.robot_time if frame is not None else 0.0

    def ping(self, timeout: float = 2.0) -> float:
        """One round trip to the robot (s); also refines :attr:`clock`. Raises what the
        transport raises: :class:`~aibo_driver.errors.LinkLost` while the link is down,
        :class:`~aibo_driver.errors.Timeout` without an answer within ``timeout`` s."""
        sent, robot_time, received = self._round_trip(timeout)
        if math.isfinite(robot_time):
            self.clock.add_sample(sent, robot_time, received)
        return received - sent

    def advance(self, dt: float) -> float:
        """Lockstep only: advance robot time by ``dt`` s (whole ms) and wait until every stream
        message stamped up to then is in. Returns the new robot time. Raises
        :class:`~aibo_driver.errors.Unsupported` in real time and
        :class:`~aibo_driver.errors.InvalidCommand` unless ``dt`` is at least 1 ms."""
        if not self.lockstep:
            raise Unsupported(self._ADVANCE_NEEDS.format(url=self._where))
        if not (isinstance(dt, int | float) and math.isfinite(dt)) or round(dt * 1000) <= 0:
            raise InvalidCommand(f"advance() needs dt >= 0.001 s: {dt!r}")
        self._robot_now = self._step(float(dt))
        return self._robot_now

    # ------------------------------------------------------------------------ commands

    def _writable(self, command: str) -> None:
        """Refuse every command (but stop and estop) on a backend that takes none."""
        if self._read_only is not None:
            raise Unsupported(f"{command}() cannot run on {self._where}: {self._read_only}")

    def motors_on(self) -> None:
        """Power the joints (``motor on``). Raises
        :class:`~aibo_driver.errors.EStopActive` while the e-stop is latched,
        :class:`~aibo_driver.errors.LinkLost` while the link is down (its subclass
        :class:`~aibo_driver.errors.LinkStale` while a real-time robot has sent nothing for
        its stale bound), :class:`~aibo_driver.errors.Unsupported` on a read-only robot."""
        self._writable("motors_on")
        self._send_motors(True)

    def motors_off(self) -> None:
        """Relax every joint (``motor off``); allowed under the e-stop. Raises
        :class:`~aibo_driver.errors.LinkLost` while the link is down,
        :class:`~aibo_driver.errors.Unsupported` on a read-only robot."""
        self._writable("motors_off")
        self._send_motors(False)

    def set_joints(self, targets: dict[str, float], duration: float | None = 0.5) -> None:
        """Move joints (rad) to targets, clamped to the body model's limits, reaching them in
        ``duration`` s (None: as fast as the robot goes). Raises
        :class:`~aibo_driver.errors.InvalidCommand` for an unknown joint, a value that is not
        a finite number or a negative ``duration``, and what :meth:`motors_on` raises."""
        self._writable("set_joints")
        if duration is not None and not (
            isinstance(duration, int | float) and math.isfinite(duration) and duration >= 0
        ):
            raise InvalidCommand(f"duration must be >= 0 s or None: {duration!r}")
        self._send_joints(clamp_joints(targets), duration)

    def head(
        self,
        pan: float | None = None,
        tilt: float | None = None,
        neck: float | None = None,
        duration: float | None = 0.3,
    ) -> None:
        """Point the head (rad): ``pan`` (+ left), ``tilt`` (the nod joint), ``neck`` tilt.
        Raises what :meth:`set_joints` raises."""
        self._writable("head")
        targets = {
            name: value
            for name, value in (("headPan", pan), ("headTilt", tilt), ("neck", neck))
            if value is not None
        }
        if targets:
            self.set_joints(targets, duration)

    def walk(self, forward: float = 0.0, turn: float = 0.0) -> tuple[float, float]:
        """Walk at ``forward`` m/s and ``turn`` rad/s (+ counter-clockwise) until
        :attr:`command_expiry` s after the last call. Returns the speeds the walk realises.
        Raises :class:`~aibo_driver.errors.InvalidCommand` unless both are finite numbers,
        :class:`~aibo_driver.errors.RobotBusy` over the command rate limit, and what
        :meth:`motors_on` raises."""
        self._writable("walk")
        for name, value in (("forward", forward), ("turn", turn)):
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidCommand(f"walk {name} must be a finite number: {value!r}")
        return self._send_walk(float(forward), float(turn))

    def stop(self) -> None:
        """Stop walking and turning now (always allowed; nothing to do on a read-only robot).
        Raises :class:`~aibo_driver.errors.LinkLost` while the link is down, and
        :class:`~aibo_driver.errors.LinkStale` on a stale link, where the stop is sent all the
        same and runs as soon as the robot hears again."""
        if self._read_only is None:
            self._send_stop()

    def set_led(self, name: str, value: float) -> None:
        """Set an LED (0..1; on/off LEDs round), then call every :attr:`on_led` callback with
        the name and the value sent (a failing callback is logged, never raised). Raises
        :class:`~aibo_driver.errors.InvalidCommand` for an unknown LED or a value that is not
        a finite number, :class:`~aibo_driver.errors.LinkLost` while the link is down,
        :class:`~aibo_driver.errors.Unsupported` on a read-only robot."""
        self._writable("set_led")
        value = clamp_led(name, value)
        self._send_led(name, value)
        for callback in list(self.on_led):  # the one place LED commands go out
            try:
                callback(name, value)
            except Exception:
                self._log.exception("on_led callback failed")

    def play_sound(self, samples: np.ndarray, rate: int = 16000) -> float:
        """Queue mono int16 samples on the robot's speaker; returns the duration (s). Raises
        :class:`~aibo_driver.errors.InvalidCommand` unless ``samples`` is a non-empty mono
        int16 array and ``rate`` a positive int (Hz), and what :meth:`set_led` raises."""
        self._writable("play_sound")
        return self._send_sound(check_sound(samples, rate), rate)

    # ------------------------------------------------------------------------ transport hooks

    # A backend supplies the commands it can send; one without a command transport refuses
    # them (Unsupported), and a read-only one (``_read_only``) refuses before any check.

    def _refused(self, command: str) -> Unsupported:
        return Unsupported(f"{command}() cannot run on {self._where}: it takes no commands")

    def _send_motors(self, on: bool) -> None:
        """Power the motors on or off (motors on is a motion command, off is not)."""
        raise self._refused("motors_on" if on else "motors_off")

    def _send_joints(self, targets: dict[str, float], duration: float | None) -> None:
        """Move to clamped joint targets."""
        raise self._refused("set_joints")

    def _send_walk(self, forward: float, turn: float) -> tuple[float, float]:
        """Walk at finite speeds until the command expiry; the realised speeds."""
        raise self._refused("walk")

    def _send_stop(self) -> None:
        """Stop walking now."""
        raise self._refused("stop")

    def _send_led(self, name: str, value: float) -> None:
        """Set a known LED to a clamped value."""
        raise self._refused("set_led")

    def _send_sound(self, mono: np.ndarray, rate: int) -> float:
        """Play checked mono int16 samples at ``rate`` Hz; their duration (s)."""
        raise self._refused("play_sound")

    @abstractmethod
    def _step(self, dt: float) -> float:
        """Lockstep: advance the robot by ``dt`` (>= 1 ms) s; the new robot time."""

    @abstractmethod
    def _round_trip(self, timeout: float) -> tuple[float, float, float]:
        """One ping: (PC send time, robot time of the answer or NaN, PC receive time)."""

    @abstractmethod
    def _counters(self) -> LinkStats:
        """The transport's counters (the streams' counters are filled in by :attr:`stats`)."""

    @abstractmethod
    def _shut_down(self) -> None:
        """Close the transport, after the backend's threads have stopped."""

    @property
    @abstractmethod
    def connected(self) -> bool:
        """The robot is reachable right now."""

    @abstractmethod
    def estop(self) -> None:
        """Latch the e-stop."""

    @abstractmethod
    def release_estop(self) -> None:
        """Unlatch the e-stop."""

    @property
    @abstractmethod
    def estop_active(self) -> bool:
        """The e-stop is latched."""

    @property
    @abstractmethod
    def command_expiry(self) -> float:
        """Seconds a walk command lasts unless renewed."""


def _fetched(frame: CameraFrame | HeldFrame | None) -> CameraFrame | None:
    """A camera slot's frame with its bytes (a held one is fetched). Raises CorruptFrame."""
    return frame.fetch() if isinstance(frame, HeldFrame) else frame
