"""The live view's throughput: camera frames per second and their age at a Foxglove WebSocket
client of ``aibo view``'s server on ``emulator://?seed=1`` (real time, 30 fps JPEG), alone and
beside a second client that subscribes to everything and then stops reading; the robot's own
camera rate and the process's memory side by side.

Age = the robot's time when the frame reaches the client (the driver's clock estimate, in this
process) minus the frame's log time (the robot's stamp): what a viewer sees late, end to end.

    .venv/bin/python bench/bench_view.py [seconds per phase, default 10]
"""

from __future__ import annotations

import asyncio
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aibo_driver import connect
from aibo_driver.view.publisher import StreamTap, ViewSink
from aibo_driver.view.server import ViewServer
from tests.view.wsclient import open_session, receive

CAMERA = "/camera/compressed"


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))


def _robot_fps(robot, seconds: float, out: dict) -> None:
    n, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        if robot.wait_camera(timeout=0.5) is not None:
            n += 1
        for _ in robot.audio(timeout=0):  # the public queue: nobody else reads it here
            pass
    out["robot_fps"] = n / (time.monotonic() - t0)


async def _phase(server, robot, seconds: float, stuck: bool) -> dict:
    out: dict = {}
    counter = threading.Thread(target=_robot_fps, args=(robot, seconds, out))
    stuck_ws = None
    if stuck:
        stuck_ws, _, _ = await open_session(server.port, ["foxglove.websocket.v1"], None,
                                            wait_for={CAMERA, "/sensors", "/audio"},
                                            rcvbuf=4096)
    ws, _, subs = await open_session(server.port, ["foxglove.websocket.v1"], {CAMERA},
                                     wait_for={CAMERA})
    rss0 = _rss_mib()
    counter.start()
    async with ws:
        got = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            batch = await receive(ws, subs, 0.5)
            wall, now = time.monotonic(), robot.time()  # robot time at each arrival:
            got += [(m, now - (wall - m.wall) - m.log_time / 1e9) for m in batch]
    counter.join()
    if stuck_ws is not None:
        clients = server.clients()
        out["stuck_queued_max"] = max(c.most_queued for c in clients)
        out["stuck_dropped"] = sum(c.dropped + c.images_replaced for c in clients)
        await stuck_ws.close()
    frames = [m for m, _ in got if m.topic == CAMERA]
    ages = sorted(age for m, age in got if m.topic == CAMERA)
    out["client_fps"] = (len(frames) - 1) / (frames[-1].wall - frames[0].wall)
    out["age_median_ms"] = 1000 * statistics.median(ages)
    out["age_p95_ms"] = 1000 * ages[int(0.95 * (len(ages) - 1))]
    out["rss_growth_mib"] = _rss_mib() - rss0
    return out


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    with ViewServer("127.0.0.1", 0) as server, connect("emulator://?seed=1") as robot, \
            StreamTap(robot, [ViewSink(server)]):
        time.sleep(1.0)
        for name, stuck in (("alone", False), ("beside a stuck client", True),
                            ("alone again", False)):
            r = asyncio.run(_phase(server, robot, seconds, stuck))
            extra = (f", stuck client: at most {r['stuck_queued_max']} frames queued, "
                     f"{r['stuck_dropped']} dropped or replaced" if stuck else "")
            print(f"{name:22s} robot {r['robot_fps']:5.1f} fps | client {r['client_fps']:5.1f} "
                  f"fps, age median {r['age_median_ms']:5.1f} ms, p95 {r['age_p95_ms']:5.1f} "
                  f"ms | RSS {r['rss_growth_mib']:+5.1f} MiB{extra}")


if __name__ == "__main__":
    main()
