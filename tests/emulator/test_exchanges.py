"""The client-script exchanges of protocols/URBI.md (``urbi-exchange`` blocks), run against the
emulator's kernel in lockstep, so that the spec's examples are exactly what the emulator answers."""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from emulator.urbi.kernel import Kernel
from emulator.world.simulation import World

SPEC = Path(__file__).resolve().parents[2] / "protocols" / "URBI.md"
_BLOCK_RE = re.compile(r"^```urbi-exchange\n(.*?)^```$", re.M | re.S)


@dataclass
class Exchange:
    name: str = ""
    steps: list[tuple[str, bytes | int]] = field(default_factory=list)  # send / cycles
    reply: bytes = b""


def load_exchanges() -> list[Exchange]:
    exchanges = []
    for body in _BLOCK_RE.findall(SPEC.read_text(encoding="utf-8")):
        exchange = Exchange()
        for line in body.splitlines():
            if not line.strip():
                continue
            key, text = line.split(": ", 1)
            if key == "name":
                exchange.name = text
            elif key == "send":
                exchange.steps.append(("send", ast.literal_eval(text)))
            elif key == "cycles":
                exchange.steps.append(("cycles", int(text)))
            elif key == "reply":
                exchange.reply += ast.literal_eval(text)
            else:
                raise AssertionError(f"unknown key {key!r} in {body!r}")
        exchanges.append(exchange)
    return exchanges


EXCHANGES = load_exchanges()


class Recorder:
    """A link that keeps every byte the kernel sends."""

    queue_limit = 1 << 20
    pending = 0

    def __init__(self) -> None:
        self.data = bytearray()

    def send(self, data: bytes) -> bool:
        self.data += data
        return True

    def close(self) -> None:
        pass


def run(steps: list[tuple[str, bytes | int]]) -> bytes:
    """The bytes a fresh lockstep kernel (seed 3, no battery monitor) sends after its banner."""
    kernel = Kernel(World(seed=3), lockstep=True, battery_monitor=False)
    out = Recorder()
    session = kernel.connect(out)
    del out.data[:]
    for kind, value in steps:
        if kind == "send":
            kernel.receive(session, value)  # type: ignore[arg-type]
        else:
            for _ in range(value):  # type: ignore[arg-type]
                kernel.cycle()
    return bytes(out.data)


def test_the_spec_has_exchanges() -> None:
    assert len(EXCHANGES) >= 2
    assert all(e.name and any(k == "send" for k, _ in e.steps) for e in EXCHANGES)


@pytest.mark.parametrize("exchange", EXCHANGES, ids=lambda e: e.name)
def test_exchange(exchange: Exchange) -> None:
    assert run(exchange.steps) == exchange.reply
