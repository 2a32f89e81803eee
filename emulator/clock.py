"""When the emulator runs its 32 ms work cycles: in real time (scaled), or in lockstep.

A clock only counts cycles; robot time itself is the World's (``World.time_ms``), which moves
by one cycle each time the server runs one. Neither clock touches sockets or threads.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from numbers import Real

from emulator.errors import ConfigError
from protocols import ers7
from protocols.errors import BadArgument

__all__ = [
    "CYCLE_MS",
    "LockstepClock",
    "RealTimeClock",
    "check_advance",
    "check_speed",
    "valid_advance",
]

log = logging.getLogger(__name__)

CYCLE_MS: int = ers7.TIMING.cycle_ms  # the URBI work cycle = one OPEN-R sensor buffer (4 x 8 ms)


def check_speed(speed: float) -> float:
    """``speed`` if it is a real-time factor robot time can run at (> 0).

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) if it is not a number > 0.
    """
    if not isinstance(speed, Real) or not speed > 0:
        raise ConfigError(f"speed must be > 0, got {speed!r}")
    return speed


def valid_advance(ms: float) -> bool:
    """Whether ``ms`` is a robot time an advance may ask for (finite, >= 0)."""
    return ms >= 0 and math.isfinite(ms)


def check_advance(ms: float) -> float:
    """``ms`` if a lockstep advance may ask for it (:func:`valid_advance`).

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) if it is not a finite number
    of ms >= 0.
    """
    if not isinstance(ms, Real) or not valid_advance(ms):
        raise BadArgument(f"advance needs a finite number of ms >= 0, got {ms!r}")
    return ms


class RealTimeClock:
    """Robot time follows the wall clock times ``speed`` (2.0 = twice as fast as a robot).

    If the host falls more than ``max_lag_cycles`` behind, robot time stops catching up (it
    slips) instead of running a burst of cycles that would starve the sockets.
    """

    def __init__(
        self,
        speed: float = 1.0,
        *,
        max_lag_cycles: int = 8,
        now: Callable[[], float] = time.monotonic,
    ) -> None:
        self.speed = check_speed(speed)
        self.max_lag_cycles = max_lag_cycles
        self._now = now
        self._t0 = now()
        self.cycles = 0
        self._warned = False

    def _cycle_wall(self) -> float:
        return CYCLE_MS / 1000.0 / self.speed

    def due(self) -> int:
        """How many cycles should run now to keep up with the wall clock."""
        behind = int((self._now() - self._t0) // self._cycle_wall()) - self.cycles
        if behind > self.max_lag_cycles:
            if not self._warned:
                log.warning("emulator is slower than %.2fx real time; robot time slips", self.speed)
                self._warned = True
            self._t0 += (behind - 1) * self._cycle_wall()
            behind = 1
        return max(behind, 0)

    def ran(self, cycles: int = 1) -> None:
        self.cycles += cycles

    def delay(self) -> float:
        """Wall seconds until the next cycle is due (0 when one is due already)."""
        next_due = self._t0 + (self.cycles + 1) * self._cycle_wall()
        return max(next_due - self._now(), 0.0)


class LockstepClock:
    """Robot time moves only when told to. Requests add up, and every whole 32 ms cycle that
    fits runs: ``advance(20)`` twice runs one cycle, at the second call."""

    def __init__(self) -> None:
        self.target_ms = 0.0
        self.cycles = 0

    def advance(self, ms: float) -> int:
        """Ask for ``ms`` more robot milliseconds; returns how many cycles to run now."""
        self.target_ms += check_advance(ms)
        return int(self.target_ms // CYCLE_MS) - self.cycles

    def ran(self, cycles: int = 1) -> None:
        self.cycles += cycles
