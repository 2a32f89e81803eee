"""Every safety rule of the driver, in one place (pure logic: no sockets, no threads).

* **Limits**: joint targets are clamped to the body model's safe range (``ers7.Joint.limit``:
  ers7.ini's range intersected with Sony's software limit); unknown names and non-finite values
  are refused.
* **E-stop**: a latch. While it is set every motion command raises :class:`EStopActive`; the
  Robot powers the motors off when it latches (and again after every reconnect).
* **Rate limit**: a token bucket on the command stream, in the Robot's clock (robot time in
  lockstep), raising :class:`RobotBusy` when a brain floods the 802.11b link.
* **Command expiry** (:class:`WalkDeadman`): walking stops ``expiry`` seconds after the last
  walk command. The robot itself is told to walk for a bounded time (``robot.walk(ms)``), so it
  stops even when the PC dies; the driver renews that bound only up to the brain's deadline.
* **Stale link** (:class:`StaleWatch`): a real-time robot streams a sensor frame every 32 ms,
  so a link that carried nothing for ``bound`` seconds is stale: commands are refused rather
  than sent into the silence, and the walk is not renewed (lockstep has no such bound: robot
  time stands still between advances).
* **Reconnect** (:class:`Backoff`): exponential backoff. After a reconnect the walk intent is
  gone (:meth:`WalkDeadman.clear`): motion never resumes without a fresh command.
"""

from __future__ import annotations

import math
import random
import threading
from dataclasses import dataclass
from typing import Literal

import numpy as np

from aibo_driver.errors import BadArgument, EStopActive, InvalidCommand, RobotBusy
from protocols import ers7

__all__ = [
    "Backoff",
    "EStop",
    "MotionAction",
    "RateLimiter",
    "Safety",
    "StaleWatch",
    "WalkDeadman",
    "check_sound",
    "clamp_joints",
    "clamp_led",
]

DEFAULT_EXPIRY = 0.5  # s
DEFAULT_STALE = 0.3  # s of silence: about nine sensor frames of a real-time robot


def clamp_joints(targets: dict[str, float]) -> dict[str, float]:
    """Clamp SI joint targets to ``ers7`` limits (the ears' bimotor rounds to 0 or 1). Raises
    :class:`InvalidCommand` unless ``targets`` is a non-empty dict of ERS-7 joint names to
    finite numbers."""
    if not isinstance(targets, dict) or not targets:
        raise InvalidCommand(f"joint targets must be a non-empty dict name -> rad: {targets!r}")
    out: dict[str, float] = {}
    for name, value in targets.items():
        try:
            joint = ers7.joint(name)
        except KeyError as err:
            known = ", ".join(j.name for j in ers7.JOINTS)
            raise InvalidCommand(f"{err.args[0]}; ERS-7 joints are {known}") from None
        value = _finite(value, name)
        if joint.kind == "bimotor":  # the ears flick: 0 or 1
            out[name] = 1.0 if value >= 0.5 else 0.0
        else:
            out[name] = joint.clamp(value)
    return out


def clamp_led(name: str, value: float) -> float:
    """An LED value clamped to 0..1 (on/off LEDs rounded). Raises :class:`InvalidCommand` if
    ``name`` is no ERS-7 LED or ``value`` no finite number."""
    try:
        led = ers7.device(name)
    except KeyError:
        raise InvalidCommand(f"no ERS-7 LED named {name!r}") from None
    if not isinstance(led, ers7.Led):
        raise InvalidCommand(f"{name!r} is not an LED")
    value = min(max(_finite(value, name), 0.0), 1.0)
    return float(round(value)) if led.kind == "biled" else value


def check_sound(samples: np.ndarray, rate: int) -> np.ndarray:
    """The mono int16 samples ``play_sound`` was given, as a 1-D array (a (n, 1) array counts
    as mono). Raises :class:`InvalidCommand` for anything else, or unless ``rate`` is a
    positive int (Hz)."""
    if not isinstance(samples, np.ndarray) or samples.dtype != np.int16:
        raise InvalidCommand("play_sound needs a numpy int16 array")
    mono = samples.reshape(-1) if samples.ndim == 2 and samples.shape[1] == 1 else samples
    if mono.ndim != 1 or mono.size == 0:
        raise InvalidCommand(f"play_sound needs a non-empty mono array, got {samples.shape}")
    if not isinstance(rate, int) or rate <= 0:
        raise InvalidCommand(f"rate must be a positive int (Hz): {rate!r}")
    return mono


def _finite(value: float, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidCommand(f"{name}: not a number: {value!r}") from None
    if not math.isfinite(value):
        raise InvalidCommand(f"{name}: not a finite number: {value!r}")
    return value


class EStop:
    """A latched emergency stop."""

    def __init__(self) -> None:
        self._latched = False

    @property
    def latched(self) -> bool:
        return self._latched

    def latch(self) -> None:
        self._latched = True

    def release(self) -> None:
        self._latched = False

    def check(self, command: str) -> None:
        """Raises :class:`EStopActive` (naming ``command``) while latched."""
        if self._latched:
            raise EStopActive(command)


class RateLimiter:
    """Token bucket: ``rate`` commands per second sustained, ``burst`` at once. Raises
    :class:`~protocols.errors.BadArgument` unless ``rate > 0`` and ``burst >= 1``."""

    def __init__(self, rate: float, burst: int) -> None:
        if not (rate > 0 and burst >= 1):
            raise BadArgument(
                f"a rate limit needs rate > 0 commands/s and burst >= 1: rate={rate!r}, "
                f"burst={burst!r}"
            )
        self.rate = rate
        self.burst = burst
        self._tokens = float(burst)
        self._stamp: float | None = None

    def take(self, now: float, kind: str = "motion") -> None:
        """Spend one token at time ``now`` (s). Raises :class:`RobotBusy` when the bucket is
        empty."""
        if self._stamp is not None and now > self._stamp:
            self._tokens = min(self.burst, self._tokens + (now - self._stamp) * self.rate)
        if self._stamp is None or now > self._stamp:
            self._stamp = now
        if self._tokens < 1.0:
            raise RobotBusy(kind, self.rate)
        self._tokens -= 1.0


class Backoff:
    """Reconnect delays: ``first``, doubling up to ``cap`` seconds, with +-10% jitter."""

    def __init__(self, first: float = 0.1, cap: float = 5.0, seed: int | None = None) -> None:
        self.first = first
        self.cap = cap
        self._next = first
        self._rng = random.Random(seed)

    def next_delay(self) -> float:
        delay = self._next
        self._next = min(self.cap, self._next * 2.0)
        return delay * self._rng.uniform(0.9, 1.1)

    def reset(self) -> None:
        self._next = self.first


class StaleWatch:
    """The age of the newest data from the robot against a bound, in PC seconds.

    ``bound`` None: the link never goes stale (lockstep). Raises
    :class:`~protocols.errors.BadArgument` unless ``bound`` is None or positive.
    """

    def __init__(self, bound: float | None = DEFAULT_STALE) -> None:
        if bound is not None and not (isinstance(bound, int | float) and bound > 0):
            raise BadArgument(f"the stale-link bound must be > 0 s or None: {bound!r}")
        self.bound = bound
        self.since: float | None = None  # when the current silence began, while stale

    def stale(self, heard: float, now: float) -> bool:
        """Whether data last heard at ``heard`` is older than the bound at ``now``."""
        return self.bound is not None and now - heard > self.bound

    def update(self, heard: float, now: float) -> tuple[bool, bool]:
        """(stale now, changed since the last update); remembers when the silence began."""
        stale = self.stale(heard, now)
        was = self.since is not None
        if not stale:
            self.since = None
        elif not was:
            self.since = heard
        return stale, stale != was


@dataclass(frozen=True, slots=True)
class MotionAction:
    """What the backend must send for the walk: start (or restart), renew, stop, or nothing.

    ``forward``/``turn`` are the requested m/s and rad/s; ``duration`` the robot-side bound (s).
    """

    kind: Literal["start", "renew", "stop", "none"]
    forward: float = 0.0
    turn: float = 0.0
    duration: float = 0.0


_NOTHING = MotionAction("none")
_STOP = MotionAction("stop")


class WalkDeadman:
    """Command expiry for walking, in any clock (PC monotonic, or robot time in lockstep).

    The robot is always told to walk for a bounded time, so the robot stops by itself at
    ``robot_until``; :meth:`poll` renews that bound shortly before it runs out, but never past
    the brain's deadline ``until`` (last walk command + expiry). Raises
    :class:`~protocols.errors.BadArgument` unless ``expiry`` is positive.
    """

    def __init__(self, expiry: float = DEFAULT_EXPIRY, lead: float = 0.2) -> None:
        if not expiry > 0:
            raise BadArgument(f"the walk command expiry must be > 0 s: {expiry!r}")
        self.expiry = expiry
        self.lead = min(lead, expiry / 2)  # renew this long before the robot-side bound ends
        self.forward = 0.0
        self.turn = 0.0
        self.until: float | None = None  # the brain's deadline; None = not walking
        self.robot_until: float | None = None  # when the robot stops by itself

    @property
    def walking(self) -> bool:
        return self.until is not None

    def command(self, forward: float, turn: float, now: float) -> MotionAction:
        """A walk command at ``now``: start, restart with new speeds, or just move the deadline."""
        if forward == 0.0 and turn == 0.0:
            return self.stop()
        changed = not self.walking or (forward, turn) != (self.forward, self.turn)
        self.forward, self.turn = forward, turn
        self.until = now + self.expiry
        if changed:
            self.robot_until = now + self.expiry
            return MotionAction("start", forward, turn, self.expiry)
        return _NOTHING

    def stop(self) -> MotionAction:
        was = self.walking
        self.clear()
        return _STOP if was else _NOTHING

    def clear(self) -> None:
        """Forget the walk intent (e-stop, lost link): nothing will renew it."""
        self.until = self.robot_until = None
        self.forward = self.turn = 0.0

    def next_wakeup(self) -> float | None:
        """When :meth:`poll` next has something to do, or None."""
        if self.until is None or self.robot_until is None:
            return None
        if self.until > self.robot_until:
            return self.robot_until - self.lead
        return self.until

    def poll(self, now: float, horizon: float = 0.0) -> MotionAction:
        """Renew the robot-side bound if the brain's deadline lies beyond it; stop at expiry.

        ``horizon``: how long until the next poll can happen (lockstep: the coming advance).
        """
        if self.until is None or self.robot_until is None:
            return _NOTHING
        if now >= self.until:
            self.clear()
            return _STOP  # the robot has stopped by itself already; say so explicitly as well
        if self.until > self.robot_until and now + horizon >= self.robot_until - self.lead:
            remaining = self.until - now
            self.robot_until = self.until
            return MotionAction("renew", self.forward, self.turn, remaining)
        return _NOTHING


class Safety:
    """The Robot's safety state: limits, e-stop, rate limit, walk expiry and the stale-link
    bound (None: never stale), behind one lock."""

    def __init__(
        self,
        expiry: float = DEFAULT_EXPIRY,
        rate: float = 100.0,
        burst: int = 50,
        stale: float | None = DEFAULT_STALE,
    ) -> None:
        self.lock = threading.RLock()
        self.estop = EStop()
        self.limiter = RateLimiter(rate, burst)
        self.deadman = WalkDeadman(expiry)
        self.stale = StaleWatch(stale)

    @property
    def expiry(self) -> float:
        return self.deadman.expiry

    def admit(self, command: str, now: float, motion: bool = True) -> None:
        """Admit ``command`` at ``now`` (s). Raises :class:`EStopActive` for a motion command
        while the e-stop is latched and :class:`RobotBusy` over the rate limit."""
        with self.lock:
            if motion:
                self.estop.check(command)
            self.limiter.take(now, command)

    def latch_estop(self) -> None:
        self.estop.latch()  # at once, even while another thread holds the lock to send
        with self.lock:
            self.deadman.clear()

    def link_lost(self) -> None:
        """The link dropped: forget every motion intent so nothing resumes on reconnect."""
        with self.lock:
            self.deadman.clear()
