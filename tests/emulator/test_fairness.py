"""A fair, bounded URBI kernel (issue 17): a cap on jobs per connection and in all, a step
budget per connection per work cycle whose held-back jobs take turns, a closed connection's
jobs kept on demand, and a driver that keeps its service while another connection floods."""

from __future__ import annotations

import socket
import statistics
import threading
import time

import pytest

import aibo_driver
from emulator.options import EmulatorOptions
from emulator.urbi.kernel import Kernel
from emulator.urbi.server import Emulator
from emulator.world.simulation import World
from protocols.urbi import ErrorMessage, NumberMessage, UrbiDecoder

pytestmark = pytest.mark.timeout(60)


class Outbox:
    def __init__(self) -> None:
        self.decoder = UrbiDecoder()
        self.messages: list = []

    def send(self, data: bytes) -> bool:
        self.decoder.feed(data)
        while (msg := self.decoder.next_message()) is not None:
            self.messages.append(msg)
        return True

    def close(self) -> None:
        pass

    def take(self) -> list:
        out, self.messages = self.messages, []
        return out


def kernel(**limits):
    k = Kernel(World(seed=1), battery_monitor=False, **limits)
    box = Outbox()
    session = k.connect(box)
    box.take()  # banner and ident
    return k, session, box


def value(k, session, box, expr: str) -> float:
    k.receive(session, f"v: {expr};".encode())
    (msg,) = [m for m in box.take() if m.tag == "v"]
    assert isinstance(msg, NumberMessage), msg
    return msg.value


def test_past_its_cap_a_statement_is_refused_on_its_tag_and_changes_nothing():
    k, s, box = kernel(max_jobs=4)
    k.receive(s, b"motor on; n = 0; " + b"".join(b"j%d: loop n = n + 1, " % i for i in range(2)))
    assert s.jobs == 4 and not box.take()  # a tagged loop: the loop and its tag's job
    head, leg = value(k, s, box, "headPan.val"), value(k, s, box, "legLF1.val")
    k.receive(s, b"late: loop n = n + 100, move: headPan.val = 40 time:500, w: robot.walk(900),")
    errors = box.take()
    assert [(m.tag, type(m)) for m in errors] == [(t, ErrorMessage) for t in ("late", "move", "w")]
    assert all("job limit" in m.text and "max_jobs 4" in m.text for m in errors)
    for _ in range(5):
        k.cycle()
    assert value(k, s, box, "n") == 12  # only the two loops ran: on starting, then each cycle
    assert value(k, s, box, "headPan.val") == pytest.approx(head)  # nothing moved
    assert value(k, s, box, "legLF1.val") == pytest.approx(leg)  # nor walked
    # At the cap, what needs no job still runs: reads, assignments, stop.
    k.receive(s, b"x = 5; stop j0; stop j1;")
    assert value(k, s, box, "x") == 5 and s.jobs == 0 and k.live_jobs == 0
    k.receive(s, b"again: loop n = n + 1,")
    assert s.jobs == 2 and not box.take()


def test_the_cap_in_all_counts_every_connection():
    k, a, _ = kernel(max_jobs=10, max_jobs_total=6)
    box_b = Outbox()
    b = k.connect(box_b)
    box_b.take()
    k.receive(a, b"loop noop, loop noop, loop noop, loop noop,")
    k.receive(b, b"loop noop, loop noop, t: loop noop,")
    (err,) = box_b.take()
    assert err.tag == "t" and "max_jobs_total 6" in err.text
    assert (a.jobs, b.jobs, k.live_jobs) == (4, 2, 6)


def test_the_step_budget_holds_a_flood_back_and_its_jobs_take_turns():
    k, flood, box = kernel(job_steps=3)
    other_box = Outbox()
    other = k.connect(other_box)
    k.receive(flood, b"".join(b"c%d = 0; " % i for i in range(10)))
    k.receive(flood, b"".join(b"loop c%d = c%d + 1, " % (i, i) for i in range(10)))
    k.receive(other, b"o = 0; loop o = o + 1,")
    counts0 = [value(k, flood, box, f"c{i}") for i in range(10)]  # each ran once on starting
    for _ in range(10):
        k.cycle()
    counts = [value(k, flood, box, f"c{i}") - c0 for i, c0 in zip(range(10), counts0, strict=True)]
    assert sum(counts) == 30  # 3 steps a cycle for the flooding connection
    assert max(counts) - min(counts) <= 1  # in turns, none starved
    other_box.take()
    assert value(k, other, other_box, "o") == 11  # the other connection: every cycle


def test_a_cycle_under_the_budget_runs_as_before():
    """The budget never reorders what it does not hold back: same bytes as an unbounded kernel."""
    script = b"a = 0; b = 0; loop a = a + 1, every(64) b = b + a, t: loop { c = a * 2 },"
    outs = []
    for steps in (3, 1_000_000):
        k, s, box = kernel(job_steps=steps)
        k.receive(s, script)
        for _ in range(20):
            k.cycle()
            k.receive(s, b"a; b; c;")
        outs.append(box.take())
    assert outs[0] == outs[1]


@pytest.mark.parametrize("keep", [False, True])
def test_a_closed_connections_jobs_end_unless_kept(keep):
    k, s, _ = kernel(keep_orphans=keep)
    k.receive(s, b"n = 0; loop n = n + 1,")
    watcher_box = Outbox()
    watcher = k.connect(watcher_box)
    k.disconnect(s)
    before = value(k, watcher, watcher_box, "n")
    for _ in range(5):
        k.cycle()
    assert value(k, watcher, watcher_box, "n") == before + (5 if keep else 0)
    assert k.live_jobs == (1 if keep else 0)
    k.receive(watcher, b"stopall;")  # the kernel's own, for any connection to end
    assert k.live_jobs == 0


def test_the_options_reach_the_kernel():
    opts = EmulatorOptions.from_text(
        {"max_jobs": "7", "max_jobs_total": "9", "job_steps": "2", "orphans": "keep"}
    )
    assert opts.argv() == [
        "--max-jobs", "7", "--max-jobs-total", "9", "--job-steps", "2", "--orphans", "keep",
    ]
    with Emulator(**opts.kwargs()) as emu:
        kern = emu._call(lambda core: core.kernel)
        assert (kern.max_jobs, kern.max_jobs_total, kern.job_steps, kern.keep_orphans) == (
            7, 9, 2, True,
        )
    for bad in ({"max_jobs": 0}, {"orphans": "maybe"}, {"job_steps": 1.5}):
        with pytest.raises(ValueError):
            Emulator(**bad)


@pytest.mark.realtime
def test_a_flood_from_one_connection_leaves_another_its_camera_and_round_trip():
    """bench/bench_flood.py's acceptance, smaller: 1500 jobs, a cap of 300, loose bounds."""
    with (
        Emulator(seed=1, max_jobs=300) as emu,
        aibo_driver.connect(f"urbi://127.0.0.1:{emu.port}") as robot,
    ):
        assert robot.wait_camera(timeout=5.0) is not None
        flooder = socket.create_connection(emu.address)
        got = bytearray()

        def read() -> None:
            while data := flooder.recv(1 << 16):
                got.extend(data)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        flooder.sendall(
            b"f = 0;" + b"".join(b"loop f = f + 1, every(32) f = f - 1, " for _ in range(750))
        )
        time.sleep(0.5)
        seq0, t0 = robot.camera().seq, time.monotonic()
        rtts = []
        while time.monotonic() - t0 < 1.5:
            rtts.append(robot.ping())
            time.sleep(0.02)
        fps = (robot.camera().seq - seq0) / (time.monotonic() - t0)
        flooder.shutdown(socket.SHUT_RDWR)  # wakes the reader
        reader.join(timeout=2.0)
        flooder.close()
    assert fps >= 24.0
    assert statistics.median(rtts) < 0.02
    assert bytes(got).count(b"job limit: this connection runs 300 jobs") == 1200
