"""The URBI server over raw sockets: banner, prefixes, values, BIN framing, devices, jobs,
lockstep, several clients, the send queue, link impairments, dropped connections and the CLI."""

from __future__ import annotations

import io
import itertools
import math
import re
import signal
import socket
import subprocess
import sys
import time
import wave

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from emulator.clock import LockstepClock, RealTimeClock
from emulator.impairments import SEND_QUEUE_MAX
from emulator.urbi.kernel import Kernel
from emulator.urbi.server import Emulator
from emulator.world.simulation import World
from protocols.urbi import (
    ErrorMessage,
    ImageMessage,
    Message,
    NumberMessage,
    SoundMessage,
    SystemMessage,
    UrbiDecoder,
    commands,
    parse_pong,
)

pytestmark = pytest.mark.timeout(60)


class Client:
    """A raw-socket URBI client that keeps every byte and decodes messages as they come."""

    def __init__(self, address: tuple[str, int], *, rcvbuf: int | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf is not None:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        self.sock.settimeout(10)
        self.sock.connect(address)
        self.decoder = UrbiDecoder()
        self.raw = bytearray()
        self.messages: list[Message] = []

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def _more(self) -> None:
        data = self.sock.recv(1 << 16)
        if not data:
            raise ConnectionError("server closed the connection")
        self.raw += data
        self.decoder.feed(data)
        while (msg := self.decoder.next_message()) is not None:
            self.messages.append(msg)

    def until(self, tag: str, count: int = 1) -> list[Message]:
        """Read until ``count`` messages carry ``tag``; returns (and forgets) all read so far."""
        while sum(m.tag == tag for m in self.messages) < count:
            self._more()
        seen, cut = 0, 0
        for cut, msg in enumerate(self.messages, start=1):  # noqa: B007
            seen += msg.tag == tag
            if seen == count:
                break
        out, self.messages = self.messages[:cut], self.messages[cut:]
        return out

    def ask(self, text: str, tag: str = "q") -> Message:
        """``tag: text;`` and its one reply."""
        self.send(f"{tag}: {text};".encode())
        return self.until(tag)[-1]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def emu():
    with Emulator(seed=3, lockstep=True) as emulator:
        yield emulator


@pytest.fixture
def client(emu):
    c = Client(emu.address)
    c.until("power")  # banner, ident, and CLIENT.INI's first battery line
    yield c
    c.close()


# ----------------------------------------------------------------------------- session start


def test_banner_ident_and_battery_monitor(emu) -> None:
    c = Client(emu.address)
    msgs = c.until("power")
    lines = bytes(c.raw).split(b"\n")
    assert lines[0] == b"[00000000:start] " + b"*" * 62
    assert lines[1] == (
        b"[00000000:start] *** URBI Language specif 1.0 - Copyright (C) 2006  Gostai SAS"
    )
    assert lines[2] == b"[00000000:start] *** URBI Kernel version 1.0 rev. 153 "
    starts = [m for m in msgs if m.tag == "start"]
    assert len(starts) == 6 and all(isinstance(m, SystemMessage) for m in starts)
    ident = msgs[len(starts)]
    assert ident.tag == "ident" and re.fullmatch(r"ID: U\d{9}", ident.text)
    battery = lines[len(starts) + 1]
    assert re.fullmatch(rb"\[00000000:power\] \*\*\* Battery at \d+\.\d{6} %", battery)
    c.close()


def test_prefix_notag_and_number_format(client) -> None:
    start = len(client.raw)
    client.send(b"a: 1 + 2; 1.5 * 3; b: \"text\";")
    client.until("b")
    assert bytes(client.raw[start:]) == (
        b'[00000000:a] 3.000000\n[00000000:notag] 4.500000\n[00000000:b] "text"\n'
    )


def test_errors_keep_the_connection_usable(client) -> None:
    start = len(client.raw)
    client.send(b"x: foo; y: 1 + ; z: headPan.bogus; ok: 7;")
    client.until("ok")
    assert bytes(client.raw[start:]) == (
        b"[00000000:x] !!! Unknown identifier: foo\n"
        b"[00000000:error] !!! Parse error: unexpected ';' at byte 15\n"
        b"[00000000:z] !!! Unknown identifier: headPan.bogus\n"
        b"[00000000:ok] 7.000000\n"
    )
    rng = np.random.default_rng(0)
    # Whatever the garbage left open (a block comment, brackets) is closed by "*/", a closer
    # and a newline: the parser resyncs and the connection goes on.
    client.send(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes() + b"*/\n)}]\n;\n")
    reply = client.ask("ping", "after")
    assert isinstance(reply, SystemMessage) and reply.text.startswith("pong")


def test_motoron_answers_the_rev153_deprecation_line(client) -> None:
    start = len(client.raw)
    client.send(b"motoron; p: ping;")
    client.until("p")
    assert bytes(client.raw[start:]).startswith(
        b'[00000000:notag] !!! This command is no longer valid. Please use "motor on" instead\n'
    )


def test_ping_reports_robot_time(emu, client) -> None:
    emu.advance(96)
    reply = client.ask("ping", "uping")
    assert client.raw.endswith(b"[00000096:uping] *** pong time=96.000000\n")
    assert parse_pong(reply) == 96.0


# ----------------------------------------------------------------------------- binaries


def test_bin_framing_is_exact(client) -> None:
    start = len(client.raw)
    client.send(b"img: camera.val; p: ping;")
    client.until("p")
    raw = bytes(client.raw[start:])
    m = re.match(rb"\[00000000:img\] BIN (\d+) jpeg 208 160\n", raw)
    assert m is not None
    size = int(m.group(1))
    data = raw[m.end() : m.end() + size]
    assert data[:2] == b"\xff\xd8" and data[-2:] == b"\xff\xd9"
    assert raw[m.end() + size :] == b"[00000000:p] *** pong time=0.000000\n"  # no newline between


@pytest.mark.parametrize(("resolution", "shape"), [(0, (160, 208)), (1, (80, 104)), (2, (40, 52))])
def test_jpeg_frames_decode_at_the_requested_resolution(client, resolution, shape) -> None:
    client.send(f"camera.resolution = {resolution}; camera.jpegfactor = 75;".encode())
    img = client.ask("camera.val", "img")
    assert isinstance(img, ImageMessage) and img.format == "jpeg"
    assert (img.height, img.width) == shape
    frame = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
    assert frame is not None and frame.shape == (*shape, 3)
    assert client.ask("camera.width", "w").value == shape[1]


def test_camera_reconstruct_is_read_back_and_leaves_the_images_as_they_were(client) -> None:
    assert client.ask("camera.reconstruct", "r").value == 0.0
    before = client.ask("camera.val", "img")
    client.send(b"camera.reconstruct = 1;")
    assert client.ask("camera.reconstruct", "r").value == 1.0
    after = client.ask("camera.val", "img")  # the same robot time (lockstep): the same frame
    assert isinstance(after, ImageMessage) and (after.width, after.height) == (208, 160)
    assert after.data == before.data
    refused = client.ask("camera.reconstruct = 3", "bad")
    assert isinstance(refused, ErrorMessage) and refused.text == "camera.reconstruct must be 0 or 1"
    assert client.ask("camera.reconstruct", "r").value == 1.0


@pytest.mark.parametrize("sep", [b",", b";", b"|", b"&"])
def test_a_client_asking_for_nine_images_with_a_for_loop_gets_nine(client, sep) -> None:
    # A bandwidth-measuring client's request (URBI 1.0 tutorial, chapter 4), a ping behind it.
    client.send(b"for (i=0; i<9; i++) img: camera.val" + sep + b" p: ping;")
    client.send(b"adv: emulator.advance(384);")  # in band: after the request, 12 cycles
    msgs = client.until("adv")
    images = [m for m in msgs if m.tag == "img"]
    assert len(images) == 9 and all(isinstance(m, ImageMessage) for m in images)
    assert [m.time_ms for m in images] == [32 * k for k in range(9)]  # one per work cycle
    (pong,) = [m for m in msgs if m.tag == "p"]
    assert pong.time_ms == (288 if sep in (b";", b"|") else 0)  # after the loop, or with it
    assert not [m for m in msgs if isinstance(m, ErrorMessage)]


def test_stop_ends_a_tagged_for_loop(client) -> None:
    client.send(b"cam: for (i=0; i<100; i++) img: camera.val, adv: emulator.advance(96);")
    client.until("adv")
    client.send(b"stop cam; n: i; adv: emulator.advance(160);")
    msgs = client.until("adv")
    assert [m.value for m in msgs if m.tag == "n"] == [4.0]  # passes at 0, 32, 64 and 96 ms
    assert not [m for m in msgs if m.tag == "img"]


def test_ycbcr_payload_is_three_bytes_per_pixel(client) -> None:
    assert client.ask("camera.format").value == 1.0  # the kernel's default: JPEG
    client.send(b"camera.format = 0; camera.resolution = 1;")
    img = client.ask("camera.val", "img")
    assert isinstance(img, ImageMessage) and img.format == "YCbCr"
    assert (img.width, img.height) == (104, 80) and len(img.data) == 104 * 80 * 3


def _ear_levels(emu, client, heading: float) -> tuple[float, float]:
    """RMS of the left and right microphone over 11 buffers, robot at ``heading``."""
    emu.with_world(lambda w: w.place_robot(0.6, 1.07, heading))
    client.send(b"m: loop {mic: micro.val},")
    emu.advance(320)
    client.send(b"stop m; p: ping;")
    buffers = [m for m in client.until("p") if m.tag == "mic"]
    assert len(buffers) == 11
    pcm = np.concatenate([np.frombuffer(m.data, "<i2").reshape(-1, 2) for m in buffers])
    left, right = np.sqrt(np.mean(pcm.astype(float) ** 2, axis=0))
    return left, right


def test_micro_is_16khz_stereo_and_the_ear_facing_the_tone_is_louder(emu, client) -> None:
    mic = client.ask("micro.val", "mic")
    assert isinstance(mic, SoundMessage)
    params = (mic.format, mic.channels, mic.rate, mic.bits, mic.sample_format)
    assert params == ("raw", 2, 16000, 16, 1)
    assert len(mic.data) == 2048
    assert client.raw.find(b"BIN 2048 raw 2 16000 16 1\n") > 0
    # The tone speaker stands at the west wall: facing north it is on the robot's left.
    left, right = _ear_levels(emu, client, math.pi / 2)
    assert left > 1.2 * right
    left, right = _ear_levels(emu, client, -math.pi / 2)
    assert right > 1.2 * left


def _tone(seconds: float, rate: int = 16000) -> bytes:
    t = np.arange(int(seconds * rate)) / rate
    return (8000 * np.sin(2 * np.pi * 440 * t)).astype("<i2").tobytes()


def test_speaker_uploads_play_into_the_room(client) -> None:
    client.send(commands.upload("speaker", _tone(0.5)))
    remain = client.ask("speaker.remain", "r")
    assert isinstance(remain, NumberMessage) and 400 < remain.value <= 500
    buf = io.BytesIO()
    with wave.open(buf, "wb") as wav:
        wav.setnchannels(1)
        wav.setsampwidth(2)
        wav.setframerate(16000)
        wav.writeframes(_tone(0.25))
    client.send(commands.upload("speaker", buf.getvalue(), fmt="wav"))
    assert client.ask("speaker.remain", "r2").value > remain.value
    client.send(commands.upload("speaker", b"\x00\x00" * 100, rate=44100) + b"p: ping;")
    errors = [m for m in client.until("p") if isinstance(m, ErrorMessage)]
    assert [e.text for e in errors] == ["Aibo can only handle 16K16B or 8K8B sound"]


# ----------------------------------------------------------------------------- devices, jobs


def test_timed_joint_move_moves_and_reads_back(emu, client) -> None:
    client.send(b"motor on; headPan.val = 40 time:640,")
    emu.advance(320)
    middle = client.ask("headPan.val", "mid").value
    emu.advance(480)
    end = client.ask("headPan", "end").value  # the bare name stands for .val
    assert 10 < middle < 30
    assert end == pytest.approx(40, abs=0.5)
    valn = client.ask("headPan.valn", "n").value
    assert valn == pytest.approx((40 + 91) / 182, abs=0.01)


def test_semicolon_waits_for_a_timed_move(emu, client) -> None:
    client.send(b"headPan.val = -30 time:320; after: headPan.val;")
    emu.advance(288)
    assert not any(m.tag == "after" for m in client.messages)
    emu.advance(64)
    (after,) = [m for m in client.until("after") if m.tag == "after"]
    assert after.time_ms == 320 and after.value == pytest.approx(-30, abs=0.5)


def test_motor_off_stops_joints_moving(emu, client) -> None:
    client.send(b"motor off; headTilt.val = 40 time:320,")
    emu.advance(640)
    assert client.ask("headTilt.load", "l").value == 0.0
    still = client.ask("headTilt.val", "v").value
    assert abs(still) < 1
    client.send(b"motors switch; headTilt.val = 40 time:320,")
    emu.advance(640)
    assert client.ask("headTilt.load", "l").value == 1.0
    assert client.ask("headTilt.val", "v").value == pytest.approx(40, abs=0.5)


def test_loop_runs_once_per_cycle_and_stop_ends_it(emu, client) -> None:
    client.send(b"l: loop {x: accelZ.val},")
    emu.advance(320)
    client.send(b"stop l;")
    xs = [m for m in client.until("x", 11) if m.tag == "x"]
    assert [m.time_ms for m in xs] == list(range(0, 321, 32))
    assert all(-11 < m.value < -8 for m in xs)  # standing still: about -g (m/s^2)
    emu.advance(320)
    client.ask("ping", "p")
    assert not any(m.tag == "x" for m in client.messages)


def test_every_fires_on_the_first_cycle_after_each_period(emu, client) -> None:
    client.send(b"e: every (100) y: 1,")
    emu.advance(320)
    client.send(b"stop e;")
    ys = [m for m in client.until("y", 4) if m.tag == "y"]
    assert [m.time_ms for m in ys] == [0, 128, 224, 320]


def test_walk_blocks_for_its_duration_and_moves_the_robot(emu, client) -> None:
    before = emu.with_world(lambda w: w.robot_pose)
    client.send(b"motor on; robot.walk(640); done: ping;")
    emu.advance(608)
    assert not any(m.tag == "done" for m in client.messages)
    emu.advance(64)
    (done,) = [m for m in client.until("done") if m.tag == "done"]
    assert done.time_ms == 640
    after = emu.with_world(lambda w: w.robot_pose)
    assert math.dist(before[:2], after[:2]) > 0.01
    # robot.stopwalk() (motion.u: stop walk) releases a blocked walk at once.
    client.send(b"robot.walk(60000), robot.stopwalk(); again: ping;")
    assert client.until("again")[-1].time_ms == 672
    assert client.ask("robot.walkspeed", "ws").value == 1000.0


def test_several_clients_at_once(emu) -> None:
    clients = [Client(emu.address) for _ in range(3)]
    idents = [next(m.text for m in c.until("power") if m.tag == "ident") for c in clients]
    assert len(set(idents)) == 3
    for i, c in enumerate(clients):
        c.send(f"me: {i};".encode())
    for i, c in enumerate(clients):
        assert c.until("me")[-1].value == i
    clients[0].send(b"shared: loop {t: 1},")  # a loop on one connection, read by its owner only
    emu.advance(64)
    assert len([m for m in clients[0].until("t", 3) if m.tag == "t"]) == 3
    clients[1].send(b"stop shared;")  # tags are global, as in the kernel
    emu.advance(64)
    assert clients[1].ask("ping", "p").time_ms == 128
    clients[0].ask("ping", "p")
    assert not any(m.tag == "t" for m in clients[0].messages)
    for c in clients:
        c.close()


# ----------------------------------------------------------------------------- lockstep


_SCRIPT = (
    b"motor on;"
    b"cam: loop {img: camera.val},"
    b"snd: loop {mic: micro.val},"
    b"sens: loop {a: accelX & b: accelZ & d: distance & h: headPan & p: pawLF},"
    b"robot.walk(1500),"
    b"headPan.val = 30 time:900,"
    b"adv1: emulator.advance(1000);"
    b"robot.turn(600),"
    b"adv2: emulator.advance(1000);"
)


def _recorded_run(seed: int) -> bytes:
    with Emulator(seed=seed, lockstep=True) as emulator:
        c = Client(emulator.address)
        c.send(_SCRIPT)
        c.until("adv2")
        c.close()
        return bytes(c.raw)


def test_lockstep_same_seed_same_bytes() -> None:
    first, second = _recorded_run(11), _recorded_run(11)
    assert first == second
    assert first.count(b"jpeg 208 160\n") == 63  # t = 0, 32, ..., 1984
    assert first.endswith(b"[00001984:adv2] *** advanced 1984\n")
    assert _recorded_run(12) != first


def test_advance_reply_follows_all_output_stamped_up_to_it(emu, client) -> None:
    client.send(b"l: loop {x: 1}, a: emulator.advance(100);")
    msgs = client.until("a")
    assert msgs[-1].text == "advanced 96"
    assert [m.time_ms for m in msgs if m.tag == "x"] == [0, 32, 64, 96]


def _head_after_advance(*writes: bytes) -> list[tuple[int, float]]:
    """Send ``writes`` one by one to a fresh lockstep emulator; (time, headPan) per cycle."""
    with Emulator(seed=3, lockstep=True) as emulator:
        c = Client(emulator.address)
        c.until("power")
        c.send(b"l: loop {p: headPan.val},")
        for data in writes:
            c.send(data)
        msgs = c.until("a2")
        c.close()
    return [(m.time_ms, m.value) for m in msgs if m.tag == "p"]


def test_a_statement_behind_an_advance_acts_when_its_cycles_end_whenever_it_arrives() -> None:
    # The pipelined driver relies on this: a command that follows an advance request in the
    # byte stream takes effect at that advance's end, whether it arrives with the request,
    # while its cycles run, or after they ran; only the next advance's request moves on.
    together = _head_after_advance(
        b"a1: emulator.advance(320); headPan.val = 40; a2: emulator.advance(320);"
    )
    split = _head_after_advance(
        b"a1: emulator.advance(320);", b"headPan.val = 40;", b"a2: emulator.advance(320);"
    )
    with Emulator(seed=3, lockstep=True) as emulator:  # the command only after a1's reply
        c = Client(emulator.address)
        c.until("power")
        c.send(b"l: loop {p: headPan.val}, a1: emulator.advance(320);")
        c.until("a1")
        c.send(b"headPan.val = 40; a2: emulator.advance(320);")
        msgs = c.until("a2")
        c.close()
    after = [(m.time_ms, m.value) for m in msgs if m.tag == "p"]
    assert together == split
    assert after == together[len(together) - len(after) :]
    moving = [t for (_, before), (t, v) in itertools.pairwise(together) if v != before]
    assert moving and moving[0] == 320 + 32  # still at rest at 320, moving in the next cycle


def test_advance_is_refused_by_a_realtime_server() -> None:
    with Emulator(seed=1) as emulator:
        c = Client(emulator.address)
        c.until("power")
        reply = c.ask("emulator.advance(32)", "adv")
        assert isinstance(reply, ErrorMessage) and reply.text.startswith("Unknown identifier")
        with pytest.raises(RuntimeError):
            emulator.advance(32)
        c.close()


def test_realtime_clock_follows_the_wall_clock_times_speed() -> None:
    with Emulator(seed=1, speed=4.0) as emulator:
        c = Client(emulator.address)
        c.until("power")
        t0 = c.ask("ping", "a").time_ms
        time.sleep(0.25)
        t1 = c.ask("ping", "b").time_ms
        c.close()
    assert 0.6 * 1000 < (t1 - t0) < 1.6 * 1000  # 0.25 s x 4 = 1000 robot ms


# ----------------------------------------------------------------------------- queue and link


def test_a_binary_that_does_not_fit_the_send_queue_is_dropped(emu) -> None:
    c = Client(emu.address, rcvbuf=4096)
    c.until("power")
    c.send(b"camera.format = 0;" + b"img: camera.val;" * 20 + b"p: ping;")
    time.sleep(0.2)  # the server queues while we do not read
    msgs = c.until("p")
    images = [m for m in msgs if isinstance(m, ImageMessage)]
    assert 5 <= len(images) < 20  # about 1 MiB worth kept, the rest dropped whole
    assert all(len(m.data) == 208 * 160 * 3 for m in images)
    assert c.ask("1", "still").value == 1.0
    c.close()


def test_bandwidth_cap_slows_delivery() -> None:
    bps = 2_000_000
    with Emulator(seed=1, lockstep=True, bandwidth=bps) as emulator:
        c = Client(emulator.address)
        c.until("power")
        c.send(b"camera.format = 0; img: camera.val; img: camera.val; p: ping;")
        t0 = time.monotonic()
        c.until("p")
        elapsed = time.monotonic() - t0
        c.close()
    assert elapsed >= 0.9 * (2 * 208 * 160 * 3 * 8) / bps  # ~0.8 s for 200 KB at 2 Mbps


def test_small_writes_are_delayed() -> None:
    with Emulator(seed=1, lockstep=True, small_write_delay=0.15) as emulator:
        c = Client(emulator.address)
        c.until("power")
        t0 = time.monotonic()
        c.ask("ping", "p")
        assert time.monotonic() - t0 >= 0.14
        c.close()


def test_dropped_connections_and_restart(emu) -> None:
    c = Client(emu.address)
    c.until("power")
    assert emu.drop_connections() == 1
    with pytest.raises((ConnectionError, OSError)):
        for _ in range(100):
            c.ask("ping", "p")
    c.close()
    again = Client(emu.address)
    assert any(m.tag == "ident" for m in again.until("power"))
    port = emu.port
    emu.restart()
    assert emu.port == port
    with pytest.raises((ConnectionError, OSError)):
        again.ask("ping", "p")
    fresh = Client(emu.address)
    fresh.until("power")
    assert fresh.ask("ping", "p").time_ms == 0
    again.close()
    fresh.close()


def test_non_loopback_needs_allow_remote() -> None:
    with pytest.raises(ValueError, match="allow_remote"):
        Emulator(host="0.0.0.0")


def test_cli_runs_in_the_foreground_and_stops_on_ctrl_c() -> None:
    code = "import sys; from emulator.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code, "--port", "0", "--lockstep", "--seed", "5"],
        stderr=subprocess.PIPE, text=True,
    )
    try:
        line = ""
        while "listening on" not in line:
            line = proc.stderr.readline()
            assert line, "the CLI ended before listening"
        port = int(re.search(r"listening on [\d.]+:(\d+)", line).group(1))
        c = Client(("127.0.0.1", port))
        assert any(m.tag == "ident" for m in c.until("power"))
        c.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()


def test_cli_as_a_child_reports_its_port_and_ends_when_stdin_closes() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "emulator.cli", "--port", "0", "--lockstep", "--print-port",
         "--exit-on-eof", "--quiet"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        word, port = proc.stdout.readline().split()
        assert word == "port"
        c = Client(("127.0.0.1", int(port)))
        assert any(m.tag == "ident" for m in c.until("power"))
        assert c.ask("emulator.advance(64)", "adv").text == "advanced 64"
        c.close()
        proc.stdin.close()  # what a parent's death does too
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()


# ----------------------------------------------------------------------------- fuzz, sans sockets


class Recorder:
    """A link that keeps every byte the kernel sends."""

    queue_limit = SEND_QUEUE_MAX
    pending = 0

    def __init__(self) -> None:
        self.data = bytearray()

    def send(self, data: bytes) -> bool:
        self.data += data
        return True

    def close(self) -> None:
        pass


_FUZZ_PIECES = [
    b"headPan.val = 30 time:100,", b"x: loop {camera.val; micro.val},", b"stop x;", b"ping;",
    b"every (50) accelX,", b"robot.walk(200),", b"robot.stopwalk();", b"motor off;",
    b"legs.val = 10;", b"speaker.val = BIN 4 raw 1 16000 16 1;\x00\x01\x02\x03", b"1/0;",
    b'echo "a\\nb";', b"t: {a; b} & wait(10),", b"if (1) noop else ping;", b"[1, [2, \"c\"]];",
    b"camera.format = 0;", b"camera.resolution = 2;", b"stopall;", b"loopn (3) y: 1,",
    b"timeout(64) loop z: 2,", b"waituntil(0),", b"f: for (i=0; i<5; i++) i,",
    b"foreach x in [1, 2] x;", b"loop c << camera.val,", b"stop f;",
    b"}", b'"', b"/*", b"BIN 3;", b"\n",
]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    pieces=st.lists(st.sampled_from(_FUZZ_PIECES) | st.binary(max_size=12), max_size=25),
    cuts=st.lists(st.integers(0, 2000), max_size=5),
)
def test_any_input_gives_well_formed_output_and_no_exception(pieces, cuts) -> None:
    kernel = _fuzz_kernel()
    link = Recorder()
    session = kernel.connect(link)
    data = b"".join(pieces)
    bounds = [0, *sorted(c % (len(data) + 1) for c in cuts), len(data)]
    for a, b in itertools.pairwise(bounds):
        kernel.receive(session, data[a:b])
        kernel.cycle()
    kernel.disconnect(session)
    decoder = UrbiDecoder()
    decoder.feed(bytes(link.data))
    assert list(decoder.messages())  # raises ProtocolError on any malformed byte
    assert decoder.buffered == 0  # nothing left half-written


_KERNEL: list[Kernel] = []


def _fuzz_kernel() -> Kernel:
    if not _KERNEL:
        _KERNEL.append(Kernel(World(seed=0), lockstep=True))
    return _KERNEL[0]


# ----------------------------------------------------------------------------- clocks


def test_lockstep_requests_add_up_to_whole_cycles() -> None:
    clock = LockstepClock()
    assert clock.advance(20) == 0
    assert clock.advance(20) == 1
    clock.ran(1)
    assert clock.advance(64) == 2
    with pytest.raises(ValueError):
        clock.advance(-1)


def test_realtime_clock_scales_and_slips_instead_of_bursting() -> None:
    now = [100.0]
    clock = RealTimeClock(speed=2.0, max_lag_cycles=4, now=lambda: now[0])
    now[0] += 0.048  # 96 robot ms at 2x
    assert clock.due() == 3
    clock.ran(3)
    assert clock.delay() == pytest.approx(0.016)
    now[0] += 10.0  # a long stall: run one cycle, not hundreds
    assert clock.due() == 1
    with pytest.raises(ValueError):
        RealTimeClock(speed=0)
