"""The sessions of ``aibo serve``: its clients and its one command lease, as its threads share
them, and what a client is told when it says hello.

:class:`ClientTable` wraps the sans-I/O :class:`~protocols.link.session.LeaseTable` (the rules,
protocols/LINK.md §3.5) in the lock that the I/O thread, the stand-in and the worker all take,
bounds how many clients it knows, counts lease changes in the server's
:class:`~aibo_driver.link.stats.ServerStats` and logs them (through the server's
:class:`~aibo_driver.link.stats.LogThrottle`: a peer can cause each of these lines once per
frame). Every call that takes the lease away from a commander returns True: the server then
stops the robot's walk (the old commander's motion never carries over). :func:`welcome` is the
answer to a hello.
"""

from __future__ import annotations

import functools
import logging
import threading

from aibo_driver.api import RobotAPI
from aibo_driver.errors import BadArgument, LeaseHeld, Timeout
from aibo_driver.link.stats import LogThrottle, ServerStats
from protocols import ers7
from protocols.link import MAJOR, MINOR, SENSOR_FIELDS, Refused, StreamInfo, Welcome, summary
from protocols.link.session import LeaseTable

__all__ = ["MAX_CLIENTS", "ClientTable", "robot_url", "welcome"]

log = logging.getLogger(__name__)

_SOFTWARE = f"aibo-imrl serve (Aibo Link {MAJOR}.{MINOR})"
#: How many clients a server knows at most (connected, or quiet for less than its
#: ``client_timeout``); a new client past that is refused (REFUSED ``full``).
MAX_CLIENTS = 1024


class ClientTable:
    """Who is connected and who holds the command lease; thread-safe (one lock).

    ``lease_timeout``: a commander quiet this long (s) loses the lease; ``client_timeout``: a
    client quiet this long is forgotten; ``max_clients``: how many clients it knows at most
    (:meth:`hello` and :meth:`seen` turn a new one away past that). Times are
    ``time.monotonic()`` seconds. Every call is O(1) but :meth:`expire` (O(1 + the clients it
    forgets)). Raises :class:`~aibo_driver.errors.BadArgument` if ``max_clients`` < 1.
    """

    def __init__(
        self,
        lease_timeout: float,
        client_timeout: float,
        stats: ServerStats,
        *,
        max_clients: int = MAX_CLIENTS,
        logs: LogThrottle | None = None,
    ) -> None:
        if not max_clients >= 1:
            raise BadArgument(
                f"max_clients must be at least 1 (the commander), not {max_clients!r}"
            )
        self._lock = threading.Lock()
        self._leases = LeaseTable(lease_timeout, client_timeout)
        self._stats = stats
        self.max_clients = max_clients
        self._log = (LogThrottle() if logs is None else logs).bind(log)

    @property
    def holder(self) -> str | None:
        """The client id holding the command lease, or None."""
        with self._lock:
            return self._leases.holder

    def __len__(self) -> int:
        with self._lock:
            return len(self._leases)

    def name(self, client: str | None) -> str:
        """How logs and other clients call ``client``: its name, else its id."""
        with self._lock:
            return self._leases.name(client)

    def hello(self, client: str, name: str, now: float) -> bool:
        """A client said hello (new, or back after a restart of its own); False if it is new
        and the table is full (it was not added)."""
        with self._lock:
            if not self._admits(client):
                return False
            self._leases.seen(client, now, name)
        self._log.info("hellos", "client %s (%s) connected", client, name or "unnamed")
        return True

    def seen(self, client: str, now: float) -> bool:
        """The client sent a heartbeat or a request: it is alive. False if it is unknown (new,
        or forgotten after a long silence) and the table is full (it was not added)."""
        with self._lock:
            if not self._admits(client):
                return False
            self._leases.seen(client, now)
        return True

    def refusal(self, client: str) -> Refused:
        """The answer to a new ``client`` that :meth:`hello` or :meth:`seen` turned away
        (counted, and logged)."""
        self._stats.refused += 1
        self._log.warning(
            "refusals of new clients (full)",
            "refused client %s: this server knows %d clients already (its max_clients)",
            client,
            self.max_clients,
        )
        return Refused(
            "full",
            f"this server knows {self.max_clients} clients already, its limit: try again when "
            f"one has said bye or gone quiet for {self._leases.client_timeout:g} s",
        )

    def _admits(self, client: str) -> bool:
        """(Holding the lock.) Whether ``client`` is known, or there is room for it."""
        return client in self._leases or len(self._leases) < self.max_clients

    def lease_of(self, client: str) -> tuple[str, str]:
        """What STATUS tells ``client``: its lease (``you``, ``other``, ``free``) and the name
        of the commander ("" if none)."""
        with self._lock:
            return self._leases.lease_of(client), self._leases.name(self._leases.holder)

    def take(self, client: str) -> tuple[str, bool]:
        """``client`` takes the lease over (``take_lease``): its lease now, and whether another
        commander lost it (the walk must stop)."""
        with self._lock:
            previous = self._leases.take(client)
            lost = previous is not None
            who, whom = self._leases.name(client), self._leases.name(previous)
            lease = self._leases.lease_of(client)
        if lost:
            self._stats.lease_changes += 1
        self._log.warning(
            "lease take-overs",
            "client %s took the command lease%s",
            who,
            f" from {whom}" if lost else "",
        )
        return lease, lost

    def release(self, client: str) -> tuple[str, bool]:
        """``client`` gives the lease back (``release_lease``): its lease now, and whether it
        held it (the walk must stop)."""
        with self._lock:
            lost = self._leases.release(client)
            lease = self._leases.lease_of(client)
        if lost:
            self._stats.lease_changes += 1
        return lease, lost

    def release_holder(self) -> bool:
        """The server stops: the commander, if any, loses the lease; whether there was one."""
        with self._lock:
            commander = self._leases.holder
            if commander is not None:
                self._leases.release(commander)
        return commander is not None

    def expire(self, now: float) -> bool:
        """A commander quiet for ``lease_timeout`` loses the lease (True: stop the walk);
        clients quiet for ``client_timeout`` are forgotten."""
        with self._lock:
            holder = self._leases.holder
            silence = self._leases.quiet_for(holder, now) if holder else 0
            quiet = self._leases.expire(now)
            name = self._leases.name(quiet)
        if quiet is None:
            return False
        self._stats.quiet_commanders += 1
        self._stats.lease_changes += 1
        self._log.warning(
            "quiet commanders",
            "commander %s went quiet for %.1f s: lease dropped, walk stopped",
            name,
            silence,
        )
        return True

    def forget(self, client: str) -> bool:
        """``client`` said bye; True if it held the lease (stop the walk)."""
        with self._lock:
            name = self._leases.name(client)
            held = self._leases.forget(client)
        if held:
            self._stats.lease_changes += 1
        self._log.info(
            "byes", "client %s left%s", name, " (lease released, walk stopped)" if held else ""
        )
        return held

    def admit(self, op: str, client: str, received: float, url: str) -> None:
        """May ``op`` of ``client``, a lease-needing request received at ``received``, run now?
        It takes a free lease. Raises :class:`~aibo_driver.errors.LeaseHeld` if another client
        holds the lease, and :class:`~aibo_driver.errors.Timeout` if the request was queued
        before its client went quiet and lost the lease (``url``: the server's, for the
        message)."""
        with self._lock:
            verdict = self._leases.admit(client, received)
            name = self._leases.name(client)
        if verdict.granted:
            self._stats.lease_changes += 1
            self._log.info("free leases taken", "client %s took the free command lease", name)
        elif not verdict.ok and verdict.holder:
            raise LeaseHeld(op, verdict.holder)
        elif not verdict.ok:  # queued before its client went quiet and lost the lease
            raise Timeout(f"{op} (queued before this client lost the lease)", 0.0, url)


def welcome(
    robot: RobotAPI,
    *,
    session: str,
    stream_port: int,
    camera_port: int,
    lockstep: bool,
    heartbeat: float,
    lease_timeout: float,
) -> Welcome:
    """The WELCOME a client gets for its hello: the session, the stream catalogue and ports,
    the timing it must keep, and what the served robot is."""
    from aibo_driver.perception.perceiver import Observation

    stats = robot.stats
    rate = 0.0 if lockstep else 1.0 / ers7.TIMING.cycle
    streams = (
        StreamInfo(1, "sensors", "streams", "sensors-v1", True, rate, SENSOR_FIELDS),
        StreamInfo(2, "camera", "camera", "camera-v1", True, rate),
        StreamInfo(3, "audio", "streams", "pcm16-v1", False, rate),
        StreamInfo(
            4,
            "observation",
            "streams",
            f"observation-v{Observation.VERSION}",
            True,
            rate,
            Observation.FIELDS,
        ),
    )
    return Welcome(
        session=session,
        server=_SOFTWARE,
        model="ERS-7",
        body=_body(),
        streams=streams,
        stream_port=stream_port,
        camera_port=camera_port,
        lockstep=lockstep,
        clock_rate=float(robot.clock.rate),
        expiry=float(robot.command_expiry),
        heartbeat=heartbeat,
        lease_timeout=lease_timeout,
        kernel_id=stats.kernel_id,
        banner=tuple(stats.banner),
        url=robot_url(robot),
    )


#: The body model's summary, as every welcome carries it: the ERS-7's tables never change while
#: the server runs, and their digest takes milliseconds (too long to redo for every hello).
_body = functools.cache(summary)


def robot_url(robot: RobotAPI) -> str:
    """The URL the served robot was opened with ("" if it does not say)."""
    url = getattr(robot, "url", "")
    return str(getattr(url, "text", url))
