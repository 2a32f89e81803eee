"""The Robot: one API over any backend, in SI units, radians and robot time.

Threads: the backend's reader thread decodes everything the robot sends and drops it into the
streams (latest-wins slots for sensors and camera, a gap-checked fan-out for audio); one
supervisor thread pings (clock and keep-alive), renews or expires walking (see
:mod:`aibo_driver.safety`) and reconnects with backoff when the link drops. User calls send
directly on the caller's thread.

Time: in real time the safety clock is the robot clock estimate; in lockstep it is the robot
time of the last :meth:`Robot.advance`, so a brain that thinks for a long PC-time never sees its
walk expire mid-step, and expiry happens exactly in robot time.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from aibo_driver.api import RobotAPI
from aibo_driver.clock import RobotClock
from aibo_driver.errors import (
    AiboError,
    CorruptFrame,
    InvalidCommand,
    LinkLost,
    Timeout,
    Unsupported,
)
from aibo_driver.observing import ObservationFeeder
from aibo_driver.safety import Backoff, MotionAction, Safety, check_sound, clamp_joints, clamp_led
from aibo_driver.streams import AudioStream, LatestSlot
from aibo_driver.types import CameraFrame, LinkStats, SensorFrame
from aibo_driver.urbi import Backend, open_backend
from aibo_driver.urbi.backend import Pending, UrbiConnection, pong_time
from aibo_driver.urbi.session import (
    AudioData,
    BannerDone,
    Battery,
    Event,
    Fault,
    RobotErrorEvent,
    Unsolicited,
)
from aibo_driver.url import RobotUrl, parse_url, scheme_of
from protocols import ers7
from protocols.urbi import Message, NumberMessage

if TYPE_CHECKING:
    from aibo_driver.perception.perceiver import Observation

__all__ = ["Robot", "connect"]

log = logging.getLogger(__name__)
_CLOCK_SEED_PINGS = 5
# Schemes whose robot is not an URBI connection: scheme -> module with its own connect().
_OTHER_BACKENDS = {"link": ".link.client", "replay": ".recording.replay"}


def connect(
    url: str,
    *,
    expiry: float | None = None,
    on_reconnect: Callable[[int], None] | None = None,
    timeout: float = 5.0,
) -> RobotAPI:
    """Connect to a robot URL and return a ready robot (see :class:`~aibo_driver.api.RobotAPI`).

    ``urbi://host[:port]`` and ``emulator://[?...]`` give a :class:`Robot`; ``link://host:port``
    (a robot shared by ``aibo serve``) and ``replay://file.mcap`` (a recording) give the same
    API from :mod:`aibo_driver.link.client` and :mod:`aibo_driver.recording.replay`.
    ``expiry`` overrides the command expiry (s; default 0.5 or the URL's ``expiry=``);
    ``on_reconnect(count)`` is called after every automatic reconnect.
    """
    scheme = scheme_of(url)  # BadUrl for an unknown scheme, naming the ones there are
    if scheme in _OTHER_BACKENDS:
        module = importlib.import_module(_OTHER_BACKENDS[scheme], __package__)
        return module.connect(url, expiry=expiry, on_reconnect=on_reconnect, timeout=timeout)
    parsed = parse_url(url)
    backend = open_backend(parsed)
    try:
        robot = Robot(backend, parsed, expiry=expiry, connect_timeout=timeout)
    except BaseException:
        backend.close()
        raise
    if on_reconnect is not None:
        robot.on_reconnect.append(on_reconnect)
    try:
        robot.open()
    except BaseException:
        robot.close()
        raise
    return robot


class Robot:
    """A connected ERS-7. Use :func:`connect`; a Robot is a context manager."""

    def __init__(
        self,
        backend: Backend,
        url: RobotUrl,
        *,
        expiry: float | None = None,
        connect_timeout: float = 5.0,
        ping_interval: float = 1.0,
        link_timeout: float = 3.0,
    ) -> None:
        self.url = url
        self.lockstep = url.lockstep
        self._backend = backend
        self._connect_timeout = connect_timeout
        self._ping_interval = ping_interval
        self._link_timeout = link_timeout
        self.safety = Safety(expiry=expiry if expiry is not None else url.expiry)
        self.clock = RobotClock(rate=backend.rate)
        self.on_reconnect: list[Callable[[int], None]] = []
        self._stats = LinkStats()
        self._sensors: LatestSlot[SensorFrame] = LatestSlot()
        self._camera: LatestSlot[CameraFrame] = LatestSlot()
        self._audio = AudioStream()
        self._audio_sub = self._audio.subscribe()
        self._conn: UrbiConnection | None = None
        self._down_reason: str | None = None
        self._closing = False
        self._wake = threading.Condition()
        self._robot_now = 0.0  # lockstep: robot time after the last advance
        self._advancing = False
        self._ping: Pending | None = None
        self._backoff = Backoff()
        self._supervisor: threading.Thread | None = None
        self._feeder = ObservationFeeder(
            self._sensors, self._camera, self._audio, on_corrupt=self._corrupt_frame
        )

    # ------------------------------------------------------------------------ lifecycle

    def open(self) -> None:
        """Make the first connection (errors propagate) and start the supervisor thread."""
        self._conn = self._establish()
        self._stats.connected = True
        self._supervisor = threading.Thread(
            target=self._supervise, name="aibo-supervisor", daemon=True
        )
        self._supervisor.start()
        if self.lockstep:
            self.advance(ers7.TIMING.cycle)  # one cycle, so that every stream has data

    def close(self) -> None:
        """Stop walking, stop the streams and disconnect (idempotent)."""
        if self._closing:
            return
        self._closing = True
        with self._wake:
            self._wake.notify_all()
        if self._supervisor is not None:
            self._supervisor.join(timeout=5.0)
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(AiboError):
                conn.stop_motion()
                conn.stop_streams()
            conn.close()
        self._audio_sub.close()
        self._feeder.close()
        self._backend.close()
        self._stats.connected = False
        log.info("disconnected from %s", self.url.text)

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        conn = self._conn
        return conn is not None and conn.alive and self._down_reason is None

    @property
    def reconnects(self) -> int:
        return self._stats.reconnects

    @property
    def emulator(self):
        """The embedded Emulator behind an ``emulator://`` URL (for fault injection), else None."""
        return getattr(self._backend, "emulator", None)

    @property
    def command_expiry(self) -> float:
        """Seconds a walk command lasts unless renewed."""
        return self.safety.expiry

    @command_expiry.setter
    def command_expiry(self, seconds: float) -> None:
        if not (isinstance(seconds, int | float) and 0.05 <= seconds <= 10.0):
            raise InvalidCommand(f"command_expiry must be 0.05..10 s: {seconds!r}")
        with self.safety.lock:
            self.safety.deadman.expiry = float(seconds)
            self.safety.deadman.lead = min(self.safety.deadman.lead, seconds / 2)

    # ------------------------------------------------------------------------ streams

    def sensors(self, timeout: float = 2.0) -> SensorFrame:
        """The latest sensor frame (waits up to ``timeout`` s for the very first one). While
        the link is down this stays the last frame received: check ``robot_time`` or
        :attr:`connected`."""
        frame = self._sensors.get()
        if frame is None:
            frame = self._sensors.wait_newer(0, timeout)
            if frame is None:
                raise Timeout("the first sensor frame", timeout, self.url.text)
        return frame

    def camera(self) -> CameraFrame | None:
        """The latest camera frame (latest wins), None if none arrived yet."""
        return self._camera.get()

    def configure_camera(self, fmt: str = "jpeg", resolution: int = 0) -> None:
        """Switch the camera stream to ``fmt`` ("jpeg" | "YCbCr") at ``resolution`` (0: 208x160,
        1: 104x80, 2: 52x40); frames already in flight keep the old setting."""
        if fmt not in ("jpeg", "YCbCr") or resolution not in ers7.CAMERA.resolutions:
            raise InvalidCommand(
                f"camera format must be jpeg or YCbCr and resolution one of "
                f"{sorted(ers7.CAMERA.resolutions)}: {fmt!r}, {resolution!r}"
            )
        conn = self._connection()
        self.safety.admit("configure_camera", self._now(), motion=False)
        conn.configure_camera(fmt, resolution, self.url.fps)
        self.url = dataclasses.replace(self.url, camera=fmt, resolution=resolution)

    def wait_camera(self, timeout: float = 1.0) -> CameraFrame | None:
        """The next camera frame that arrives after this call, None on timeout."""
        return self._camera.wait_newer(self._camera.version, timeout)

    def wait_sensors(self, timeout: float = 1.0) -> SensorFrame | None:
        """The next sensor frame that arrives after this call, None on timeout."""
        return self._sensors.wait_newer(self._sensors.version, timeout)

    def audio(self, timeout: float = 1.0) -> Iterator:
        """Iterate over the microphone chunks, oldest first: those queued since the last call,
        then each new one as it arrives. The iterator ends when no chunk arrives within
        ``timeout`` s (0: only what is queued now), so in real time it runs for as long as the
        robot streams. Chunks are never dropped silently: see :attr:`AudioChunk.gap`."""
        return self._audio_sub.iterate(timeout)

    def observe(self) -> Observation:
        """Feed the latest streams to the Robot's Perception and return its observation."""
        return self._feeder.observe()

    def _corrupt_frame(self, err: CorruptFrame) -> None:
        self._stats.protocol_errors += 1

    # ------------------------------------------------------------------------ time

    def time(self) -> float:
        """The current robot time (s): after the last advance in lockstep, else estimated."""
        if self.lockstep:
            return self._robot_now
        now = self.clock.now()
        conn = self._conn
        if now is None:
            return conn.session.latest_time if conn is not None else 0.0
        return now

    def ping(self, timeout: float = 2.0) -> float:
        """One round trip to the robot (s); also refines :attr:`clock`."""
        sent, robot_time, received = self._connection().ping(timeout)
        self.clock.add_sample(sent, robot_time, received)
        return received - sent

    def advance(self, dt: float) -> float:
        """Lockstep only: advance robot time by ``dt`` s (whole ms) and wait until every stream
        message stamped up to then is in. Returns the new robot time."""
        if not self.lockstep:
            raise Unsupported(
                f"advance() needs a lockstep emulator (emulator://?lockstep=1), not {self.url.text}"
            )
        ms = round(dt * 1000)
        if not (isinstance(dt, int | float) and math.isfinite(dt)) or ms <= 0:
            raise InvalidCommand(f"advance() needs dt >= 0.001 s: {dt!r}")
        conn = self._connection()
        with self.safety.lock:
            action = self.safety.deadman.poll(self._robot_now, horizon=ms / 1000.0)
            if action.kind != "none":
                conn.walk(action)
        self._advancing = True
        try:
            self._robot_now = conn.advance(ms, timeout=10.0 + 5.0 * ms / 1000.0)
        finally:
            self._advancing = False
        return self._robot_now

    def _now(self) -> float:
        """The safety clock: robot time (lockstep: of the last advance)."""
        return self.time()

    # ------------------------------------------------------------------------ commands

    def _connection(self) -> UrbiConnection:
        conn = self._conn
        if conn is None or not conn.alive or self._down_reason is not None:
            raise LinkLost(self.url.text, self._down_reason or "not connected")
        return conn

    def motors_on(self) -> None:
        """Power the joints (``motor on``). Refused while the e-stop is latched."""
        conn = self._connection()
        self.safety.admit("motors_on", self._now())
        conn.motors(True)

    def motors_off(self) -> None:
        """Relax every joint (``motor off``). Always allowed."""
        conn = self._connection()
        self.safety.admit("motors_off", self._now(), motion=False)
        conn.motors(False)

    def set_joints(self, targets: dict[str, float], duration: float | None = 0.5) -> None:
        """Move joints (rad) to targets, clamped to the body model's limits, reaching them in
        ``duration`` s (None: as fast as the robot goes)."""
        if duration is not None and not (math.isfinite(duration) and duration >= 0):
            raise InvalidCommand(f"duration must be >= 0 s or None: {duration!r}")
        safe = clamp_joints(targets)
        conn = self._connection()
        self.safety.admit("set_joints", self._now())
        conn.set_joints(safe, duration)

    def head(
        self,
        pan: float | None = None,
        tilt: float | None = None,
        neck: float | None = None,
        duration: float | None = 0.3,
    ) -> None:
        """Point the head (rad): ``pan`` (+ left), ``tilt`` (the nod joint), ``neck`` tilt."""
        targets = {
            name: value
            for name, value in (("headPan", pan), ("headTilt", tilt), ("neck", neck))
            if value is not None
        }
        if targets:
            self.set_joints(targets, duration)

    def walk(self, forward: float = 0.0, turn: float = 0.0) -> tuple[float, float]:
        """Walk at ``forward`` m/s and ``turn`` rad/s (+ counter-clockwise) until
        :attr:`command_expiry` s after the last call. Returns the speeds the walk realises."""
        for name, value in (("forward", forward), ("turn", turn)):
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise InvalidCommand(f"walk {name} must be a finite number: {value!r}")
        conn = self._connection()
        with self.safety.lock:
            now = self._now()
            self.safety.admit("walk", now)
            fwd, trn = conn.quantize_walk(float(forward), float(turn))
            action = self.safety.deadman.command(fwd, trn, now)
            conn.walk(action)
        if not self.lockstep:  # in lockstep advance() runs the deadman, not the supervisor
            with self._wake:
                self._wake.notify_all()
        return fwd, trn

    def stop(self) -> None:
        """Stop walking and turning now (always allowed)."""
        conn = self._connection()
        with self.safety.lock:
            self.safety.deadman.clear()
            conn.walk(MotionAction("stop"))

    def set_led(self, name: str, value: float) -> None:
        """Set an LED (0..1; on/off LEDs round)."""
        safe = clamp_led(name, value)
        conn = self._connection()
        self.safety.admit("set_led", self._now(), motion=False)
        conn.set_led(name, safe)

    def play_sound(self, samples: np.ndarray, rate: int = 16000) -> float:
        """Queue mono int16 samples on the robot's speaker; returns the duration (s)."""
        mono = check_sound(samples, rate)
        target = ers7.SPEAKER.rate
        if rate != target:  # the ERS-7 speaker plays 16 kHz
            from aibo_driver.pcaudio.sound import (
                to_robot_speaker,  # band-limited resampling, loaded when needed
            )

            mono = to_robot_speaker(mono, rate)
        conn = self._connection()
        self.safety.admit("play_sound", self._now(), motion=False)
        conn.play(np.repeat(mono[:, None], 2, axis=1))  # URBI's speaker takes stereo
        return mono.size / target

    def estop(self) -> None:
        """Latch the e-stop: stop all motion and cut motor power; motion is refused until
        :meth:`release_estop`. The latch holds even if the link is down (and is re-applied on
        reconnect)."""
        self.safety.latch_estop()
        log.warning("e-stop latched")
        conn = self._conn
        if conn is not None and conn.alive:
            try:
                conn.estop()
            except LinkLost:
                log.warning("e-stop: link down; motors will be cut on reconnect")

    def release_estop(self) -> None:
        """Unlatch the e-stop. Motors stay off until :meth:`motors_on`."""
        self.safety.estop.release()
        log.warning("e-stop released")

    @property
    def estop_active(self) -> bool:
        return self.safety.estop.latched

    # ------------------------------------------------------------------------ diagnostics

    def request(self, expr: str, timeout: float = 2.0) -> Message:
        """Evaluate one raw URBI expression and return the reply (for tools and tests)."""
        return self._connection().request(expr, timeout)

    def read(self, device: str, timeout: float = 2.0) -> float:
        """Read ``device.val`` now and convert it to SI (rad, m, m/s^2, raw)."""
        try:
            ers7.device(device)
        except KeyError as err:
            raise InvalidCommand(err.args[0]) from None
        msg = self.request(f"{device}.val", timeout)
        if not isinstance(msg, NumberMessage):
            raise Unsupported(f"{device}.val is not a number: {msg!r}")
        return ers7.to_si(device, msg.value)

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the link counters."""
        s = self._stats
        conn = self._conn
        snap = LinkStats(**{k: getattr(s, k) for k in s.__slots__})
        snap.banner = list(s.banner)
        snap.connected = self.connected
        if conn is not None and self._down_reason is None:  # a dropped one is counted in s
            snap.bytes_received = s.bytes_received + conn.bytes_received
            snap.messages = s.messages + conn.messages
        snap.audio_gaps = self._audio.gaps
        snap.audio_overflows = self._audio.overflows
        snap.camera_frames = self._camera.version
        snap.sensor_frames = self._sensors.version
        snap.audio_chunks = self._audio.chunks
        return snap

    # ------------------------------------------------------------------------ internals

    def _on_event(self, event: Event) -> None:
        """Reader thread: route one decoded event."""
        if isinstance(event, SensorFrame):
            self.clock.observe_stamp(event.robot_time, event.received)
            self._sensors.put(event)
        elif isinstance(event, CameraFrame):
            self._camera.put(event)
        elif isinstance(event, AudioData):
            self._audio.publish(event.robot_time, event.samples, event.rate, event.received)
        elif isinstance(event, Battery):
            log.debug("battery at %.0f %%", event.level * 100)
        elif isinstance(event, Fault):
            self._stats.protocol_errors += 1
            self._stats.last_error = event.text
            count = self._stats.protocol_errors
            if count <= 20 or count % 100 == 0:  # a noisy link must not flood the log
                log.warning("%s (%d so far)", event.text, count)
        elif isinstance(event, RobotErrorEvent):
            self._stats.robot_errors += 1
            self._stats.last_error = f"{event.tag}: {event.text}"
            log.warning("robot error on %s: %s", event.tag, event.text)
        elif isinstance(event, Unsolicited):
            self._stats.unsolicited += 1
            log.debug("unsolicited: %r", event.message)
        elif isinstance(event, BannerDone):
            self._stats.kernel_id = event.kernel_id
            self._stats.banner = list(event.banner)

    def _establish(self) -> UrbiConnection:
        """One connection: banner, safe state, clock, streams."""
        holder: list[UrbiConnection] = []
        conn = self._backend.connect(
            self._on_event, lambda reason: self._link_down(holder, reason), self._connect_timeout
        )
        holder.append(conn)
        try:
            conn.stop_motion()  # a fresh link never inherits motion
            if self.safety.estop.latched:
                conn.estop()
            self.clock.reset()
            for _ in range(_CLOCK_SEED_PINGS):
                sent, robot_time, received = conn.ping(self._link_timeout)
                self.clock.add_sample(sent, robot_time, received)
            self._robot_now = conn.session.latest_time  # a restarted robot starts again
            conn.start_streams(self.url.camera, self.url.resolution, self.url.fps)
        except BaseException:
            conn.close()
            raise
        return conn

    def _link_down(self, holder: list[UrbiConnection], reason: str) -> None:
        """Any thread: the link of ``holder[0]`` dropped."""
        if not holder or holder[0] is not self._conn or self._closing:
            return
        self._stats.bytes_received += holder[0].bytes_received
        self._stats.messages += holder[0].messages
        self.safety.link_lost()
        self._down_reason = reason
        self._stats.connected = False
        with self._wake:
            self._wake.notify_all()

    def _supervise(self) -> None:
        next_ping = time.monotonic() + self._ping_interval
        while not self._closing:
            try:
                if self._down_reason is not None:
                    self._reconnect()
                    next_ping = time.monotonic() + self._ping_interval
                    continue
                next_ping = self._keepalive(next_ping)
                wait = max(0.0, next_ping - time.monotonic())
                if not self.lockstep:
                    wait = min(wait, self._service_walk())
            except Exception:  # never let the supervisor die: it is the deadman
                log.exception("supervisor error")
                wait = 0.1
            with self._wake:
                if not self._closing:
                    self._wake.wait(wait)

    def _service_walk(self) -> float:
        """Renew or expire the walk; returns seconds (PC) until this is needed again."""
        conn = self._conn
        with self.safety.lock:
            now = self._now()
            action = self.safety.deadman.poll(now)
            if action.kind != "none" and conn is not None:
                with contextlib.suppress(LinkLost):
                    conn.walk(action)
            wake = self.safety.deadman.next_wakeup()
        if wake is None:
            return 1.0
        return max(0.0, (wake - now) / self.clock.rate)

    def _keepalive(self, next_ping: float) -> float:
        """Ping once a second; a ping unanswered for ``link_timeout`` s means the link is dead."""
        conn = self._conn
        ping = self._ping
        now = time.monotonic()
        if ping is not None and ping.done.is_set():
            if ping.message is not None:
                with contextlib.suppress(AiboError, ValueError):
                    self.clock.add_sample(ping.sent, pong_time(ping.message), ping.received)
            self._ping = ping = None
        if ping is not None and now - ping.sent > self._link_timeout and not self._advancing:
            self._ping = None
            if conn is not None:
                log.warning("no pong for %.1f s: declaring the link dead", now - ping.sent)
                holder = [conn]
                conn.close()
                self._link_down(holder, f"no reply to ping for {self._link_timeout:.1f} s")
            return now
        if now >= next_ping and ping is None and conn is not None and conn.alive:
            with contextlib.suppress(LinkLost):
                self._ping = conn.submit_ping()
            return now + self._ping_interval
        return next_ping if now < next_ping else now + 0.1

    def _reconnect(self) -> None:
        old, self._conn = self._conn, None
        if old is not None:
            old.close()
        self._ping = None
        reason = self._down_reason
        attempt = 0
        while not self._closing:
            delay = self._backoff.next_delay()
            with self._wake:
                self._wake.wait(delay)
            if self._closing:
                return
            attempt += 1
            try:
                conn = self._establish()
            except AiboError as err:
                log.info("reconnect attempt %d to %s failed: %s", attempt, self.url.text, err)
                continue
            if self._closing:
                conn.close()
                return
            self._backoff.reset()
            self._conn = conn
            self._down_reason = None
            self._stats.connected = True
            self._stats.reconnects += 1
            log.warning(
                "reconnected to %s after %d attempt(s) (reconnect #%d; link had dropped: %s); "
                "motion stays stopped until a fresh command",
                self.url.text,
                attempt,
                self._stats.reconnects,
                reason,
            )
            for callback in list(self.on_reconnect):
                try:
                    callback(self._stats.reconnects)
                except Exception:
                    log.exception("on_reconnect callback failed")
            return
