"""The robot clock as seen from the PC: offset and round trip from pings, NTP-style.

Each ping gives one sample: the PC sends at ``t0`` (monotonic), the robot stamps its reply with
its own time ``tr`` and the PC receives it at ``t1``. Assuming the reply was stamped half-way,
``offset = tr - (t0 + t1) / 2`` (robot minus PC) and ``rtt = t1 - t0``.

The robot clock may run at a known ``rate`` (robot seconds per PC second): 1 on a real robot,
the ``speed`` factor of an emulator running faster than real time; then
``offset = tr - rate * (t0 + t1) / 2`` and robot time = ``offset + rate * pc_time``.

Samples with a long round trip carry a large error (the stamp could be anywhere within it), so,
like NTP's clock filter, the estimate uses only the faster half of a sliding window and takes the
median of their offsets: a few delayed replies (Wi-Fi retries, Nagle's 200 ms) do not move it.

URBI stamps by work cycle (32 ms), which biases a ping estimate low by up to a cycle. Every
stream message adds a causal bound: it cannot arrive before it was stamped, so
``offset >= stamp - rate * received``. The estimate is the larger of the ping estimate and the
tightest such bound over the last few seconds, so that a frame's age at the consumer
(``now() - frame.robot_time``) is never negative.

Over a slow link that bound is low by the one-way delay robot -> PC, and a ping estimate from
cycle stamps stays low by half a cycle on average (15-16 ms, whatever the delay). So once the
pongs are seen to be cycle stamps (at least four on one 32 ms grid), the bound is raised by half
the shortest recent round trip: a stream message sent as its cycle ran travels the delay one
way, and with the same delay both ways that is half the round trip. This is NTP's assumption:
with ``up`` s from PC to robot and ``down`` s back, the estimate reads ``(up - down) / 2`` s of
robot time high (low if the way back is the slower). Before the first stream message the ping
estimate stands alone (low, so the estimate only moves forward when the streams start).
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque

from aibo_driver.errors import BadArgument

__all__ = ["CYCLE", "RobotClock"]

CYCLE = 0.032  # robot s: URBI stamps every message, pongs included, with its work cycle's time
GRID_SAMPLES = 4  # pongs on one CYCLE grid before they count as cycle stamps


class RobotClock:
    """Offset (robot - PC, s) and RTT (s) estimated from ping samples. Thread-safe. Raises
    :class:`~protocols.errors.BadArgument` unless ``rate`` is positive."""

    def __init__(self, window: int = 32, rate: float = 1.0, bound_window: float = 5.0) -> None:
        if not rate > 0:
            raise BadArgument(
                f"the robot clock rate (robot s per PC s) must be > 0: {rate!r}; check the "
                "emulator's speed= option"
            )
        self.rate = rate
        self._bound_window = bound_window  # s of PC time the causal bound looks back
        self._bounds: deque[tuple[float, float]] = deque()  # (received, bound), bound decreasing
        self._lock = threading.Lock()
        self._samples: deque[tuple[float, float]] = deque(maxlen=window)  # (rtt, offset)
        self._offset: float | None = None
        self._rtt: float | None = None
        self._last_robot_time: float | None = None
        self._recent: deque[tuple[float, float]] = deque(maxlen=window)  # (received, rtt)
        self._grid: float | None = None  # a pong stamp the later ones are on a CYCLE grid from
        self._on_grid = 0  # pongs on that grid in a row

    def add_sample(self, t_sent: float, robot_time: float, t_received: float) -> None:
        """Record one ping: PC monotonic send/receive times and the robot's time (s). Raises
        :class:`~protocols.errors.BadArgument` if it was received before it was sent."""
        rtt = t_received - t_sent
        if rtt < 0:
            raise BadArgument(
                f"a ping cannot be received ({t_received!r}) before it was sent ({t_sent!r}); "
                "pass PC monotonic times in that order"
            )
        with self._lock:
            if self._last_robot_time is not None and robot_time < self._last_robot_time - 1.0:
                self._samples.clear()  # the robot restarted: its clock started again
                self._recent.clear()
            self._last_robot_time = robot_time
            self._recent.append((t_received, rtt))
            cycles = None if self._grid is None else (robot_time - self._grid) / CYCLE
            if cycles is not None and abs(cycles - round(cycles)) < 0.01:
                self._on_grid += 1
            else:
                self._grid, self._on_grid = robot_time, 1
            self._samples.append((rtt, robot_time - self.rate * (t_sent + t_received) / 2.0))
            ordered = sorted(self._samples)
            fast = ordered[: max(1, (len(ordered) + 1) // 2)]
            self._offset = statistics.median(o for _, o in fast)
            self._rtt = statistics.median(r for r, _ in self._samples)

    def observe_stamp(self, robot_time: float, received: float) -> None:
        """A stream message stamped ``robot_time`` arrived at PC time ``received``."""
        bound = robot_time - self.rate * received
        with self._lock:
            bounds = self._bounds
            while bounds and bounds[-1][1] <= bound:  # a monotone deque: max of a sliding window
                bounds.pop()
            bounds.append((received, bound))
            while bounds[0][0] < received - self._bound_window:
                bounds.popleft()

    def reset(self) -> None:
        """Forget every sample (a new connection may reach a restarted robot)."""
        with self._lock:
            self._samples.clear()
            self._bounds.clear()
            self._recent.clear()
            self._offset = self._rtt = self._last_robot_time = self._grid = None
            self._on_grid = 0

    @property
    def offset(self) -> float | None:
        """Robot time minus (rate x) PC monotonic time (s), None before the first ping."""
        with self._lock:
            if self._offset is None:
                return None
            if not self._bounds:
                return self._offset
            bound = self._bounds[0][1]
            if self._on_grid >= GRID_SAMPLES:
                since = self._bounds[-1][0] - self._bound_window
                rtts = [rtt for t, rtt in self._recent if t >= since]
                if rtts:  # the bound is low by the way back: half a round trip
                    bound += self.rate * min(rtts) / 2.0
            return max(self._offset, bound)

    @property
    def rtt(self) -> float | None:
        """Median ping round trip over the window (s), None before the first ping."""
        with self._lock:
            return self._rtt

    @property
    def samples(self) -> int:
        with self._lock:
            return len(self._samples)

    def rtts(self) -> list[float]:
        """The round trips in the window, oldest first (for percentiles)."""
        with self._lock:
            return [r for r, _ in self._samples]

    def to_robot(self, pc_time: float) -> float | None:
        """PC monotonic time -> robot time, None before the first ping."""
        off = self.offset
        return None if off is None else off + self.rate * pc_time

    def to_local(self, robot_time: float) -> float | None:
        """Robot time -> PC monotonic time, None before the first ping."""
        off = self.offset
        return None if off is None else (robot_time - off) / self.rate

    def now(self) -> float | None:
        """The current robot time estimate, None before the first ping."""
        return self.to_robot(time.monotonic())
