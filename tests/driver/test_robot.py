"""The Robot API end to end, over URBI, against the embedded emulator in lockstep (fast and
exactly reproducible). Everything is observed through the Robot, as a brain would."""

import itertools
import math
import socket
import threading
import time

import numpy as np
import pytest

import aibo_driver
from aibo_driver import (
    EStopActive,
    InvalidCommand,
    LinkLost,
    ProtocolVersionError,
    RobotBusy,
    Unsupported,
)
from protocols import ers7
from protocols.urbi import NumberMessage

CYCLE = ers7.TIMING.cycle


@pytest.fixture
def robot():
    with aibo_driver.connect("emulator://?lockstep=1&seed=3") as r:
        r.motors_on()
        yield r


def run(robot, seconds, each=None):
    """Advance robot time cycle by cycle; call ``each(robot)`` before every cycle."""
    frames = []
    for _ in range(round(seconds / CYCLE)):
        if each is not None:
            each(robot)
        robot.advance(CYCLE)
        frames.append(robot.sensors())
    return frames


def leg_spread(frames, joint="legLF1"):
    values = [f.joints[joint] for f in frames]
    return max(values) - min(values)


def test_connect_gives_banner_id_and_every_stream(robot):
    stats = robot.stats
    assert stats.connected and stats.kernel_id.startswith("U")
    assert any("URBI Kernel version 1.0" in line for line in stats.banner)
    frame = robot.sensors()
    assert set(frame.joints) == set(ers7.URBI_JOINT_ORDER)
    assert frame.battery is not None and 0 < frame.battery <= 1
    image = robot.camera()
    assert (image.format, image.width, image.height) == ("jpeg", 208, 160)
    assert image.bgr().shape == (160, 208, 3)
    chunk = next(robot.audio(timeout=0))
    assert chunk.samples.shape == (512, 2) and chunk.samples.dtype == np.int16
    assert chunk.rate == 16000


def test_advance_moves_robot_time_and_waits_for_its_data(robot):
    t0 = robot.time()
    t1 = robot.advance(0.32)
    assert t1 == pytest.approx(t0 + 0.32)
    assert robot.time() == t1
    assert robot.sensors().robot_time == pytest.approx(t1)
    assert robot.camera().robot_time == pytest.approx(t1)


def test_a_joint_reaches_its_target_in_the_given_time(robot):
    robot.set_joints({"headPan": 0.6}, duration=0.5)
    frames = run(robot, 0.64)
    mid = frames[len(frames) // 3].joints["headPan"]
    assert 0.05 < mid < 0.55  # on its way, not jumped
    assert frames[-1].joints["headPan"] == pytest.approx(0.6, abs=0.02)
    assert robot.read("headPan") == pytest.approx(0.6, abs=0.02)


def test_targets_beyond_the_limits_stop_at_the_limits(robot):
    robot.head(pan=5.0, tilt=-5.0, duration=0.2)
    run(robot, 0.6)
    frame = robot.sensors()
    assert frame.joints["headPan"] == pytest.approx(ers7.joint("headPan").limit[1], abs=0.02)
    assert frame.joints["headTilt"] == pytest.approx(ers7.joint("headTilt").limit[0], abs=0.02)


def test_walk_moves_the_legs_and_expires_without_renewal(robot):
    assert robot.command_expiry == 0.5
    robot.walk(0.1)
    walking = run(robot, 0.4)
    assert leg_spread(walking) > math.radians(5)
    run(robot, 0.3)  # past the 0.5 s expiry; the legs settle back to the stance
    still = run(robot, 0.5)
    assert leg_spread(still) < math.radians(0.5)


def test_a_renewed_walk_keeps_going_past_the_expiry(robot):
    calls = []

    def brain(r):
        if len(calls) % 3 == 0:  # renew every ~0.1 s
            r.walk(0.1)
        calls.append(1)

    frames = run(robot, 1.6, each=brain)
    assert leg_spread(frames[-10:]) > math.radians(5)  # still walking at 1.3..1.6 s


def test_stop_stops_at_once(robot):
    robot.walk(0.0, 1.0)
    run(robot, 0.3)
    robot.stop()
    run(robot, 0.2)
    assert leg_spread(run(robot, 0.3)) < math.radians(0.5)


def test_estop_latches_refuses_motion_and_cuts_power(robot):
    robot.walk(0.1)
    run(robot, 0.2)
    robot.estop()
    assert robot.estop_active
    for command in (
        lambda: robot.walk(0.1),
        lambda: robot.set_joints({"headPan": 0.1}),
        lambda: robot.head(pan=0.2),
        robot.motors_on,
    ):
        with pytest.raises(EStopActive):
            command()
    run(robot, 0.1)
    load = robot.request("headPan.load")
    assert isinstance(load, NumberMessage) and load.value == 0.0
    robot.set_led("ledF1", 1.0)  # not motion: still allowed
    robot.release_estop()
    run(robot, 0.1)
    assert robot.request("legLF1.load").value == 0.0  # release never powers the motors
    robot.motors_on()
    run(robot, 0.1)
    assert robot.request("legLF1.load").value == 1.0


def test_leds_and_speaker(robot):
    robot.set_led("ledF1", 0.75)
    robot.set_led("modeR", 0.7)
    tone = (8000 * np.sin(2 * np.pi * 1000 * np.arange(8000) / 16000)).astype(np.int16)
    assert robot.play_sound(tone) == pytest.approx(0.5)
    robot.advance(CYCLE)
    assert robot.read("ledF1") == pytest.approx(0.75)
    assert robot.read("modeR") == 1.0
    assert robot.request("speaker.remain").value > 300  # ms still to play


def test_sound_at_another_rate_is_resampled(robot):
    duration = robot.play_sound(np.zeros(8000, np.int16), rate=8000)
    assert duration == pytest.approx(1.0)


def test_audio_is_continuous_and_camera_latest_wins(robot):
    list(robot.audio(timeout=0))  # drain
    robot.advance(20 * CYCLE)
    chunks = list(robot.audio(timeout=0))
    assert len(chunks) >= 20
    assert all(c.gap == 0 for c in chunks)
    assert [b.seq - a.seq for a, b in itertools.pairwise(chunks)] == [1] * (len(chunks) - 1)
    assert robot.camera().robot_time == pytest.approx(robot.time())  # the newest, not a backlog


def test_camera_formats_and_resolutions(robot):
    for fmt in ("YCbCr", "jpeg"):
        for res, (w, h) in ers7.CAMERA.resolutions.items():
            robot.configure_camera(fmt, res)
            robot.advance(2 * CYCLE)
            frame = robot.camera()
            assert (frame.format, frame.width, frame.height) == (fmt, w, h)
            assert frame.bgr().shape == (h, w, 3)


def test_ycbcr_and_jpeg_frames_show_the_same_picture(robot):
    robot.advance(2 * CYCLE)
    jpeg = robot.camera().bgr().astype(float)
    robot.configure_camera("YCbCr", 0)
    robot.advance(2 * CYCLE)
    raw = robot.camera()
    assert raw.format == "YCbCr"
    assert np.abs(raw.bgr().astype(float) - jpeg).mean() < 8  # JPEG loss only, same colours
    robot.configure_camera("jpeg", 0)


def test_raw_requests_report_robot_errors(robot):
    with pytest.raises(aibo_driver.CommandRejected, match="noSuchDevice"):
        robot.request("noSuchDevice.val")
    with pytest.raises(InvalidCommand):
        robot.read("noSuchDevice")
    assert robot.connected


def test_a_lower_camera_rate_for_slow_links():
    with aibo_driver.connect("emulator://?lockstep=1&fps=10&resolution=1") as robot:
        before = robot.stats.camera_frames
        robot.advance(1.0)
        assert 9 <= robot.stats.camera_frames - before <= 11
        assert robot.camera().width == 104
        assert robot.stats.sensor_frames > 30  # the other streams keep full rate


def test_the_rate_limit_refuses_a_flood(robot):
    with pytest.raises(RobotBusy):
        for _ in range(200):  # robot time is frozen between advances: no refill
            robot.set_led("ledF2", 0.5)
    robot.advance(0.5)  # time refills the bucket
    robot.set_led("ledF2", 0.0)


def test_bad_commands_are_refused_and_the_robot_is_unaffected(robot):
    with pytest.raises(InvalidCommand):
        robot.walk(math.nan)
    with pytest.raises(InvalidCommand):
        robot.set_joints({"nose": 0.1})
    with pytest.raises(InvalidCommand):
        robot.play_sound(np.zeros(100, np.float32))
    with pytest.raises(InvalidCommand):
        robot.set_led("ledF1", float("inf"))
    with pytest.raises(InvalidCommand):
        robot.advance(0)
    robot.advance(CYCLE)
    assert robot.stats.robot_errors == 0


def test_observe_feeds_perception(robot):
    robot.advance(0.1)
    obs = robot.observe()
    assert type(obs).__name__ == "Observation"
    assert len(obs.to_vector()) == len(type(obs).FIELDS)


def test_clock_offset_matches_the_stream_stamps():
    with aibo_driver.connect("emulator://") as robot:
        frame = robot.wait_sensors(timeout=2.0)
        assert robot.clock.rtt is not None and robot.clock.rtt < 0.05
        age = robot.time() - frame.robot_time
        assert -0.05 < age < 0.2
        with pytest.raises(Unsupported):
            robot.advance(CYCLE)


def test_after_close_commands_raise_link_lost():
    robot = aibo_driver.connect("emulator://?lockstep=1")
    emu = robot.emulator
    robot.close()
    with pytest.raises(LinkLost):
        robot.walk(0.1)
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", emu.port), timeout=1.0).close()


def test_no_server_is_a_retryable_link_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(LinkLost, match="cannot connect"):
        aibo_driver.connect(f"urbi://127.0.0.1:{port}", timeout=1.0)


def test_a_server_that_is_not_urbi_is_a_protocol_version_error():
    server = socket.create_server(("127.0.0.1", 0))

    def http():
        conn, _ = server.accept()
        conn.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\n")
        time.sleep(1.5)
        conn.close()

    threading.Thread(target=http, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(ProtocolVersionError, match="54000"):
        aibo_driver.connect(f"urbi://127.0.0.1:{server.getsockname()[1]}", timeout=0.5)
    assert time.monotonic() - t0 < 3.0
    server.close()


def test_a_silent_server_is_a_protocol_version_error_and_a_closing_one_a_link_error():
    silent = socket.create_server(("127.0.0.1", 0))
    with pytest.raises(ProtocolVersionError, match="no `ident` banner"):
        aibo_driver.connect(f"urbi://127.0.0.1:{silent.getsockname()[1]}", timeout=0.3)
    silent.close()

    closing = socket.create_server(("127.0.0.1", 0))
    threading.Thread(target=lambda: closing.accept()[0].close(), daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(LinkLost, match="closed before sending a banner"):
        aibo_driver.connect(f"urbi://127.0.0.1:{closing.getsockname()[1]}", timeout=3.0)
    assert time.monotonic() - t0 < 1.0  # noticed at once, not after the timeout
    closing.close()


def test_a_second_client_closing_leaves_the_first_ones_streams_alone(robot):
    # URBI tags are global to the kernel; each connection must use its own.
    port = robot.emulator.port
    with aibo_driver.connect(f"urbi://127.0.0.1:{port}?lockstep=1") as other:
        assert other.stats.kernel_id != robot.stats.kernel_id
        other.set_joints({"tailPan": 0.2})
    before = robot.sensors().seq
    robot.advance(0.1)
    assert robot.sensors().seq > before
    assert robot.camera().robot_time == pytest.approx(robot.time())
    assert len(list(robot.audio(timeout=0))) > 0
