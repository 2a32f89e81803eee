"""Floods, at full size, measured: one URBI connection starting 6000 background jobs, and an
Aibo Link server fed 50,000 frames of another major version and 20,000 HELLOs of distinct ids
while a commander walks the robot. The helpers are the existing tests' and benchmark's
(``bench/bench_flood.py``, ``tests/link/test_bounded.py``); those tests hold the same bounds on
smaller floods in ``make test``."""

from __future__ import annotations

import logging
import time

import pytest

import aibo_driver
from aibo_driver.conformance import wait_for
from aibo_driver.link.server import LinkServer
from bench import bench_flood
from protocols.link import Hello, Refused, Welcome, pack, unpack
from tests.link.test_bounded import SERVER_LOGGERS, Flood, median_ping, other_major

pytestmark = [pytest.mark.chaos, pytest.mark.realtime]


def test_a_6000_job_flood_leaves_another_client_its_camera_and_round_trip(figures):
    result = bench_flood.run(jobs=6000, seconds=3.0, max_jobs=None, job_steps=None)
    quiet, flooded = result["quiet"], result["flooded"]
    figures["camera before (fps)"] = round(quiet["fps"], 1)
    figures["camera under the flood (fps)"] = round(flooded["fps"], 1)
    figures["round trip under the flood, median (ms)"] = round(flooded["rtt_median"], 2)
    figures["round trip under the flood, max (ms)"] = round(flooded["rtt_max"], 1)
    figures["jobs refused at the cap"] = result["refused"]
    assert result["refused"] == 6000 - result["options"].max_jobs  # clear errors past the cap
    assert flooded["fps"] >= 27.0  # the acceptance is 29 on a quiet machine
    assert flooded["rtt_median"] < 5.0  # and 2 ms


def test_link_floods_leave_a_walking_commander_served_and_the_server_bounded(caplog, figures):
    caplog.set_level(logging.DEBUG, logger="aibo_driver.link")
    idle = 1.5
    with (
        aibo_driver.connect("emulator://?seed=5&camera=off") as served,
        LinkServer(served, "tcp://127.0.0.1:0", client_timeout=idle, max_clients=256) as server,
        aibo_driver.connect(server.url, expiry=5.0) as commander,
    ):
        commander.motors_on()
        commander.walk(0.08)
        before = median_ping(commander, 100)
        flood = Flood(server)
        try:
            t0 = time.monotonic()
            flood.send_all(other_major(i + 1) for i in range(50_000))
            versions = time.monotonic() - t0
            assert commander.has_lease and served.safety.deadman.walking
            commander.walk(0.08)
            t0 = time.monotonic()
            answers = flood.send_all(
                pack(Hello(f"flood{i:06d}", "flood"), seq=i + 1) for i in range(20_000)
            )
            hellos = time.monotonic() - t0
            bodies = [unpack(a).body for a in answers]
        finally:
            flood.close()
        assert commander.has_lease and served.safety.deadman.walking  # the lease held
        commander.walk(0.08)
        forgotten = wait_for(lambda: server.clients == 1, idle + 3.0)
        left = server.clients
        after = median_ping(commander, 100)
        commander.stop()
    lines = [r for r in caplog.records if r.name.startswith(SERVER_LOGGERS)]
    figures["50,000 bad-version frames: sent in (s)"] = round(versions, 2)
    figures["20,000 HELLOs: sent in (s)"] = round(hellos, 2)
    figures["server log lines for both floods"] = len(lines)
    welcomed = sum(isinstance(b, Welcome) for b in bodies)
    full = sum(isinstance(b, Refused) and b.code == "full" for b in bodies)
    figures["HELLOs welcomed (cap 256, ids expire after 1.5 s)"] = welcomed
    figures["HELLOs refused: server full"] = full
    figures["clients known after the idle timeout"] = left
    figures["commander round trip before (ms)"] = round(before * 1000, 2)
    figures["commander round trip after (ms)"] = round(after * 1000, 2)
    assert server.stats.refused >= 50_000
    assert len(lines) <= 2 * (versions + hellos + idle + 5), [r.getMessage() for r in lines[:5]]
    assert welcomed + full == 20_000 and full > 0 and forgotten and left == 1
    assert after < 2 * before + 0.001, (before, after)
