"""The Link's session rules, sans-I/O: who commands (the lease), which stream messages are new,
and when a silent server is dead. Times are whatever monotonic clock the caller passes in;
nothing here is thread-safe (the server and client call these under their own locks).
The rules are protocols/LINK.md §3.5, §5 and §6.5.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

__all__ = ["Admission", "LeaseTable", "Liveness", "StreamSeqs"]


@dataclass(slots=True)
class _Client:
    id: str
    name: str
    last_seen: float
    cut: float = float("-inf")  # requests received before this are not run (it went quiet)


class Admission(NamedTuple):
    """The verdict on a request: ``ok``; if not, ``holder`` is the commander that blocks it
    ("" when the request was queued before its client went quiet and lost the lease);
    ``granted`` when this request took a free lease."""

    ok: bool
    holder: str = ""
    granted: bool = False


class LeaseTable:
    """Connected clients and the one command lease.

    A lease-needing request takes the lease when it is free; while another client holds it the
    request is refused until its client calls :meth:`take`. The lease is lost by :meth:`release`,
    :meth:`forget` (bye) and going quiet for ``lease_timeout`` (:meth:`expire`). Every method
    that moves the lease away from a client returns that client, so the caller stops its walk.
    Every method is O(1) but :meth:`expire`, which is O(1 + the clients it forgets): the
    clients are kept in the order they were last seen (so callers pass times that do not go
    back).
    """

    def __init__(self, lease_timeout: float, client_timeout: float) -> None:
        self.lease_timeout = lease_timeout
        self.client_timeout = client_timeout
        self.holder: str | None = None
        self._clients: OrderedDict[str, _Client] = OrderedDict()  # the longest quiet first

    def __len__(self) -> int:
        return len(self._clients)

    def __contains__(self, client: str) -> bool:
        return client in self._clients

    def seen(self, client: str, now: float, name: str | None = None) -> None:
        """The client said something (hello, heartbeat, request): it is alive."""
        entry = self._clients.get(client)
        if entry is None:  # new, or forgotten after a long silence: welcome it (back)
            self._clients[client] = _Client(client, name or "", now)
            return
        entry.last_seen = now
        self._clients.move_to_end(client)
        if name is not None:
            entry.name = name

    def name(self, client: str | None) -> str:
        """How logs and other clients call ``client``: its name, else its id."""
        entry = self._clients.get(client) if client else None
        return (entry.name or entry.id) if entry else (client or "")

    def lease_of(self, client: str) -> str:
        """``you``, ``other`` or ``free``, as STATUS reports it to ``client``."""
        if self.holder is None:
            return "free"
        return "you" if self.holder == client else "other"

    def admit(self, client: str, received: float) -> Admission:
        """May a lease-needing request of ``client``, received at ``received``, run now?"""
        entry = self._clients.get(client)
        if entry is not None and received <= entry.cut:
            return Admission(False)
        if self.holder is None:
            self.holder = client
            return Admission(True, granted=True)
        if self.holder != client:
            return Admission(False, self.name(self.holder))
        return Admission(True)

    def take(self, client: str) -> str | None:
        """Explicit take-over: ``client`` holds the lease; returns the previous holder (None if
        it was free or already ``client``'s)."""
        previous, self.holder = self.holder, client
        return previous if previous != client else None

    def release(self, client: str) -> bool:
        """``client`` gives the lease back; True if it held it."""
        if self.holder != client:
            return False
        self.holder = None
        return True

    def forget(self, client: str) -> bool:
        """``client`` left (bye); True if it held the lease (now free)."""
        self._clients.pop(client, None)
        return self.release(client)

    def expire(self, now: float) -> str | None:
        """Drop the lease of a commander quiet for ``lease_timeout`` (returned, so the caller
        stops the robot) and forget clients quiet for ``client_timeout``."""
        quiet = None
        entry = self._clients.get(self.holder) if self.holder else None
        if entry is not None and now - entry.last_seen > self.lease_timeout:
            self.holder = None
            entry.cut = now
            quiet = entry.id
        gone = []
        for cid, client in self._clients.items():  # from the longest quiet, while quiet enough
            if now - client.last_seen <= self.client_timeout:
                break
            if cid != self.holder:
                gone.append(cid)
        for cid in gone:
            del self._clients[cid]
        return quiet

    def quiet_for(self, client: str, now: float) -> float:
        entry = self._clients.get(client)
        return now - entry.last_seen if entry else 0.0


class StreamSeqs:
    """A subscriber's view of the envelope sequence numbers of each stream: a message is new
    when its seq is above the last one seen (a snapshot may repeat messages); a jump counts the
    messages in between as that stream's gap (lost, or skipped on a latest-wins stream)."""

    def __init__(self) -> None:
        self.last: dict[int, int] = {}
        self.gaps: dict[int, int] = {}

    def accept(self, stream: int, seq: int) -> bool:
        last = self.last.get(stream, 0)
        if seq <= last:
            return False
        if last and seq > last + 1:
            self.gaps[stream] = self.gaps.get(stream, 0) + seq - last - 1
        self.last[stream] = seq
        return True

    def reached(self, marks: dict[int, int]) -> bool:
        """Whether every stream has delivered up to its mark (stream -> seq)."""
        return all(self.last.get(s, 0) >= n for s, n in marks.items())

    def reset(self) -> None:
        """A new server session numbers its messages from 1 again."""
        self.last = {}


class Liveness:
    """A client's heartbeats in flight. The server is declared dead when a heartbeat has waited
    ``timeout`` with nothing at all received since it went out; so a client that could not
    send for a while (a busy brain holding the GIL) does not mistake its own silence for the
    server's."""

    def __init__(self, timeout: float) -> None:
        self.timeout = timeout
        self.pending: dict[int, float] = {}  # heartbeat seq -> when it was sent
        self.last_received = float("-inf")

    def sent(self, seq: int, now: float) -> None:
        self.pending[seq] = now

    def answered(self, ref: int) -> float | None:
        """An answer to heartbeat ``ref``: when it was sent (None if unknown). Earlier
        heartbeats count as answered too."""
        for seq in [s for s in self.pending if s < ref]:
            del self.pending[seq]
        return self.pending.pop(ref, None)

    def received(self, now: float) -> None:
        """Anything arrived from the server (a stream message, a reply)."""
        self.last_received = now

    def silent_for(self, now: float) -> float | None:
        """How long the oldest unanswered heartbeat has waited, if the server is dead by the
        rule above; else None."""
        if not self.pending:
            return None
        oldest = min(self.pending.values())
        if now - oldest > self.timeout and self.last_received < oldest:
            return now - oldest
        return None

    def reset(self) -> None:
        self.pending.clear()
