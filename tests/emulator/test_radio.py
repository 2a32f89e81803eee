"""One radio per emulated robot (issue 18): every connection shares the link's air time, as they
share the ERS-7's one 802.11b radio, so two clients streaming the camera at 2 Mbit/s get about
half each; each connection keeps its own send queue."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from emulator.urbi.server import Emulator
from protocols.urbi import ImageMessage, UrbiDecoder

pytestmark = pytest.mark.timeout(60)

BPS = 2_000_000
_FRAME = 104 * 80 * 3  # a raw 104x80 frame: about 10 of them a second fill 2 Mbit/s


class CameraClient:
    """A client streaming raw 104x80 frames (``loop img: camera.val``), noting each arrival."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.sock = socket.create_connection(address, timeout=10)
        self.arrivals: list[tuple[float, int]] = []  # (monotonic s, payload bytes)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.sock.sendall(b"camera.format = 0; camera.resolution = 1; loop img: camera.val,")

    def _read(self) -> None:
        decoder = UrbiDecoder()
        while not self._stop.is_set():
            try:
                data = self.sock.recv(1 << 16)
            except OSError:
                return
            if not data:
                return
            decoder.feed(data)
            while (msg := decoder.next_message()) is not None:
                if isinstance(msg, ImageMessage) and msg.tag == "img":
                    self.arrivals.append((time.monotonic(), len(msg.data)))

    def bytes_between(self, t0: float, t1: float) -> int:
        return sum(n for t, n in list(self.arrivals) if t0 <= t < t1)

    def close(self) -> None:
        self._stop.set()
        self.sock.close()
        self._thread.join(5)


def _stream(clients: int, seconds: float) -> list[int]:
    """Image bytes each of ``clients`` camera clients receives in ``seconds`` (after 1 s of
    warm-up) from one real-time emulator capped at BPS."""
    with Emulator(seed=1, bandwidth=BPS, battery_monitor=False) as emulator:
        streams = [CameraClient(emulator.address) for _ in range(clients)]
        try:
            time.sleep(1.0)
            t0 = time.monotonic()
            time.sleep(seconds)
            t1 = time.monotonic()
            return [c.bytes_between(t0, t1) for c in streams]
        finally:
            for c in streams:
                c.close()


def test_two_camera_clients_share_one_radio() -> None:
    seconds = 3.0
    (alone,) = _stream(1, seconds)
    a, b = _stream(2, seconds)
    air = BPS / 8 * seconds
    # One client alone fills the air; two get about half each, and the air is no wider.
    assert 0.7 * air <= alone <= 1.05 * air, alone / air
    assert 0.7 * air <= a + b <= 1.05 * air, (a + b) / air
    assert 0.35 <= a / (a + b) <= 0.65, (a, b)
    assert a >= 4 * _FRAME and b >= 4 * _FRAME
