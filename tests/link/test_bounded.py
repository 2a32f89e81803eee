"""A bounded Link server: floods of frames (another major version, distinct client ids) leave
its log, its client table and its round trip bounded. Loopback, ephemeral ports; every test
stops by itself."""

from __future__ import annotations

import logging
import statistics
import time

import pytest
import zmq

import aibo_driver
from aibo_driver.conformance import wait_for
from aibo_driver.errors import BadArgument, LinkRefused
from aibo_driver.link.server import LinkServer
from aibo_driver.link.sessions import ClientTable
from aibo_driver.link.stats import LogThrottle, ServerStats
from protocols.link import Heartbeat, Hello, Refused, Welcome, pack, unpack

SERVER_LOGGERS = ("aibo_driver.link.server", "aibo_driver.link.sessions")


@pytest.fixture
def served():
    with aibo_driver.connect("emulator://?lockstep=1&seed=5") as robot:
        yield robot


class Flood:
    """A DEALER that sends frames as fast as the server takes them, and counts the answers."""

    def __init__(self, server: LinkServer) -> None:
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        self.sock.connect(f"tcp://127.0.0.1:{server.port}")
        self.answers: list[bytes] = []

    def send_all(self, frames, timeout: float = 30.0) -> list[bytes]:
        """Send every frame (draining answers meanwhile) and wait for one answer to each."""
        self.answers = []
        sent = 0
        for frame in frames:
            self.sock.send(frame)
            sent += 1
            while self.sock.poll(0):
                self.answers.append(self.sock.recv())
        end = time.monotonic() + timeout
        while len(self.answers) < sent and time.monotonic() < end:
            if self.sock.poll(100):
                self.answers.append(self.sock.recv())
        assert len(self.answers) == sent, f"{len(self.answers)} answers to {sent} frames"
        return self.answers

    def close(self) -> None:
        self.sock.close()
        self.ctx.term()


def other_major(seq: int) -> bytes:
    """A HELLO whose envelope claims Aibo Link 2.x."""
    frame = bytearray(pack(Hello(f"v2peer{seq:06d}", ""), seq=seq))
    frame[4] = 2  # the major version (LINK.md §2)
    return bytes(frame)


def median_ping(robot, count: int = 200) -> float:
    times = []
    for _ in range(count):
        t0 = time.perf_counter()
        robot.ping()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def test_a_flood_of_frames_of_another_version_gives_a_bounded_log(served, caplog):
    caplog.set_level(logging.DEBUG, logger="aibo_driver.link")
    with LinkServer(served, "tcp://127.0.0.1:0") as server:
        flood = Flood(server)
        t0 = time.monotonic()
        answers = flood.send_all(other_major(i + 1) for i in range(50_000))
        flood.close()
        elapsed = time.monotonic() - t0
        assert server.stats.refused == 50_000
    assert all(b"this server speaks Aibo Link" in a for a in answers[:1])
    lines = [r for r in caplog.records if r.name.startswith(SERVER_LOGGERS)]
    version_lines = [r.getMessage() for r in lines if "Aibo Link" in r.getMessage()]
    summaries = [r.getMessage() for r in lines if "version refusals" in r.getMessage()]
    # one line of each interval and one summary per interval, and the stop flushes the rest
    assert len(version_lines) + len(summaries) <= 2 * (elapsed + 2), (elapsed, lines[:5])
    assert version_lines and summaries
    held = sum(int(m.split()[0]) for m in summaries)
    assert held + len(version_lines) == 50_000  # every frame is logged or counted


def test_the_throttle_logs_one_line_and_one_summary_per_interval(caplog):
    caplog.set_level(logging.INFO)
    logger = logging.getLogger("aibo_driver.link.server")
    throttle = LogThrottle(interval=0.2)
    said = throttle.bind(logger)
    for _ in range(1000):
        said.warning("pokes", "poked by %s", "a peer")
    said.info("hellos", "hello")  # another kind is not held back by the first
    assert [r.getMessage() for r in caplog.records] == ["poked by a peer", "hello"]
    throttle.flush(time.monotonic() + 0.1)  # the interval is not over: nothing yet
    assert len(caplog.records) == 2
    throttle.flush(time.monotonic() + 0.2)
    assert caplog.records[-1].getMessage().startswith("999 more pokes in the last 0.")
    assert caplog.records[-1].levelno == logging.WARNING and throttle.held == 999


@pytest.mark.realtime  # it compares round trips before and after
def test_many_distinct_hellos_leave_the_client_table_bounded(served, caplog):
    caplog.set_level(logging.INFO, logger="aibo_driver.link")
    idle = 1.5
    with (
        LinkServer(served, "tcp://127.0.0.1:0", client_timeout=idle, max_clients=256) as server,
        aibo_driver.connect(server.url) as robot,
    ):
        before = median_ping(robot)
        assert server.clients == 1
        flood = Flood(server)
        t0 = time.monotonic()
        answers = flood.send_all(
            pack(Hello(f"flood{i:06d}", "flood"), seq=i + 1) for i in range(20_000)
        )
        bodies = [unpack(a).body for a in answers]
        welcomed = sum(isinstance(b, Welcome) for b in bodies)
        refusals = [b for b in bodies if isinstance(b, Refused)]
        assert server.clients <= 256  # the cap (ids quiet for 1.5 s make room meanwhile)
        assert welcomed + len(refusals) == 20_000 and welcomed >= 255 and refusals
        assert {r.code for r in refusals} == {"full"} and "256 clients" in refusals[0].reason
        assert robot.connected  # the client that was there first stays served
        flood.close()
        # the flood's ids go quiet and are forgotten; the live client is not
        assert wait_for(lambda: server.clients == 1, idle + 3.0)
        assert time.monotonic() - t0 < 20.0
        after = median_ping(robot)
        assert after < 2 * before + 0.001, (before, after)
        with aibo_driver.connect(server.url) as second:  # and there is room again
            assert second.ping() >= 0 and server.clients == 2
    lines = [r for r in caplog.records if r.name.startswith(SERVER_LOGGERS)]
    assert len(lines) < 100, [r.getMessage() for r in lines[:10]]


def test_a_full_server_refuses_a_new_link_client_clearly(served):
    with (
        LinkServer(served, "tcp://127.0.0.1:0", max_clients=1) as server,
        aibo_driver.connect(server.url) as first,
    ):
        with pytest.raises(LinkRefused, match="knows 1 clients already"):
            aibo_driver.connect(server.url)
        # a heartbeat of a client the full server does not know is refused too, with its seq
        flood = Flood(server)
        flood.sock.send(pack(Heartbeat("stranger", server.session), seq=7))
        assert flood.sock.poll(2000)
        envelope, body = unpack(flood.sock.recv())
        flood.close()
        assert isinstance(body, Refused) and body.code == "full" and envelope.ref == 7
        assert first.ping() >= 0 and server.clients == 1


def test_max_clients_must_be_at_least_one(served):
    with pytest.raises(BadArgument, match="max_clients"):
        LinkServer(served, "tcp://127.0.0.1:0", max_clients=0)
    with pytest.raises(BadArgument, match="max_clients"):
        ClientTable(1.0, 10.0, ServerStats(), max_clients=0)


def test_expiry_forgets_only_the_quiet_clients_and_never_the_commander():
    table = ClientTable(100.0, 1.0, ServerStats(), max_clients=5000)
    for i in range(5000):
        assert table.hello(f"c{i}", "", float(i) / 5000)
    table.admit("walk", "c0", 0.0, "link://test")  # c0 commands (its lease outlives its id)
    table.seen("c4999", 5.0)
    table.expire(1.5)  # quiet for more than 1 s: all but the last 2500, the commander stays
    assert len(table) == 2501 and table.holder == "c0"
    table.expire(6.5)
    assert len(table) == 1 and table.holder == "c0"
