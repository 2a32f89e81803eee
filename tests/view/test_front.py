"""The view's front door against malformed or oversized client frames and a client that lets
protocol frames pile up: the session survives what it can, the rest is bounded."""

from __future__ import annotations

import asyncio
import json

import pytest
import websockets

from aibo_driver.view.front import CLIENT_MAX_SIZE, ClientStats, Outbox, _note_client
from aibo_driver.view.server import ViewServer

pytestmark = pytest.mark.timeout(60)

_BAD_OPS = [
    {"op": "unsubscribe", "subscriptionIds": [[1]]},
    {"op": "unsubscribe", "subscriptionIds": 7},
    {"op": "subscribe", "subscriptions": "all"},
    {"op": "subscribe", "subscriptions": [{"id": [1], "channelId": 1}]},
    {"op": "subscribe", "subscriptions": [{"id": 3, "channelId": [1]}]},
    {"op": "subscribe", "subscriptions": [{"id": True, "channelId": 1}]},
]


@pytest.mark.parametrize("op", _BAD_OPS)
def test_a_malformed_subscription_op_is_ignored_not_a_type_error(op):
    subs = {1: 5}
    _note_client(json.dumps(op), subs)
    assert all(isinstance(s, int) and isinstance(c, int) for s, c in subs.items())


def test_protocol_frames_are_bounded_too():
    outbox = Outbox(ClientStats("foxglove.websocket.v1"), limit=4)
    accepted = [outbox.put(json.dumps({"op": "status", "i": i})) for i in range(40)]
    assert all(accepted[: outbox.frame_limit]) and not accepted[-1]


def test_the_session_survives_malformed_ops_and_an_oversized_frame_ends_only_that_client():
    async def session(port):
        url = f"ws://127.0.0.1:{port}"
        async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"],
                                      max_size=None) as ws:
            assert json.loads(await asyncio.wait_for(ws.recv(), 10))["op"] == "serverInfo"
            for op in _BAD_OPS:
                await ws.send(json.dumps(op))
            await asyncio.sleep(0.5)
            pong = await ws.ping()
            await asyncio.wait_for(pong, 5)  # answered: the relay still runs
        async with websockets.connect(url, subprotocols=["foxglove.websocket.v1"],
                                      max_size=None) as big:
            await asyncio.wait_for(big.recv(), 10)
            await big.send(b"\x01" * (CLIENT_MAX_SIZE + 1))
            with pytest.raises(websockets.ConnectionClosed) as closed:
                await asyncio.wait_for(big.recv(), 10)
            return closed.value.rcvd.code

    with ViewServer("127.0.0.1", 0) as server:
        code = asyncio.run(session(server.port))
        assert code == 1009  # message too big


def test_one_place_for_the_image_schemas_the_port_and_the_touch_sensors():
    import argparse

    from aibo_driver.perception.touch import CHIN, TOUCH_PADS, TOUCH_SENSORS
    from aibo_driver.recording.messages import IMAGE_SCHEMAS, camera_records
    from aibo_driver.types import CameraFrame
    from aibo_driver.view import front
    from aibo_driver.view.server import DEFAULT_PORT
    from brain.aibo import cli

    made = {camera_records(CameraFrame(1.0, 1, 1, 1, fmt, data))[1].schema
            for fmt, data in (("jpeg", b"xy"), ("YCbCr", b"abc"))}
    assert made == IMAGE_SCHEMAS and front.IMAGE_SCHEMAS is IMAGE_SCHEMAS
    parser = argparse.ArgumentParser()
    cli.add_parser(parser.add_subparsers())
    assert parser.parse_args(["experiment", "2"]).view_port == DEFAULT_PORT
    assert TOUCH_SENSORS[:2] == ("headSensor", CHIN)
    assert sorted(TOUCH_SENSORS) == sorted({*TOUCH_PADS, CHIN})
