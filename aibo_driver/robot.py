"""The Robot: one API over any backend, in SI units, radians and robot time.

Threads: the backend's reader thread decodes everything the robot sends and drops it into the
streams (latest-wins slots for sensors and camera, a gap-checked fan-out for audio); one
supervisor thread pings (clock and keep-alive), renews or expires walking (see
:mod:`aibo_driver.safety`) and reconnects with backoff when the link drops. User calls send
directly on the caller's thread.

Stale link: in real time the robot streams a sensor frame every 32 ms, so a link that carried
nothing for the stale bound (``stale=``, default 0.3 s) is stale long before the ping times out:
commands raise :class:`~aibo_driver.errors.LinkStale` instead of vanishing into the silence,
:attr:`Robot.connected` is False, the walk intent is dropped (a stop is queued, which the robot
runs as soon as it hears again) and nothing renews it. If the stream comes back, commands work
again on the same connection; if the ping times out first, the link is lost and reconnected.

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
import time
from collections.abc import Callable

import numpy as np

from aibo_driver import tekkotsu, urbi
from aibo_driver.api import RobotAPI
from aibo_driver.base import StreamingRobot
from aibo_driver.clock import RobotClock
from aibo_driver.errors import (
    AiboError,
    CorruptFrame,
    InvalidCommand,
    LinkLost,
    LinkStale,
    Unsupported,
)
from aibo_driver.safety import MotionAction, Safety
from aibo_driver.tekkotsu.backend import TekkotsuBackend, TekkotsuConnection
from aibo_driver.types import CameraFrame, HeldFrame, LinkStats, SensorFrame
from aibo_driver.urbi import Backend
from aibo_driver.urbi.backend import Pending, UrbiConnection
from aibo_driver.urbi.session import (
    AudioData,
    BannerDone,
    Battery,
    Event,
    Exposed,
    Fault,
    RobotErrorEvent,
    Unsolicited,
)
from aibo_driver.url import RobotUrl, parse_url, scheme_of
from protocols import ers7
from protocols.urbi import Message, NumberMessage

__all__ = ["Robot", "connect"]

log = logging.getLogger(__name__)
_CLOCK_SEED_PINGS = 5
# Schemes whose robot is not an URBI connection: scheme -> module with its own connect().
_OTHER_BACKENDS = {"link": ".link.client", "replay": ".recording.replay"}
# What the Robot talks through: an URBI connection or a Tekkotsu robot's sockets (the same calls).
Connection = UrbiConnection | TekkotsuConnection


def open_backend(url: RobotUrl) -> Backend | TekkotsuBackend:
    """The backend of a parsed robot URL, by the firmware it speaks (an ``emulator://`` one
    starts its emulator now). Raises :class:`~aibo_driver.errors.BadUrl` for bad emulator
    options."""
    if url.firmware == "tekkotsu":
        return tekkotsu.open_backend(url)
    return urbi.open_backend(url)


def connect(
    url: str,
    *,
    expiry: float | None = None,
    on_reconnect: Callable[[int], None] | None = None,
    timeout: float = 5.0,
) -> RobotAPI:
    """Connect to a robot URL and return a ready robot (see :class:`~aibo_driver.api.RobotAPI`).

    ``urbi://host[:port]``, ``tekkotsu://host[:port]`` and ``emulator://[?...]`` give a
    :class:`Robot`; ``link://host:port`` (a robot shared by ``aibo serve``) and
    ``replay://file.mcap`` (a recording) give the same API from :mod:`aibo_driver.link.client`
    and :mod:`aibo_driver.recording.replay`.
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


class Robot(StreamingRobot):
    """A connected ERS-7. Use :func:`connect`; a Robot is a context manager.

    ``stale`` overrides the URL's stale-link bound (s of silence, 0: never; ignored in
    lockstep). Raises :class:`~protocols.errors.BadArgument` if it is negative.
    """

    _ADVANCE_NEEDS = "advance() needs a lockstep emulator (emulator://?lockstep=1), not {url}"

    def __init__(
        self,
        backend: Backend | TekkotsuBackend,
        url: RobotUrl,
        *,
        expiry: float | None = None,
        connect_timeout: float = 5.0,
        ping_interval: float = 1.0,
        link_timeout: float = 3.0,
        stale: float | None = None,
    ) -> None:
        super().__init__(url.text, RobotClock(rate=backend.rate), on_corrupt=self._corrupt_frame)
        self.url = url
        self.lockstep = url.lockstep
        self._backend = backend
        self._connect_timeout = connect_timeout
        self._ping_interval = ping_interval
        self._link_timeout = link_timeout
        self._advance_timeout = 0.0  # lockstep: the last advance's (see _step)
        if stale is None:
            stale = url.stale
        if url.lockstep or stale == 0:
            stale = None
        elif isinstance(stale, int | float) and backend.rate < 1.0:
            stale /= backend.rate  # a slowed emulator streams every 32 ms of robot time
        self.safety = Safety(expiry=expiry if expiry is not None else url.expiry, stale=stale)
        self._stats = LinkStats()
        self._conn: Connection | None = None
        self._down_reason: str | None = None
        self._advancing = False
        self._ping: Pending | None = None

    # ------------------------------------------------------------------------ lifecycle

    def open(self) -> None:
        """Make the first connection and start the supervisor thread. Raises what connecting
        raises (:class:`~aibo_driver.errors.LinkLost`, :class:`~aibo_driver.errors.Timeout`,
        :class:`~aibo_driver.errors.ProtocolError`)."""
        self._conn = self._establish()
        self._stats.connected = True
        self._spawn("aibo-supervisor", self._supervise)
        if self.lockstep:
            self.advance(ers7.TIMING.cycle)  # one cycle, so that every stream has data

    def _shut_down(self) -> None:
        """Stop walking, stop the streams and disconnect (the supervisor has stopped)."""
        conn, self._conn = self._conn, None
        if conn is not None:
            with contextlib.suppress(AiboError):
                conn.stop_motion()
                conn.stop_streams()
            conn.close()
        self._backend.close()
        self._stats.connected = False
        log.info("disconnected from %s", self.url.text)

    @property
    def connected(self) -> bool:
        """The connection is up (not dropped, not closed) and not stale."""
        conn = self._conn
        return (
            conn is not None
            and conn.alive
            and self._down_reason is None
            and not self.safety.stale.stale(conn.last_rx, time.monotonic())
        )

    @property
    def data_age(self) -> float | None:
        """Seconds (PC) since anything arrived from the robot; None while not connected."""
        conn = self._conn
        if conn is None or not conn.alive or self._down_reason is not None:
            return None
        return max(0.0, time.monotonic() - conn.last_rx)

    @property
    def stale_after(self) -> float | None:
        """Seconds of silence after which the link is stale; None: never (lockstep)."""
        return self.safety.stale.bound

    @property
    def emulator(self):
        """The embedded Emulator behind an ``emulator://`` URL (for fault injection), else None."""
        return getattr(self._backend, "emulator", None)

    @property
    def command_expiry(self) -> float:
        """Seconds a walk command lasts unless renewed. Setting it raises
        :class:`~aibo_driver.errors.InvalidCommand` outside 0.05..10 s."""
        return self.safety.expiry

    @command_expiry.setter
    def command_expiry(self, seconds: float) -> None:
        if not (isinstance(seconds, int | float) and 0.05 <= seconds <= 10.0):
            raise InvalidCommand(f"command_expiry must be 0.05..10 s: {seconds!r}")
        with self.safety.lock:
            self.safety.deadman.expiry = float(seconds)
            self.safety.deadman.lead = min(self.safety.deadman.lead, seconds / 2)

    # ------------------------------------------------------------------------ streams

    def configure_camera(self, fmt: str = "jpeg", resolution: int = 0) -> None:
        """Switch the camera stream to ``fmt`` ("jpeg" | "YCbCr") at ``resolution`` (0: 208x160,
        1: 104x80, 2: 52x40); frames already in flight keep the old setting. Raises
        :class:`~aibo_driver.errors.InvalidCommand` for another format or resolution and
        :class:`~aibo_driver.errors.LinkLost` while the link is down."""
        if fmt not in ("jpeg", "YCbCr") or resolution not in ers7.CAMERA.resolutions:
            raise InvalidCommand(
                f"camera format must be jpeg or YCbCr and resolution one of "
                f"{sorted(ers7.CAMERA.resolutions)}: {fmt!r}, {resolution!r}"
            )
        conn = self._admitted("configure_camera", motion=False)
        conn.configure_camera(fmt, resolution, self.url.fps)
        self.url = dataclasses.replace(self.url, camera=fmt, resolution=resolution)

    def _corrupt_frame(self, err: CorruptFrame) -> None:
        self._stats.protocol_errors += 1

    # ------------------------------------------------------------------------ time

    def _time_before_clock(self) -> float:
        conn = self._conn
        return conn.session.latest_time if conn is not None else 0.0

    def _round_trip(self, timeout: float) -> tuple[float, float, float]:
        return self._connection().ping(timeout)

    def _step(self, dt: float) -> float:
        ms = round(dt * 1000)
        conn = self._connection()
        with self.safety.lock:
            action = self.safety.deadman.poll(self._robot_now, horizon=ms / 1000.0)
            if action.kind != "none":
                conn.walk(action)
        self._advancing = True
        self._advance_timeout = 10.0 + 5.0 * ms / 1000.0  # a pipelined fetch waits behind it
        try:
            return conn.advance(ms, timeout=self._advance_timeout)
        finally:
            self._advancing = False

    def _now(self) -> float:
        """The safety clock: robot time (lockstep: of the last advance)."""
        return self.time()

    # ------------------------------------------------------------------------ commands

    def _connection(self) -> Connection:
        conn = self._conn
        if conn is None or not conn.alive or self._down_reason is not None:
            raise LinkLost(self.url.text, self._down_reason or "not connected")
        return conn

    def _admitted(self, command: str, motion: bool = True) -> Connection:
        """The connection, once it is fresh and the safety rules admit ``command`` now."""
        conn = self._fresh()
        self.safety.admit(command, self._now(), motion=motion)
        return conn

    def _fresh(self) -> Connection:
        """The connection, unless it is down (:class:`LinkLost`) or stale (:class:`LinkStale`)."""
        conn = self._connection()
        if self._notice_stale(conn):
            bound = self.safety.stale.bound or 0.0
            raise LinkStale(self.url.text, time.monotonic() - conn.last_rx, bound)
        return conn

    def _notice_stale(self, conn: Connection) -> bool:
        """Any thread: whether ``conn`` carried nothing for longer than the stale bound. The
        first notice drops the walk intent and queues a stop: the robot cannot be told anything
        now, but TCP keeps the order, so it stops as soon as it hears again."""
        watch = self.safety.stale
        if watch.bound is None:
            return False
        heard, now = conn.last_rx, time.monotonic()
        with self.safety.lock:
            since = watch.since
            stale, changed = watch.update(heard, now)
            if not changed:
                return stale
            if not stale:
                silence = heard - since if since is not None else 0.0
                log.info("link to %s fresh again after %.2f s of silence", self.url.text, silence)
                return False
            action = self.safety.deadman.stop()  # the intent goes; a stop if it was walking
            walking = action.kind == "stop"
            log.warning(
                "nothing from %s for %.2f s: link stale%s",
                self.url.text,
                now - heard,
                "; walk stopped" if walking else "",
            )
            if walking:
                with contextlib.suppress(LinkLost):
                    conn.walk(action)
        return True

    def _send_motors(self, on: bool) -> None:
        self._admitted("motors_on" if on else "motors_off", motion=on).motors(on)

    def _send_joints(self, targets: dict[str, float], duration: float | None) -> None:
        self._admitted("set_joints").set_joints(targets, duration)

    def _send_walk(self, forward: float, turn: float) -> tuple[float, float]:
        conn = self._fresh()
        with self.safety.lock:
            now = self._now()
            self.safety.admit("walk", now)
            fwd, trn = conn.quantize_walk(forward, turn)
            action = self.safety.deadman.command(fwd, trn, now)
            conn.walk(action)
        if not self.lockstep:  # in lockstep advance() runs the deadman, not the supervisor
            with self._wake:
                self._wake.notify_all()
        return fwd, trn

    def _send_stop(self) -> None:
        conn = self._connection()
        with self.safety.lock:
            self.safety.deadman.clear()
            conn.walk(MotionAction("stop"))  # even when stale: it runs once the robot hears
        self._fresh()  # LinkStale: the robot has not heard it yet

    def _send_led(self, name: str, value: float) -> None:
        self._admitted("set_led", motion=False).set_led(name, value)

    def _send_sound(self, mono: np.ndarray, rate: int) -> float:
        target = ers7.SPEAKER.rate
        if rate != target:  # the ERS-7 speaker plays 16 kHz
            from aibo_driver.pcaudio.sound import (
                to_robot_speaker,  # band-limited resampling, loaded when needed
            )

            mono = to_robot_speaker(mono, rate)
        conn = self._admitted("play_sound", motion=False)
        conn.play(np.repeat(mono[:, None], 2, axis=1))  # URBI's speaker takes stereo
        return mono.size / target

    def estop(self) -> None:
        """Latch the e-stop: stop all motion and cut motor power; motion is refused until
        :meth:`release_estop`. The latch holds even if the link is down (and is re-applied on
        reconnect). Never raises for a lost link."""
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
        """The e-stop is latched."""
        return self.safety.estop.latched

    # ------------------------------------------------------------------------ diagnostics

    def request(self, expr: str, timeout: float = 2.0) -> Message:
        """Evaluate one raw URBI expression and return the reply (for tools and tests).
        Raises :class:`~aibo_driver.errors.LinkLost` while the link is down and
        :class:`~aibo_driver.errors.Timeout` without a reply within ``timeout`` s."""
        return self._connection().request(expr, timeout)

    def read(self, device: str, timeout: float = 2.0) -> float:
        """Read ``device.val`` now and convert it to SI (rad, m, m/s^2, raw). Raises
        :class:`~aibo_driver.errors.InvalidCommand` for a device the ERS-7 lacks,
        :class:`~aibo_driver.errors.Unsupported` if the robot answers no number, and what
        :meth:`request` raises."""
        try:
            ers7.device(device)
        except KeyError as err:
            raise InvalidCommand(err.args[0]) from None
        conn = self._connection()
        if isinstance(conn, TekkotsuConnection):  # no request/reply: its WorldState stream
            return conn.read(device, timeout)
        msg = self.request(f"{device}.val", timeout)
        if not isinstance(msg, NumberMessage):
            raise Unsupported(f"{device}.val is not a number: {msg!r}")
        return ers7.to_si(device, msg.value)

    def _counters(self) -> LinkStats:
        s = self._stats
        conn = self._conn
        snap = LinkStats(**{k: getattr(s, k) for k in s.__slots__})
        snap.banner = list(s.banner)
        if conn is not None and self._down_reason is None:  # a dropped one is counted in s
            snap.bytes_received = s.bytes_received + conn.bytes_received
            snap.messages = s.messages + conn.messages
        return snap

    # ------------------------------------------------------------------------ internals

    def _on_event(self, event: Event) -> None:
        """Reader thread: route one decoded event."""
        if isinstance(event, SensorFrame):
            self.clock.observe_stamp(event.robot_time, event.received)
            self._sensors.put(event)
        elif isinstance(event, CameraFrame):
            self._camera.put(event)
        elif isinstance(event, Exposed):  # frames=fetch: fetched when somebody looks
            # The link it was taken on: events come from the current one (None while it is
            # being established: it becomes the current one then).
            conn = self._conn
            self._camera.put(HeldFrame(event.robot_time, lambda t: self._fetch_frame(conn, t)))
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

    def _fetch_frame(self, conn: Connection | None, robot_time: float) -> CameraFrame:
        """A held frame's bytes, from the link it was taken on (a robot restarted since may hold
        another frame at that time). Raises CorruptFrame."""
        if conn is None:
            conn = self._conn
        if not isinstance(conn, UrbiConnection) or conn is not self._conn or not conn.alive:
            raise CorruptFrame(f"camera frame at {robot_time:.3f} s: the link it was taken on "
                               "is down")
        return conn.fetch_frame(robot_time, max(self._link_timeout, self._advance_timeout))

    def _establish(self) -> Connection:
        """One connection: banner, safe state, clock, streams."""
        holder: list[Connection] = []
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
                if math.isfinite(robot_time):  # NaN: a Tekkotsu robot that sent no data yet
                    self.clock.add_sample(sent, robot_time, received)
            self._robot_now = conn.session.latest_time  # a restarted robot starts again
            conn.start_streams(self.url.camera, self.url.resolution, self.url.fps)
        except BaseException:
            conn.close()
            raise
        return conn

    def _link_down(self, holder: list[Connection], reason: str) -> None:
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
            self._pause(wait)

    def _service_walk(self) -> float:
        """Renew or expire the walk; returns seconds (PC) until this is needed again. A stale
        link drops the walk (see :meth:`_notice_stale`): nothing is renewed into the silence."""
        conn = self._conn
        stale_in = None
        if conn is not None and conn.alive and not self._notice_stale(conn):
            bound = self.safety.stale.bound
            if bound is not None:  # look again just after the newest data would turn stale
                stale_in = conn.last_rx + bound - time.monotonic() + 0.005
        with self.safety.lock:
            now = self._now()
            action = self.safety.deadman.poll(now)
            if action.kind != "none" and conn is not None:
                with contextlib.suppress(LinkLost):
                    conn.walk(action)
            wake = self.safety.deadman.next_wakeup()
        if wake is None:
            return 1.0
        wait = max(0.0, (wake - now) / self.clock.rate)
        return wait if stale_in is None else max(0.0, min(wait, stale_in))

    def _keepalive(self, next_ping: float) -> float:
        """Ping once a second; a ping unanswered for ``link_timeout`` s means the link is dead."""
        conn = self._conn
        ping = self._ping
        now = time.monotonic()
        if ping is not None and ping.done.is_set():
            if ping.message is not None:
                with contextlib.suppress(AiboError, ValueError):
                    if conn is not None:
                        robot_time = conn.pong_time(ping.message)  # type: ignore[arg-type]
                        self.clock.add_sample(ping.sent, robot_time, ping.received)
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

        def attempt_once(attempt: int) -> Connection | None:
            conn = self._establish()
            if self._closing:
                conn.close()
                return None
            return conn

        done = self._retry(attempt_once)
        if done is None:
            return
        self._conn, attempt = done
        self.safety.stale.since = None  # a fresh connection: the old silence is over
        self._down_reason = None
        self._stats.connected = True
        self._announce_reconnect(attempt, reason, "; motion stays stopped until a fresh command")
