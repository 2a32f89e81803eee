"""`aibo view` and `aibo experiment --view` with a real WebSocket client (the `websockets`
library speaking the Foxglove protocol), on loopback: both subprotocol names, the advertised
channels and schemas, camera frames and the brain's state decoded, and a stuck viewer that
changes nothing of a seed's run and costs bounded memory."""

import asyncio
import base64
import hashlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
import websockets
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

from aibo_driver.recording.messages import SCHEMAS, schema_of
from aibo_driver.view.server import ViewServer
from brain.aibo.experiments import run_experiment
from brain.aibo.view import watcher
from tests.view.wsclient import open_session, receive

ROOT = Path(__file__).resolve().parents[2]
CAMERA = "/camera/compressed"


@pytest.fixture(scope="module")
def aibo_view():
    """`aibo view 'emulator://?seed=1' --port 0` in a child process; yields its port."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys, aibo_cli; sys.exit(aibo_cli.main(sys.argv[1:]))",
         "view", "emulator://?seed=1", "--port", "0", "--seconds", "120"],
        cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True,
    )
    try:
        port = None
        deadline = time.monotonic() + 60
        while port is None and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            found = re.search(r"on ws://127\.0\.0\.1:(\d+)", line)
            port = int(found.group(1)) if found else None
        assert port is not None, "aibo view did not say where it listens"
        yield port
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        proc.stderr.close()


def _run(coro):
    return asyncio.run(coro)


@pytest.mark.realtime
def test_a_foxglove_websocket_v1_client_gets_the_camera_at_the_robots_rate(aibo_view):
    async def scenario():
        topics = {CAMERA, CAMERA + "/meta", "/perception", "/sensors"}
        ws, session, subs = await open_session(aibo_view, ["foxglove.websocket.v1"], topics,
                                               wait_for=topics)
        async with ws:
            got = await receive(ws, subs, 3.0)
        return session, got

    session, got = _run(scenario())
    assert session.subprotocol == "foxglove.websocket.v1"
    by_topic = {c["topic"]: c for c in session.channels.values()}
    camera = by_topic[CAMERA]
    assert (camera["schemaName"], camera["encoding"], camera["schemaEncoding"]) == (
        "foxglove.CompressedImage", "protobuf", "protobuf")
    assert base64.b64decode(camera["schema"]) == schema_of("foxglove.CompressedImage").data
    assert by_topic["/sensors"]["schemaEncoding"] == "jsonschema"
    assert json.loads(by_topic["/perception"]["schema"]) == SCHEMAS["aibo.Perception"]
    frames = [m for m in got if m.topic == CAMERA]
    image = CompressedImage.FromString(frames[-1].data)
    pixels = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert pixels.shape == (160, 208, 3) and image.format == "jpeg"
    assert image.timestamp.seconds * 10**9 + image.timestamp.nanos == frames[-1].log_time
    fps = (len(frames) - 1) / (frames[-1].wall - frames[0].wall)
    assert fps > 20, f"{fps:.1f} camera frames/s at the client (the robot sends 30)"
    perception = [json.loads(m.data) for m in got if m.topic == "/perception"]
    validator = jsonschema.Draft202012Validator(SCHEMAS["aibo.Perception"])
    for msg in perception:
        validator.validate(msg)
    assert any(msg["ball_pink_pixels"] for msg in perception)  # the ball is in view at start


def test_the_sdk_name_is_accepted_and_no_name_is_refused(aibo_view):
    async def scenario():
        ws, session, subs = await open_session(aibo_view, ["foxglove.sdk.v1"], {CAMERA},
                                               wait_for={CAMERA})
        async with ws:
            got = await receive(ws, subs, 5.0, until=lambda got: len(got) >= 3)
        with pytest.raises(websockets.InvalidStatus) as refused:
            await websockets.connect(f"ws://127.0.0.1:{aibo_view}")  # offers no subprotocol
        return session, got, refused.value

    session, got, refused = _run(scenario())
    assert session.subprotocol == "foxglove.sdk.v1" and len(got) >= 3
    assert refused.response.status_code == 400


# ------------------------------------------------------------------------ the brain's channels

SEED, MINUTES = 5, 1.0


def _digest(run_dir: Path) -> str:
    """The run's robot-time results: its events (all but the header) and metrics."""
    events = (run_dir / "events.jsonl").read_bytes().partition(b"\n")[2]
    metrics = json.loads((run_dir / "results.json").read_text())["metrics"]
    return hashlib.sha256(events + json.dumps(metrics, sort_keys=True).encode()).hexdigest()


def _rss() -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmRSS:"))


def test_a_stuck_viewer_changes_nothing_and_its_queue_stays_bounded(tmp_path):
    """Experiment 2 with a viewer that subscribes to everything, reads the brain's state, then
    stops reading for 10 s: the same events as without a viewer, a bounded outbox, and fresh
    frames once it reads again."""
    run_experiment("2", tmp_path / "alone", seed=SEED, minutes=MINUTES)
    limit = 64
    with ViewServer("127.0.0.1", 0, limit=limit) as server:
        result: dict = {}

        def experiment():
            result["out"] = run_experiment("2", tmp_path / "viewed", seed=SEED, minutes=MINUTES,
                                           attach=watcher(server))

        async def viewer():
            ws, session, subs = await open_session(
                server.port, ["foxglove.websocket.v1"], None,
                wait_for={CAMERA, "/brain/state", "/brain/thresholds", "/brain/decision"})
            async with ws:
                first = await receive(ws, subs, 30.0,
                                      until=lambda got: any(m.topic == "/brain/state"
                                                            for m in got))
                rss0, peak = _rss(), 0
                stuck_until = time.monotonic() + 10.0
                while time.monotonic() < stuck_until:  # not reading: the socket fills up
                    await asyncio.sleep(0.25)
                    queued = [c.queued for c in server.clients()]
                    peak = max([peak, *queued])
                rss1 = _rss()
                clients = server.clients()
                after = await receive(ws, subs, 2.0)
            return session, first, after, peak, rss1 - rss0, clients

        thread = threading.Thread(target=experiment)
        thread.start()
        session, first, after, peak, grown, clients = _run(viewer())
        thread.join(120)
        assert not thread.is_alive()
    assert _digest(tmp_path / "viewed") == _digest(tmp_path / "alone")
    state = json.loads(next(m for m in first if m.topic == "/brain/state").data)
    assert {"ball", "destination", "skill", "option", "intrinsic_reward"} <= set(state)
    topics = {c["topic"] for c in session.channels.values()}
    assert {"/brain/decision", "/perception", "/sensors", "/audio"} <= topics
    # the outbox: at most `limit` message data, one image per image subscription, text frames
    assert peak <= limit + 8, peak
    assert grown < 64 * 2**20, f"the process grew {grown / 2**20:.0f} MiB while the viewer hung"
    assert after, "the viewer gets messages again once it reads"
    assert len(clients) == 1 and clients[0].dropped + clients[0].images_replaced > 0


@pytest.mark.realtime
def test_the_view_publishes_the_emulators_pose_at_10_hz(aibo_view):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    async def scenario():
        ws, session, subs = await open_session(aibo_view, ["foxglove.websocket.v1"], {"/tf"},
                                               wait_for={"/tf"})
        async with ws:
            got = await receive(ws, subs, 3.0)
        return session, got

    session, got = _run(scenario())
    tf = next(c for c in session.channels.values() if c["topic"] == "/tf")
    assert (tf["schemaName"], tf["encoding"]) == ("foxglove.FrameTransforms", "protobuf")
    poses = [FrameTransforms.FromString(m.data) for m in got if m.topic == "/tf"]
    assert 20 <= len(poses) <= 32, f"{len(poses)} poses in 3 s (10 Hz of robot time)"
    frames = {t.child_frame_id for t in poses[-1].transforms}
    assert frames == {"body", "head", "camera", "ball", "speaker", "experimenter"}
    times = [m.log_time for m in got if m.topic == "/tf"]
    assert times == sorted(times) and len(set(times)) == len(times)
