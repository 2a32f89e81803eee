"""Tekkotsu's servers over real loopback sockets: rates, images, walk and its watchdog, the
e-stop, the ControllerGUI, sound, one client per port, and the servers beside URBI."""

from __future__ import annotations

import math
import socket
import time

import cv2
import numpy as np
import pytest

from emulator.cli import build_parser
from emulator.errors import ConfigError
from emulator.tekkotsu import TekkotsuEmulator
from emulator.tekkotsu.robot import ESTOP, HEAD, RAWCAM, WALK, WORLD_STATE
from emulator.urbi.server import Emulator
from protocols.tekkotsu import (
    EStopDecoder,
    EStopRequest,
    EStopState,
    GuiDecoder,
    HeadCommand,
    ImageDecoder,
    ImagePacket,
    MicDecoder,
    Refresh,
    SpeakerFrame,
    WalkCommand,
    WorldState,
    WorldState2005,
    WorldStateDecoder,
    decode_datagram,
    encode_command,
    encode_estop,
    encode_gui,
    encode_sound,
)
from protocols.tekkotsu.gui import GuiCommand, select, set_value
from protocols.tekkotsu.image import CONNECTION_REQUEST, JPEG_COLOR

pytestmark = pytest.mark.timeout(30)
HOST = "127.0.0.1"


_OPEN: list[socket.socket] = []


@pytest.fixture(autouse=True)
def _close_clients():
    yield
    while _OPEN:
        _OPEN.pop().close()


class Client:
    """A raw TCP client with a codec decoder (closed after the test)."""

    def __init__(self, port: int, decoder=None, timeout: float = 5.0) -> None:
        self.sock = socket.create_connection((HOST, port), timeout=timeout)
        _OPEN.append(self.sock)
        self.decoder = decoder

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def take(self, n: int, timeout: float = 5.0) -> list:
        """The next ``n`` messages."""
        out: list = []
        end = time.monotonic() + timeout
        while len(out) < n:
            out += list(self.decoder.messages())
            if len(out) >= n:
                break
            assert time.monotonic() < end, f"only {len(out)} of {n} messages"
            data = self.sock.recv(1 << 16)
            assert data, "server closed the connection"
            self.decoder.feed(data)
        return out

    def count_for(self, seconds: float) -> list:
        out: list = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.sock.settimeout(left)
            try:
                data = self.sock.recv(1 << 16)
            except TimeoutError:
                break
            self.decoder.feed(data)
            out += list(self.decoder.messages())
        return out

    def close(self) -> None:
        self.sock.close()


def refused(port: int) -> bool:
    try:
        socket.create_connection((HOST, port), timeout=2).close()
    except ConnectionRefusedError:
        return True
    return False


def connect_when_listening(port: int, decoder=None, timeout: float = 5.0) -> Client:
    end = time.monotonic() + timeout
    while True:
        try:
            return Client(port, decoder)
        except ConnectionRefusedError:
            assert time.monotonic() < end, f"port {port} does not listen again"
            time.sleep(0.02)


def wait_for(predicate, timeout: float = 5.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < end, "condition not reached"
        time.sleep(0.01)


def gui(emu: TekkotsuEmulator) -> Client:
    return Client(emu.port("controller_gui"), GuiDecoder())


def select_and_wait(client: Client, name: str) -> Refresh:
    client.send(encode_gui(select(name)))
    (menu,) = client.take(1)
    assert isinstance(menu, Refresh)
    return menu


@pytest.fixture
def realtime():
    with TekkotsuEmulator(seed=1, free_ports=True, autostart=True) as emu:
        yield emu


@pytest.fixture
def lockstep():
    with TekkotsuEmulator(seed=1, free_ports=True, autostart=True, lockstep=True) as emu:
        yield emu


def test_world_state_every_32_ms_decodes_with_the_codec(realtime) -> None:
    client = Client(realtime.port("world_state"), WorldStateDecoder())
    client.take(1)  # connected and streaming
    packets = client.count_for(1.5)
    assert 1.5 * 31.25 * 0.7 <= len(packets) <= 1.5 * 31.25 * 1.15
    assert all(isinstance(p, WorldState) and p.model == "ERS-7" for p in packets)
    steps = np.diff([p.time_ms for p in packets])
    assert np.all(steps % 32 == 0) and np.median(steps) == 32
    p = packets[-1]
    assert (len(p.outputs), len(p.sensors), len(p.buttons), len(p.duties)) == (47, 11, 10, 18)
    assert 50 <= p.sensors[0] <= 500 and p.sensors[5] < -9  # near IR mm; standing: DAccel ~ -g
    assert p.buttons[:4] == (1.0, 1.0, 1.0, 1.0)  # standing on four paws
    assert p.frame == p.time_ms // 8


def test_world_state_2005_layout_and_lockstep_stamps() -> None:
    with TekkotsuEmulator(free_ports=True, autostart=True, lockstep=True, layout="2005") as emu:
        client = Client(emu.port("world_state"), WorldStateDecoder("2005"))
        time.sleep(0.1)
        assert emu.advance(320) == 320
        packets = client.take(10)
        assert [p.time_ms for p in packets] == list(range(32, 321, 32))
        assert all(isinstance(p, WorldState2005) and len(p.positions) == 18 for p in packets)


def test_lockstep_advances_on_the_gui_extension(lockstep) -> None:
    """``!set emulator.advance=MS``: lockstep without a Python handle (Tekkotsu has no advance
    command); done when the packets stamped at the new time arrive."""
    client = Client(lockstep.port("world_state"), WorldStateDecoder())
    control = gui(lockstep)
    time.sleep(0.1)
    control.send(encode_gui(set_value("emulator.advance", "96")))
    assert [p.time_ms for p in client.take(3)] == [32, 64, 96]
    assert lockstep.time_ms == 96


def _jpeg(packet: ImagePacket) -> np.ndarray:
    (channel,) = packet.channels
    assert channel.format == JPEG_COLOR
    image = cv2.imdecode(np.frombuffer(channel.data, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def test_rawcam_over_tcp_is_a_208x160_jpeg_at_the_camera_rate(realtime) -> None:
    client = Client(realtime.port("rawcam"), ImageDecoder())
    client.take(1)
    packets = client.count_for(1.5)
    assert len(packets) >= 1.5 * 25 * 0.8
    for packet in packets[-3:]:
        assert (packet.width, packet.height) == (208, 160)
        assert _jpeg(packet).shape == (160, 208, 3)
    frames = [p.frame for p in packets]
    assert frames == sorted(frames) and len(set(frames)) == len(frames)


def test_rawcam_over_udp_answers_connection_request_with_an_image(realtime) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    _OPEN.append(sock)
    sock.settimeout(5)
    try:
        sock.sendto(CONNECTION_REQUEST, (HOST, realtime.port("rawcam")))
        first = decode_datagram(sock.recv(1 << 16))  # already an image, not an acknowledgement
        assert isinstance(first, ImagePacket) and _jpeg(first).shape == (160, 208, 3)
        start = time.monotonic()
        more = [decode_datagram(sock.recv(1 << 16)) for _ in range(15)]
        rate = 15 / (time.monotonic() - start)
        assert all(_jpeg(p).shape == (160, 208, 3) for p in more)
        assert rate >= 20  # ~30 fps; the bench measures it
    finally:
        sock.close()


def test_rawcam_settings_change_the_stream(lockstep) -> None:
    control = gui(lockstep)
    cam = Client(lockstep.port("rawcam"), ImageDecoder())
    for key, value in (("y_skip", "2"), ("uv_skip", "3")):
        control.send(encode_gui(set_value(f"vision.rawcam.{key}", value)))
    wait_for(lambda: lockstep.with_robot(lambda r: r.cam.uv_skip) == 3)
    lockstep.advance(64)
    (packet,) = cam.take(1)[-1:]
    assert (packet.width, packet.height) == (104, 80) and _jpeg(packet).shape == (80, 104, 3)
    # Raw planes at two layers: the header has the larger one's size.
    control.send(encode_gui(set_value("vision.rawcam.compression", "none")))
    control.send(encode_gui(set_value("vision.rawcam.uv_skip", "4")))
    control.send(encode_gui(GuiCommand("set", "vision.rawcam_interval=100")))  # PYRO's key
    wait_for(lambda: lockstep.with_robot(lambda r: r.cam.interval) == 100)
    cam.count_for(0.2)
    lockstep.advance(1000)
    packets = cam.count_for(0.5)
    # No two frames closer than 100 ms; each as soon as a camera frame (32 ms grid) allows.
    assert 6 <= len(packets) <= 10
    assert all(100 <= d <= 100 + 64 for d in np.diff([p.time_ms for p in packets]))
    channels = packets[-1].channels
    assert (packets[-1].width, packets[-1].height) == (104, 80)
    assert [(c.width, c.height, c.channel_id) for c in channels] == [
        (104, 80, 0),
        (26, 20, 1),
        (26, 20, 2),
    ]


def test_walk_moves_the_robot_and_the_watchdog_stops_it_after_3_s(lockstep) -> None:
    estop = Client(lockstep.port("estop"), EStopDecoder())
    estop.send(encode_estop(EStopRequest("start")))
    assert estop.take(1) == [EStopState(False)]
    walk = Client(lockstep.port("walk"))
    walk.send(encode_command(WalkCommand("f", 1.0)) + encode_command(WalkCommand("r", 0.5)))
    wait_for(lambda: lockstep.with_robot(lambda r: r.walk_velocity["r"]) == 0.5)
    x0, y0, h0 = lockstep.with_world(lambda w: w.robot_pose)
    lockstep.advance(1000)
    x1, y1, h1 = lockstep.with_world(lambda w: w.robot_pose)
    assert math.hypot(x1 - x0, y1 - y0) > 0.05 and h1 > h0  # forward and to the left
    lockstep.advance(2100)  # 3.1 s after the last command
    pose = lockstep.with_world(lambda w: w.robot_pose)
    lockstep.advance(1000)
    assert lockstep.with_world(lambda w: w.robot_pose) == pose
    assert lockstep.with_robot(lambda r: r.walk_velocity) == {"f": 0.0, "s": 0.0, "r": 0.0}
    # A heartbeat within the 3 s keeps it walking.
    walk.send(encode_command(WalkCommand("f", 0.5)))
    wait_for(lambda: lockstep.with_robot(lambda r: r.walk_velocity["f"]) == 0.5)
    for _ in range(3):
        lockstep.advance(2000)
        walk.send(encode_command(WalkCommand("f", 0.5)))
        wait_for(lambda: lockstep.with_robot(lambda r: r.last_walk_ms) == lockstep.time_ms)
    before = lockstep.with_world(lambda w: w.robot_pose)
    lockstep.advance(500)
    assert lockstep.with_world(lambda w: w.robot_pose) != before


def test_walk_closes_once_its_client_has_gone(lockstep) -> None:
    port = lockstep.port("walk")
    walk = Client(port)
    walk.send(encode_command(WalkCommand("f", 0.0)))
    wait_for(lambda: lockstep.with_robot(lambda r: r.last_walk_ms) is not None)
    walk.close()
    wait_for(lambda: lockstep.with_robot(lambda r: WALK not in r.running))
    assert refused(port)
    control = gui(lockstep)
    menu = select_and_wait(control, WALK)
    assert "running" in next(i for i in menu.items if i.name == WALK).description[0]
    connect_when_listening(port).close()


def test_estop_answers_refresh_and_announces_only_changes(lockstep) -> None:
    client = Client(lockstep.port("estop"), EStopDecoder())
    client.send(encode_estop(EStopRequest("refresh")))
    assert client.take(1) == [EStopState(True)]  # the robot boots e-stopped
    head = Client(lockstep.port("head"))
    head.send(encode_command(HeadCommand("p", 1.0)))  # held while e-stopped
    client.send(b"start\nstart\nrefresh\nstop\n")  # the second start changes nothing
    assert client.take(3) == [EStopState(False), EStopState(False), EStopState(True)]
    client.sock.settimeout(0.2)
    with pytest.raises(TimeoutError):
        client.sock.recv(16)
    lockstep.advance(1000)
    assert abs(lockstep.with_world(lambda w: w.joint("headPan"))) < 0.01
    client.send(encode_estop(EStopRequest("start")))
    assert client.take(1) == [EStopState(False)]
    head.send(encode_command(HeadCommand("p", 1.0)))
    wait_for(lambda: not lockstep.with_robot(lambda r: r.estopped))
    time.sleep(0.1)
    lockstep.advance(1000)
    assert lockstep.with_world(lambda w: w.joint("headPan")) > 1.0  # to the left end


def test_gui_select_starts_and_stops_servers() -> None:
    with TekkotsuEmulator(free_ports=True) as emu:
        port = emu.port("world_state")
        assert refused(port)  # nothing but the GUI listens at boot
        control = gui(emu)
        control.send(encode_gui(GuiCommand("refresh")))
        (menu,) = control.take(1)
        assert [i.name for i in menu.items][:5] == [WALK, HEAD, ESTOP, WORLD_STATE, RAWCAM]
        assert all(i.description[0].endswith("stopped") for i in menu.items)
        menu = select_and_wait(control, WORLD_STATE)
        assert (
            next(i for i in menu.items if i.name == WORLD_STATE).description[0].endswith("running")
        )
        client = Client(port, WorldStateDecoder())
        assert isinstance(client.take(1)[0], WorldState)
        select_and_wait(control, "-" + WORLD_STATE)  # '-' starts: already running, no change
        client.take(1)
        select_and_wait(control, "#" + WORLD_STATE)  # '#' stops
        assert client.sock.recv(1 << 16) == b"" or client.sock.recv(1 << 16) == b""
        assert refused(port)


def test_microphone_frames_are_2048_bytes_every_32_ms(lockstep) -> None:
    client = Client(lockstep.port("microphone"), MicDecoder())
    time.sleep(0.1)
    lockstep.advance(320)
    frames = client.take(10)
    assert all(len(f.data) == 2048 and (f.rate, f.bits, f.stereo) == (16000, 16, True)
               for f in frames)  # fmt: skip
    client.sock.settimeout(0.2)
    with pytest.raises(TimeoutError):
        client.sock.recv(1)  # one frame per 32 ms cycle, no more


def test_speaker_frames_reach_the_loudspeaker(lockstep) -> None:
    client = Client(lockstep.port("speaker"))
    tone = (8000 * np.sin(np.arange(8000) * 0.3)).astype("<i2").tobytes()
    client.send(encode_sound(SpeakerFrame(16000, 16, tone)))
    wait_for(lambda: lockstep.with_world(lambda w: w.speaker_remaining) > 0.4)


def test_one_client_per_port_and_listening_again(realtime) -> None:
    port = realtime.port("world_state")
    first = Client(port, WorldStateDecoder())
    first.take(1)
    assert refused(port)
    first.close()
    second = connect_when_listening(port, WorldStateDecoder())
    assert isinstance(second.take(1)[0], WorldState)


def test_port_offset_shifts_the_robot_table() -> None:
    emu = TekkotsuEmulator(port_offset=7)
    assert emu.ports["world_state"] == 10038 and emu.ports["rawcam"] == 10018
    with pytest.raises(ConfigError):
        TekkotsuEmulator(port_offset=60000)
    args = build_parser().parse_args(["--firmware", "both", "--port-offset", "100"])
    assert (args.firmware, args.port_offset, args.tekkotsu_layout) == ("both", 100, "4.0")
    assert build_parser().parse_args([]).firmware == "urbi"


def test_beside_urbi_the_servers_follow_the_same_world() -> None:
    with Emulator(seed=2, lockstep=True) as urbi:
        tek = TekkotsuEmulator(free_ports=True, autostart=True, lockstep=True, urbi=urbi).start()
        try:
            client = Client(tek.port("world_state"), WorldStateDecoder())
            time.sleep(0.1)
            urbi.advance(96)
            assert [p.time_ms for p in client.take(3)] == [32, 64, 96]
            urbi.with_world(lambda w: w.set_joint("headPan", 0.5))
            urbi.advance(640)
            packets = client.take(20)
            assert packets[-1].outputs[13] == pytest.approx(0.5, abs=1e-6)  # NECK pan
        finally:
            tek.stop()
        assert "step" not in urbi.with_world(lambda w: vars(w))  # unhooked
