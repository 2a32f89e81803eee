"""The Aibo Link end to end on loopback: ``LinkServer`` serving an embedded emulator, reached by
``link://`` clients and by raw protocol peers. Ephemeral ports; everything stops by itself."""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

import aibo_driver
from aibo_driver.conformance import wait_for
from aibo_driver.errors import (
    EStopActive,
    InvalidCommand,
    LeaseHeld,
    LinkLost,
    LinkRefused,
    LinkVersionError,
    ProtocolVersionError,
    Timeout,
)
from aibo_driver.link.cli import make_keys
from aibo_driver.link.server import LinkServer, ServerKeys
from protocols.link import (
    Heartbeat,
    Hello,
    MessageType,
    Refused,
    Reply,
    Request,
    Stream,
    Welcome,
    pack,
    topic,
    unpack,
)
from protocols.link.envelope import decode

CYCLE = 0.032
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def served():
    with aibo_driver.connect("emulator://?lockstep=1&seed=3") as robot:
        yield robot


@pytest.fixture
def server(served):
    with LinkServer(served, "tcp://127.0.0.1:0") as s:
        yield s


class RawPeer:
    """A DEALER that speaks the codec directly: for what a LinkRobot never does (go quiet,
    send garbage, claim another version)."""

    def __init__(self, server: LinkServer) -> None:
        self.ctx = zmq.Context()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.linger = 0
        self.sock.connect(f"tcp://127.0.0.1:{server.port}")
        self.client = "rawpeer1"
        self.session = ""
        self.seq = 0

    def send(self, body=None, frame: bytes | None = None) -> int:
        self.seq += 1
        self.sock.send(frame if frame is not None else pack(body, seq=self.seq))
        return self.seq

    def recv(self, timeout: float = 2.0):
        assert self.sock.poll(int(timeout * 1000)), "no answer from the server"
        return unpack(self.sock.recv())

    def hello(self) -> Welcome:
        self.send(Hello(self.client, "raw peer"))
        welcome = self.recv().body
        assert isinstance(welcome, Welcome)
        self.session = welcome.session
        return welcome

    def request(self, op: str, args: dict | None = None) -> Reply:
        seq = self.send(Request(self.client, self.session, op, args or {}, 2.0))
        envelope, reply = self.recv()
        assert envelope.ref == seq
        return reply

    def close(self) -> None:
        self.sock.close()
        self.ctx.term()


@pytest.fixture
def raw(server):
    peer = RawPeer(server)
    yield peer
    peer.close()


# ---------------------------------------------------------------------------- streams


def test_advance_over_the_link_waits_for_the_data_stamped_then(server, served):
    with aibo_driver.connect(server.url) as robot:
        assert robot.lockstep and robot.info.url == served.url.text
        list(robot.audio(timeout=0))
        t1 = robot.advance(0.32)
        assert t1 == pytest.approx(served.time()) and robot.time() == t1
        assert robot.sensors().robot_time == pytest.approx(t1)
        assert robot.camera().robot_time == pytest.approx(t1)
        chunks = list(robot.audio(timeout=0))
        assert len(chunks) == 10 and [c.gap for c in chunks] == [0] * 10
        assert chunks[-1].samples.shape == (512, 2) and chunks[-1].samples.dtype == np.int16
        here = robot.observe().to_vector(np.float64)
        there = served.observe().to_vector(np.float64)
        assert np.array_equal(here, there, equal_nan=True)  # the served robot's observation
        assert robot.observe().robot_time == pytest.approx(t1)


EMULATOR = """
import sys
from emulator import Emulator
with Emulator(seed=2) as emu:
    print(emu.port, flush=True)
    sys.stdin.read()
"""


@pytest.fixture
def realtime_robot():
    """A real-time robot in a process of its own (as a real one would be), opened over URBI."""
    proc = subprocess.Popen(
        [sys.executable, "-c", EMULATOR],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        port = int(proc.stdout.readline())
        with aibo_driver.connect(f"urbi://127.0.0.1:{port}") as robot:
            yield robot
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.realtime
def test_several_subscribers_and_a_stalled_one_that_delays_nobody(realtime_robot):
    served = realtime_robot
    with LinkServer(served, "tcp://127.0.0.1:0") as server:
        clients = [aibo_driver.connect(server.url) for _ in range(2)]
        ctx = zmq.Context()
        stalled = ctx.socket(zmq.SUB)  # subscribes to everything and reads nothing
        stalled.linger = 0
        stalled.rcvhwm = 1
        stalled.rcvbuf = 4096
        for stream in (Stream.SENSORS, Stream.AUDIO, Stream.OBSERVATION):
            stalled.subscribe(topic(stream))
        stalled.connect(f"tcp://127.0.0.1:{server.stream_port}")
        try:
            time.sleep(0.3)  # everybody has joined
            before = [c.stats for c in clients]
            robot = served.stats
            published = dict(server.stats.published)
            time.sleep(2.0)
            robot_frames = served.stats.sensor_frames - robot.sensor_frames
            robot_chunks = served.stats.audio_chunks - robot.audio_chunks
            sent = {k: server.stats.published[k] - published[k] for k in published}
            if robot_frames < 5:  # the emulator could not run: nothing to measure against
                pytest.skip(f"the machine is too loaded: {robot_frames} sensor frames in 2 s")
            assert served.stats.audio_overflows == 0  # the server kept up with the robot's audio
            for client, old in zip(clients, before, strict=True):
                stats = client.stats
                assert stats.sensor_frames - old.sensor_frames >= 0.95 * sent["sensors"] - 2
                assert stats.audio_chunks - old.audio_chunks >= robot_chunks - 2  # every chunk
                assert client.stream_gaps["sensors"] == client.stream_gaps["audio"] == 0
                assert stats.audio_gaps == 0 and stats.audio_overflows == 0
                # what a fast client has is (nearly) the newest the robot has
                assert served.sensors().seq - client.sensors().seq <= 2, "a fast client lags"
                assert served.camera().seq - client.camera().seq <= 2, "a fast client lags"
            # The stalled one is far behind: what it reads first is from before the window.
            first = decode(stalled.recv()).envelope
            assert first.send_time < time.time_ns() - 1.5e9
        finally:
            stalled.close()
            ctx.term()
            for client in clients:
                client.close()


# ---------------------------------------------------------------------------- lease and e-stop


def test_a_second_commander_is_refused_until_it_takes_the_lease(server, served):
    with aibo_driver.connect(server.url) as a, aibo_driver.connect(server.url) as b:
        a.motors_on()
        a.walk(0.08)
        assert a.has_lease and server.commander is not None
        with pytest.raises(LeaseHeld, match="take_lease") as info:
            b.walk(0.08)
        assert a.name in str(info.value)
        with pytest.raises(LeaseHeld):
            b.advance(CYCLE)
        assert b.sensors() is not None  # it still observes
        b.stop()  # stopping needs no lease...
        assert not served.safety.deadman.walking
        a.walk(0.08)
        b.take_lease()  # ...and the take-over is explicit
        assert b.has_lease
        with pytest.raises(LeaseHeld):
            a.walk(0.08)
        b.motors_on()  # runs after the server stopped the old commander's walk
        assert not served.safety.deadman.walking, "motion carried over to the new commander"
        assert b.walk(0.08)[0] > 0 and served.safety.deadman.walking
        assert wait_for(lambda: a.lease_holder == b.name and not a.has_lease, 2.0)


def test_any_client_may_press_the_estop_and_only_the_commander_releases_it(server, served):
    with aibo_driver.connect(server.url) as a, aibo_driver.connect(server.url) as b:
        a.motors_on()
        a.walk(0.08)
        b.estop()  # an observer
        assert served.estop_active and not served.safety.deadman.walking
        with pytest.raises(EStopActive) as info:
            a.walk(0.08)
        assert info.value.command == "walk"  # the served robot's error, attributes and all
        assert wait_for(lambda: a.estop_active, 2.0)
        with pytest.raises(LeaseHeld):
            b.release_estop()
        a.release_estop()
        a.motors_on()
        assert not served.estop_active and wait_for(lambda: not b.estop_active, 2.0)


def test_a_quiet_commander_loses_the_lease_and_its_walk_stops(served):
    with LinkServer(served, "tcp://127.0.0.1:0", lease_timeout=0.5) as server:
        peer = RawPeer(server)
        try:
            peer.hello()
            assert peer.request("set_expiry", {"seconds": 5.0}).ok  # only the lease rule stops it
            assert peer.request("motors_on").ok
            assert peer.request("walk", {"forward": 0.08}).ok
            assert server.commander == peer.client and served.safety.deadman.walking
            # ...and from now on, no heartbeat
            assert wait_for(lambda: server.commander is None, 2.0)
            assert wait_for(lambda: not served.safety.deadman.walking, 1.0)
            assert server.stats.quiet_commanders == 1
            with aibo_driver.connect(server.url) as other:  # the lease is free again
                other.motors_on()
                assert other.has_lease
        finally:
            peer.close()


# ---------------------------------------------------------------------------- failures


@pytest.mark.realtime
def test_the_client_reconnects_when_the_server_restarts(served):
    first = LinkServer(served, "tcp://127.0.0.1:0").start()
    calls = []
    robot = aibo_driver.connect(first.url, on_reconnect=calls.append)
    second = None
    try:
        robot.motors_on()
        robot.walk(0.08)
        t0 = robot.advance(0.1)
        session = robot.info.session
        first.stop()
        assert not served.safety.deadman.walking  # a stopping server stops its commander's walk
        assert wait_for(lambda: not robot.connected, 5.0)
        with pytest.raises(LinkLost):  # retryable while the server is away
            robot.walk(0.08)
        second = LinkServer(served, f"tcp://127.0.0.1:{first.port}").start()
        assert wait_for(lambda: robot.reconnects == 1, 8.0), "no reconnect"
        assert calls == [1] and robot.connected and robot.info.session != session
        assert not served.safety.deadman.walking  # nothing resumed by itself
        t1 = robot.advance(0.1)
        assert t1 > t0 and robot.sensors().robot_time == pytest.approx(t1)  # streams are back
        assert robot.camera().robot_time == pytest.approx(t1)
    finally:
        robot.close()
        if second is not None:
            second.stop()


def test_calls_time_out_when_the_server_is_gone(server):
    with aibo_driver.connect(server.url) as robot:
        server.stop()
        start = time.monotonic()
        with pytest.raises((Timeout, LinkLost)):
            robot.ping(timeout=0.3)
        assert time.monotonic() - start < 1.5  # 0.3 s, and slack for a loaded machine


def test_a_peer_of_another_major_version_is_refused_with_a_clear_message(server, raw):
    hello = bytearray(pack(Hello("v2client", "from the future")))
    hello[4] = 2  # major version 2
    raw.send(frame=bytes(hello))
    envelope, refused = raw.recv()
    assert envelope.type == MessageType.REFUSED and isinstance(refused, Refused)
    assert refused.code == "version"
    assert "Aibo Link 1.0" in refused.reason and "2.x" in refused.reason


def test_a_client_refuses_a_server_of_another_major_version():
    ctx = zmq.Context()
    router = ctx.socket(zmq.ROUTER)
    router.linger = 0
    port = router.bind_to_random_port("tcp://127.0.0.1")
    stop = threading.Event()

    def answer_as_version_2() -> None:
        while not stop.is_set():
            if router.poll(50):
                rid, _ = router.recv_multipart()
                future = bytearray(pack(Refused("version", "2.0 here")))
                future[4] = 2
                router.send_multipart([rid, bytes(future)])

    thread = threading.Thread(target=answer_as_version_2, daemon=True)
    thread.start()
    try:
        with pytest.raises(LinkVersionError) as info:
            aibo_driver.connect(f"link://127.0.0.1:{port}", timeout=3.0)
        assert isinstance(info.value, ProtocolVersionError)
        assert "2.x" in str(info.value) and "1.0" in str(info.value)
    finally:
        stop.set()
        thread.join()
        router.close()
        ctx.term()


def test_malformed_requests_get_typed_errors_and_the_server_carries_on(server, raw):
    raw.hello()
    raw.send(frame=b"\x00garbage")  # no answer possible: not even an envelope
    bad = pack(Request(raw.client, raw.session, "stop", {}, 2.0))
    body = bad[44:].replace(b'"stop"', b'"boom"')
    raw.send(frame=bad[:44] + body)
    reply = raw.recv().body
    assert isinstance(reply, Reply) and not reply.ok
    assert reply.error.type == "InvalidCommand" and "unknown op" in reply.error.message
    reply = raw.request("set_led", {"name": "noSuchLed", "value": 1.0})
    assert reply.error.type == "InvalidCommand"  # the served robot's own check
    raw.send(Heartbeat(raw.client, "oldsession"))
    assert raw.recv().body.code == "session"  # as after a server restart
    assert raw.request("ping").ok
    assert server.stats.malformed >= 2


def test_errors_raised_on_the_served_robot_are_raised_here(server):
    with aibo_driver.connect(server.url) as robot:
        with pytest.raises(InvalidCommand, match="noSuchDevice"):
            robot.read("noSuchDevice")
        with pytest.raises(InvalidCommand):  # checked here already, with the same limits
            robot.set_joints({"headPan": math.nan})
        assert robot.play_sound(np.zeros(1600, np.int16)) == pytest.approx(0.1)


# ---------------------------------------------------------------------------- CURVE


def test_curve_lets_in_allowed_keys_only(served, tmp_path):
    keys, intruder = tmp_path / "keys", tmp_path / "intruder"
    make_keys(keys)
    make_keys(intruder, "intruder")
    shutil.copy(keys / "server.key", intruder / "server.key")  # it knows the server's key
    assert (keys / "client.key_secret").stat().st_mode & 0o777 == 0o600
    assert (keys / "allowed").stat().st_mode & 0o777 == 0o700
    with pytest.raises(ValueError, match="CURVE"):
        LinkServer(served, "tcp://0.0.0.0:0")  # no keys, no LAN
    with LinkServer(served, "tcp://127.0.0.1:0", keys=ServerKeys.load(keys)) as server:
        with aibo_driver.connect(f"{server.url}?keys={keys}") as robot:
            assert robot.sensors() is not None and robot.ping() < 1.0
        with pytest.raises(LinkRefused, match="allow-list"):
            aibo_driver.connect(f"{server.url}?keys={intruder}&client=intruder", timeout=3.0)
        with pytest.raises(LinkRefused, match="keys"):
            aibo_driver.connect(server.url, timeout=3.0)  # no keys at all


class OtherLayoutServer(LinkServer):
    """A server whose observation vectors have a layout this client does not know (another
    perception version)."""

    def _welcome(self):
        welcome = super()._welcome()
        streams = tuple(
            dataclasses.replace(s, fields=(*s.fields, "new_feature"))
            if s.name == "observation"
            else s
            for s in welcome.streams
        )
        return dataclasses.replace(welcome, streams=streams)


def test_observations_of_an_unknown_layout_are_computed_here_from_the_streams(served):
    with (
        OtherLayoutServer(served, "tcp://127.0.0.1:0") as server,
        aibo_driver.connect(server.url) as robot,
    ):
        assert not robot._observation_ok  # it saw the other layout: it computes its own
        t1 = robot.advance(0.32)
        here = robot.observe()
        there = served.observe()
    assert here.robot_time == pytest.approx(t1)
    # The same frames give the same features; sound levels are smoothed over time, and the
    # server heard the room for longer than this client, so they agree only closely.
    smoothed = np.array([f.startswith(("tone.", "whistle.", "broadband.")) for f in here.FIELDS])
    a, b = here.to_vector(np.float64), there.to_vector(np.float64)
    assert np.array_equal(a[~smoothed], b[~smoothed], equal_nan=True)
    assert np.allclose(a[smoothed], b[smoothed], atol=0.5, equal_nan=True)
