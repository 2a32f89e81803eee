"""Latency, jitter and loss impairments (issue 17 item 6), each direction, over raw sockets."""

from __future__ import annotations

import socket
import time

import pytest

import aibo_driver
from emulator.options import BadOption, EmulatorOptions
from emulator.urbi.server import Emulator
from protocols.urbi import UrbiDecoder

pytestmark = pytest.mark.timeout(60)


class Pinger:
    """Raw pings, each in its own write: when each reply arrives (PC monotonic s)."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.sock = socket.create_connection(address, timeout=10)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.decoder = UrbiDecoder()
        self.arrived: dict[str, float] = {}
        self.values: dict[str, float] = {}
        self.order: list[str] = []
        self.wait_for("ident")

    def wait_for(self, tag: str) -> float:
        while tag not in self.arrived:
            data = self.sock.recv(1 << 16)
            now = time.monotonic()
            self.decoder.feed(data)
            while (msg := self.decoder.next_message()) is not None:
                self.arrived.setdefault(msg.tag, now)
                self.values.setdefault(msg.tag, getattr(msg, "value", None))
                self.order.append(msg.tag)
        return self.arrived[tag]

    def value(self, expr: str) -> float:
        self.sock.sendall(f"v: {expr};".encode())
        self.wait_for("v")
        return self.values["v"]

    def rtt(self, tag: str) -> float:
        sent = time.monotonic()
        self.sock.sendall(f"{tag}: ping;".encode())
        return self.wait_for(tag) - sent

    def close(self) -> None:
        self.sock.close()


@pytest.mark.parametrize(
    ("options", "low", "high"),
    [
        ({"latency": 0.05}, 0.095, 0.16),
        ({"latency_to_client": 0.0, "latency_from_client": 0.08}, 0.075, 0.14),
        ({"latency": 0.08, "latency_to_client": 0.02}, 0.095, 0.16),
    ],
)
def test_latency_each_direction_adds_to_the_round_trip(options, low, high):
    with Emulator(**options) as emu:
        pinger = Pinger(emu.address)
        rtts = sorted(pinger.rtt(f"p{i}") for i in range(5))
        pinger.close()
    assert low <= rtts[2] <= high, rtts


def test_jitter_delays_but_never_reorders():
    with Emulator(jitter=0.03) as emu:
        pinger = Pinger(emu.address)
        start = time.monotonic()
        for i in range(40):  # each in its own write, so each draws its own delay both ways
            pinger.sock.sendall(f"p{i}: ping;".encode())
            time.sleep(0.002)
        pinger.wait_for("p39")
        elapsed = time.monotonic() - start
        pinger.close()
    pongs = [t for t in pinger.order if t.startswith("p") and t != "power"]
    assert pongs == [f"p{i}" for i in range(40)]
    assert elapsed > 0.09  # 40 writes 2 ms apart, plus what a 0..30 ms draw each way adds


def test_loss_costs_a_retransmission_timeout_and_holds_back_what_follows():
    with Emulator(loss=0.3) as emu:
        pinger = Pinger(emu.address)
        rtts = [pinger.rtt(f"p{i}") for i in range(12)]
        pinger.close()
    late = [r for r in rtts if r >= 0.2]  # RTO_MIN on loopback (round trip ~0)
    assert late and len(late) < len(rtts), rtts
    assert max(rtts) < 1.5


def test_the_url_takes_the_impairments():
    opts = EmulatorOptions.from_text(
        {"latency": "0.2", "jitter": "0.02", "loss": "0.01", "latency_from_client": "0.1"}
    )
    assert (opts.latency, opts.jitter, opts.loss, opts.latency_from_client) == (
        0.2, 0.02, 0.01, 0.1,
    )
    assert opts.latency_to_client is None
    assert "--latency" in opts.argv() and "--loss" in opts.argv()
    for bad in ({"latency": "-1"}, {"loss": "0.9"}, {"jitter": "11"}):
        with pytest.raises(BadOption):
            EmulatorOptions.from_text(bad)
    with pytest.raises(ValueError):
        Emulator(loss=1.0)


def test_emulator_url_with_latency_works():
    with aibo_driver.connect("emulator://?latency=0.2&camera=off") as robot:
        rtt = robot.ping()
        assert 0.39 <= rtt <= 0.6
        assert robot.sensors() is not None


def test_what_a_client_sent_before_closing_still_arrives():
    """TCP delivers the bytes before the end of the stream: a last command is not lost."""
    with Emulator(latency_from_client=0.1, orphans="keep") as emu:
        leaver = Pinger(emu.address)
        leaver.sock.sendall(b"last = 42; loop last = last + 0,")
        leaver.close()
        watcher = Pinger(emu.address)
        time.sleep(0.3)
        value = watcher.value("last")
        watcher.close()
        assert emu._call(lambda core: core.kernel.live_jobs) == 1  # it ran, after the close
    assert value == 42
