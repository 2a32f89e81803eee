"""A served robot whose URBI link is wedged (its sends block) holds up nobody else.

The served Robot reaches a lockstep emulator through a loopback proxy that stops reading what
the Robot sends, as a robot that stopped reading leaves a TCP link. A big speaker upload then
blocks in the Robot's send on the server. Meanwhile another client's pings, heartbeats and
e-stop must still be answered, and a command queued behind the stuck one must never run late.
(The window is the served Robot's own link timeout, 3 s without a pong; the checks come first
in it.)
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

import aibo_driver
from aibo_driver.conformance import wait_for
from aibo_driver.conformance.faultpeer import CorruptingProxy
from aibo_driver.errors import AiboError, Timeout
from aibo_driver.link.server import LinkServer
from emulator import Emulator
from protocols.link import Heartbeat, Status
from tests.link.test_serve import RawPeer


@pytest.fixture
def wedged():
    """(proxy, served robot, server): the served Robot talks to the emulator via the proxy."""
    with (
        Emulator(seed=5, lockstep=True) as emu,
        CorruptingProxy(("127.0.0.1", emu.port), faults=(), recv_buffer=4096) as proxy,
        aibo_driver.connect(f"urbi://127.0.0.1:{proxy.port}?lockstep=1") as served,
        LinkServer(served, "tcp://127.0.0.1:0") as server,
    ):
        yield proxy, served, server
        proxy.resume()


def test_a_wedged_robot_link_delays_neither_heartbeats_nor_the_estop(wedged):
    proxy, served, server = wedged
    with aibo_driver.connect(server.url) as commander, aibo_driver.connect(server.url) as other:
        commander.motors_on()
        proxy.stall()
        # 40 s of sound: ~2.5 MB of URBI speaker data, more than the socket buffers hold.
        tone = (3000 * np.sin(np.arange(40 * 16000) * 0.3)).astype(np.int16)
        outcome: list[object] = []

        def upload() -> None:
            try:
                outcome.append(commander.play_sound(tone))
            except AiboError as err:
                outcome.append(err)

        uploader = threading.Thread(target=upload, daemon=True)
        uploader.start()
        uploader.join(0.5)
        assert uploader.is_alive(), f"the upload did not block: {outcome}"

        # A command behind the stuck one waits its turn and is dropped, not run late.
        commander.call_timeout = 0.3
        with pytest.raises(Timeout):
            commander.set_led("ledF1", 1.0)
        commander.call_timeout = 2.0
        # The robot's send is stuck on the server; the other clients are still served.
        assert other.ping() > 0
        other.estop()
        assert served.estop_active and other.estop_active
        peer = RawPeer(server)
        try:
            peer.hello()
            peer.send(Heartbeat(peer.client, peer.session))
            status = peer.recv().body
        finally:
            peer.close()
        assert isinstance(status, Status) and status.estop and status.lease == "other"

        proxy.resume()
        uploader.join(10.0)
        assert not uploader.is_alive()
        assert wait_for(lambda: server.stats.dropped_late >= 1, 5.0, interval=0.01)
        assert wait_for(lambda: served.connected, 10.0, interval=0.01)
        commander.release_estop()
        commander.motors_on()  # the robot takes commands again
        commander.set_led("ledF1", 1.0)
