"""Wrong and missing CURVE keys: a server that requires keys refuses the client, and nothing it
sends reaches the robot (its motors stay off, nothing walks, the server ran no request). Fast:
in ``make test`` too."""

from __future__ import annotations

import shutil
import time

import pytest
import zmq

import aibo_driver
from aibo_driver.errors import LinkRefused
from aibo_driver.link.cli import make_keys
from aibo_driver.link.server import LinkServer, ServerKeys
from protocols.link import Hello, Request, pack


@pytest.fixture
def keyed(tmp_path):
    """(served robot, keyed server, the server's keys directory, an intruder's)."""
    keys, intruder = tmp_path / "keys", tmp_path / "intruder"
    make_keys(keys)
    make_keys(intruder, "intruder")
    shutil.copy(keys / "server.key", intruder / "server.key")  # it knows the server's key
    with (
        aibo_driver.connect("emulator://?lockstep=1&seed=3") as served,
        LinkServer(served, "tcp://127.0.0.1:0", keys=ServerKeys.load(keys)) as server,
    ):
        yield served, server, keys, intruder


LEGS = ("legLF1", "legLF2", "legRF1", "legRH1")


def body(served) -> tuple:
    """What the robot's body is doing: its leg angles and motor loads, in the emulator."""
    return served.emulator.with_world(
        lambda world: tuple((world.joint(j), world.load(j)) for j in LEGS)
    )


def refused_after(url: str) -> tuple[float, Exception]:
    start = time.monotonic()
    with pytest.raises(LinkRefused, match=r"CURVE key|security handshake") as info:
        robot = aibo_driver.connect(url, timeout=3.0)
        try:  # never reached while the server refuses; if it were, it must not walk
            robot.motors_on()
            robot.walk(0.08)
        finally:
            robot.close()
    return time.monotonic() - start, info.value


def test_wrong_and_missing_curve_keys_are_refused_and_reach_nothing(keyed, tmp_path, figures):
    served, server, keys, intruder = keyed
    before = body(served)
    stranger = tmp_path / "stranger"  # a client key that is allowed, a server key that is not
    make_keys(stranger)
    shutil.copy(keys / "client.key_secret", stranger / "client.key_secret")
    tries = {
        "a key not on the allow-list": f"{server.url}?keys={intruder}&client=intruder",
        "no keys": server.url,
        "the wrong server key": f"{server.url}?keys={stranger}",
    }
    for what, url in tries.items():
        took, err = refused_after(url)
        figures[f"{what}: refused after (s)"] = round(took, 3)
        figures[f"{what}: error"] = type(err).__name__
    # a raw peer without CURVE sends a HELLO and a walk: ZeroMQ drops them before the server
    ctx = zmq.Context()
    try:
        sock = ctx.socket(zmq.DEALER)
        sock.linger = 0
        sock.connect(f"tcp://127.0.0.1:{server.port}")
        sock.send(pack(Hello("plain", "no keys"), seq=1))
        sock.send(pack(Request("plain", "", "walk", {"forward": 0.08}, 2.0), seq=2))
        figures["plaintext peer: answers"] = int(bool(sock.poll(1000)))
        sock.close()
    finally:
        ctx.term()
    assert figures["plaintext peer: answers"] == 0
    served.advance(0.5)
    figures["requests that reached the robot"] = server.stats.requests
    assert server.stats.requests == 0 and server.clients == 0 and server.commander is None
    assert body(served) == before and not served.safety.deadman.walking
    with aibo_driver.connect(f"{server.url}?keys={keys}") as robot:  # the right keys get in
        robot.motors_on()
        robot.walk(0.08)
        robot.advance(0.5)
        assert server.stats.requests >= 2 and body(served) != before
        robot.stop()
