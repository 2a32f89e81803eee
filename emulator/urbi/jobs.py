"""The emulator's URBI sessions and jobs: what the kernel keeps per connection and per statement
that takes time (a generator resumed by the work cycle)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, Protocol

from protocols.urbi import ErrorMessage
from protocols.urbi.script import ScriptParser

__all__ = ["NEXT_CYCLE", "AdvanceWait", "Barrier", "Job", "JobGen", "Outbox", "Session"]


class Outbox(Protocol):
    """Where a session's bytes go (the server's :class:`~emulator.impairments.Link`): whole
    messages."""

    def send(self, data: bytes) -> bool: ...

    def close(self) -> None: ...


NEXT_CYCLE = object()  # a job yields this to wait for the next work cycle


@dataclass(eq=False)
class AdvanceWait:
    """Yielded by ``emulator.advance(ms)``: the job sleeps until the cycles have run."""

    ms: float


# A job generator yields NEXT_CYCLE, a robot time to wait for (float), a list of jobs to join,
# or an AdvanceWait.
JobGen = Generator[Any, None, None]


@dataclass(eq=False)
class Barrier:
    """Holds a connection's later statements until an out-of-band advance has run."""

    done: bool = False
    error: ErrorMessage | None = None  # a refused advance, reported in stream order


@dataclass(eq=False)
class Job:
    """A statement that takes time, run as a generator and resumed by the work cycle."""

    gen: JobGen
    session: Session
    tags: tuple[str, ...]
    on_stop: Callable[[], None] | None = None
    done: bool = False
    killed: bool = False
    running: bool = False
    wake_cycle: int | None = None
    wake_time: float | None = None
    joining: set[Job] | None = None
    waiters: list[Job] = field(default_factory=list)
    on_done: list[Callable[[Job], None]] = field(default_factory=list)
    serial: int = 0  # spawn order (0: refused at the job limit, never run)


@dataclass(eq=False)
class Session:
    """One client connection as the kernel sees it."""

    number: int
    ident: str
    link: Outbox
    parser: ScriptParser = field(default_factory=ScriptParser)
    pending: deque = field(default_factory=deque)
    foreground: Job | None = None
    current_power: float = math.inf  # CLIENT.INI's battery monitor
    closed: bool = False
    jobs: int = 0  # live jobs this connection started (the kernel's max_jobs caps it)
    # The work cycle's step budget: steps taken in cycle ``step_cycle``; the serial of the first
    # job the budget held back last cycle (``cursor``: it goes first in the next one, so that
    # the held-back jobs take turns) and in this one (``held``).
    steps: int = 0
    step_cycle: int = -1
    cursor: int | None = None
    held: int | None = None
