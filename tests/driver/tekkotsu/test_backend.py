"""The Tekkotsu backend against the emulator's Tekkotsu servers on loopback (free ports): the
Robot API over real sockets, in lockstep where the test needs exact robot time."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

import aibo_driver
from aibo_driver.errors import EStopActive, LinkLost, Unsupported
from aibo_driver.robot import Robot
from aibo_driver.tekkotsu.backend import TekkotsuConnection
from emulator.tekkotsu import TekkotsuEmulator
from protocols import ers7
from protocols.tekkotsu import ports as tek_ports

pytestmark = pytest.mark.timeout(60)
LOCKSTEP = "emulator://?firmware=tekkotsu&lockstep=1&seed=5"
CYCLE = ers7.TIMING.cycle


@pytest.fixture
def robot():
    with aibo_driver.connect(LOCKSTEP) as r:
        yield r


def _pose(robot) -> tuple[float, float, float]:
    return robot.emulator.with_world(lambda world: world.robot_pose)


def _moved(a, b) -> float:
    return math.hypot(b[0] - a[0], b[1] - a[1])


def test_connect_gives_a_robot_whose_sensors_are_in_si(robot):
    assert isinstance(robot, Robot) and isinstance(robot._conn, TekkotsuConnection)
    assert robot.stats.kernel_id == "Tekkotsu" and "'TekkotsuMon'" in robot.stats.banner[0]
    robot.advance(3 * CYCLE)
    frame = robot.sensors()
    assert frame.robot_time == pytest.approx(robot.time()) == pytest.approx(4 * CYCLE)
    world = robot.emulator.with_world(
        lambda w: ({n: w.joint(n) for n in frame.joints}, w.sensors(), w.battery)
    )
    joints, readings, battery = world
    for name, value in frame.joints.items():
        assert value == pytest.approx(joints[name], abs=1e-6), name
    for name, value in frame.distances.items():  # m, as the World measures
        assert value == pytest.approx(readings[name], rel=1e-5), name
    assert frame.accel == pytest.approx([readings[n] for n in ("accelX", "accelY", "accelZ")])
    assert frame.touch["backSensorR"] == pytest.approx(readings["backSensorR"], rel=1e-5)
    assert frame.battery == pytest.approx(battery, abs=1e-6)
    chunks = list(robot.audio(timeout=0))
    assert len(chunks) == 4 and all(c.gap == 0 and c.samples.shape == (512, 2) for c in chunks)
    assert [c.seq for c in chunks] == [1, 2, 3, 4]


def test_camera_frames_decode_in_both_formats(robot):
    robot.advance(2 * CYCLE)
    frame = robot.camera()
    assert frame is not None and (frame.format, frame.width, frame.height) == ("jpeg", 208, 160)
    assert frame.bgr().shape == (160, 208, 3) and frame.bgr().std() > 1.0
    robot.configure_camera("YCbCr", 1)
    robot.advance(4 * CYCLE)
    frame = robot.camera()
    assert (frame.format, frame.width, frame.height) == ("YCbCr", 104, 80)
    assert frame.bgr().shape == (80, 104, 3)


def test_each_lockstep_advance_brings_its_cycles_camera_frame(robot):
    """A lockstep advance ends with the camera frame of its last cycle (the camera's ~30 fps
    skips one cycle in 25), never an older one: the robot's camera socket must not hold a
    frame back (Nagle's algorithm waiting for the driver's delayed ACK stalled it for ~40 ms
    of wall time, a dozen lockstep cycles, at random)."""
    robot.head(pan=0.0, tilt=-0.3, duration=None)  # a busy picture: big JPEGs
    ages = []
    for i in range(400):
        robot.walk(0.0, 1.0 if i % 100 < 50 else -1.0)  # turning: each frame differs
        robot.advance(CYCLE)
        obs = robot.observe()
        ages.append(obs.camera_age)
    stale = [round(a, 3) for a in ages if not a <= CYCLE + 1e-6]
    assert not stale, f"{len(stale)} of {len(ages)} advances without a fresh frame: {stale[:20]}"


def test_walk_moves_the_robot_then_it_stops(robot):
    robot.motors_on()
    start = _pose(robot)
    forward, turn = robot.walk(0.1, 0.0)
    assert forward == pytest.approx(0.1) and turn == 0.0
    for _ in range(round(1.0 / CYCLE)):
        robot.walk(0.1, 0.0)  # a brain renews it every cycle
        robot.advance(CYCLE)
    walked = _moved(start, _pose(robot))
    assert walked == pytest.approx(0.1, rel=0.15)
    robot.stop()
    robot.advance(CYCLE)
    stopped = _pose(robot)
    robot.advance(1.0)
    assert _moved(stopped, _pose(robot)) < 1e-6


def test_the_walk_expires_after_the_command_expiry(robot):
    robot.motors_on()
    start = _pose(robot)
    robot.walk(0.1, 0.0)
    robot.advance(2.0)  # one call: the connection stops the walk at its bound mid-advance
    assert _moved(start, _pose(robot)) == pytest.approx(0.1 * robot.command_expiry, rel=0.15)


def test_the_heartbeat_keeps_a_long_walk_past_the_robots_watchdog(robot):
    robot.motors_on()
    robot.command_expiry = 8.0  # one command, then nothing for longer than the 3 s watchdog
    start = _pose(robot)
    robot.walk(0.1, 0.0)
    robot.advance(6.0)
    assert _moved(start, _pose(robot)) == pytest.approx(0.6, rel=0.1)
    robot.advance(3.0)  # the bound (8 s) has passed: stopped
    end = _pose(robot)
    robot.advance(1.0)
    assert _moved(end, _pose(robot)) < 1e-6
    assert _moved(start, end) == pytest.approx(0.8, rel=0.1)


def test_the_real_time_heartbeat_runs_in_robot_time():
    with aibo_driver.connect("emulator://?firmware=tekkotsu&speed=4&seed=2") as robot:
        robot.motors_on()
        robot.command_expiry = 6.0  # robot s: 1.5 s of wall time at 4x
        robot.walk(0.1, 0.0)
        time.sleep(4.0 / 4)  # 4 robot s: the watchdog alone would have stopped it at 3
        a = _pose(robot)
        time.sleep(0.25)
        assert _moved(a, _pose(robot)) > 0.05  # a robot second: still walking
        time.sleep(1.0)  # past the bound
        b = _pose(robot)
        time.sleep(0.3)
        assert _moved(b, _pose(robot)) < 1e-6


def test_head_targets_move_the_head_and_other_joints_are_refused(robot):
    robot.motors_on()
    robot.head(pan=0.5, tilt=0.3)
    robot.advance(1.0)
    joints = robot.sensors().joints
    assert joints["headPan"] == pytest.approx(0.5, abs=0.01)
    assert joints["headTilt"] == pytest.approx(0.3, abs=0.01)
    with pytest.raises(Unsupported, match="only the head"):
        robot.set_joints({"legLF1": 0.2})
    with pytest.raises(Unsupported, match="LED"):
        robot.set_led("ledF1", 1.0)
    with pytest.raises(Unsupported, match="URBI"):
        robot.request("1+1;")


def test_the_speaker_plays_on_the_robot(robot):
    tone = (np.sin(np.arange(8000) / 5.0) * 8000).astype(np.int16)
    assert robot.play_sound(tone) == pytest.approx(0.5)
    robot.advance(CYCLE)
    assert robot.emulator.with_world(lambda w: w.speaker_remaining) > 0.2


def test_estop_engages_the_robots_estop_until_motors_on(robot):
    robot.motors_on()
    robot.advance(CYCLE)
    assert not robot.emulator.with_robot(lambda r: r.estopped)
    robot.walk(0.1, 0.0)
    robot.estop()
    robot.advance(CYCLE)
    assert robot.emulator.with_robot(lambda r: r.estopped) and robot.estop_active
    start = _pose(robot)
    robot.advance(0.5)
    assert _moved(start, _pose(robot)) < 1e-6
    with pytest.raises(EStopActive):
        robot.walk(0.1, 0.0)
    robot.release_estop()
    robot.advance(CYCLE)
    assert robot.emulator.with_robot(lambda r: r.estopped)  # motors stay off...
    robot.motors_on()
    robot.advance(CYCLE)
    assert not robot.emulator.with_robot(lambda r: r.estopped)  # ...until motors_on


def test_the_robot_reconnects_after_the_emulator_restarts():
    with aibo_driver.connect("emulator://?firmware=tekkotsu&seed=4") as robot:
        robot.sensors()
        robot.emulator.stop()
        deadline = time.monotonic() + 3.0
        while robot.connected and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not robot.connected
        with pytest.raises(LinkLost):
            robot.motors_on()
        robot.emulator.start()
        deadline = time.monotonic() + 10.0
        while robot.reconnects == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert robot.reconnects == 1 and robot.connected
        assert robot.wait_sensors(2.0) is not None and robot.wait_camera(2.0) is not None
        robot.motors_on()  # commands work again (the restarted robot's e-stop was engaged)
        deadline = time.monotonic() + 2.0
        while robot.emulator.with_robot(lambda r: r.estopped) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not robot.emulator.with_robot(lambda r: r.estopped)


def _free_offset() -> int:
    """A port offset at which every Tekkotsu server's port is free now."""
    names = ("controller_gui", "world_state", "rawcam", "walk", "head", "estop", "microphone",
             "speaker")  # fmt: skip
    for offset in range(20000, 40000, 997):
        try:
            for name in names:
                for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                    with socket.socket(socket.AF_INET, kind) as s:
                        s.bind(("127.0.0.1", tek_ports.port(name).number + offset))
        except OSError:
            continue
        return offset
    pytest.skip("no free port offset for the Tekkotsu servers")


def test_a_tekkotsu_url_reaches_a_stand_alone_emulator_at_its_port_offset():
    offset = _free_offset()
    with TekkotsuEmulator(seed=1, port_offset=offset):
        gui = tek_ports.CONTROLLER_GUI + offset
        with aibo_driver.connect(f"tekkotsu://127.0.0.1:{gui}?camera=off") as robot:
            frame = robot.wait_sensors(2.0)
            assert frame is not None and frame.robot_time > 0
            assert robot.camera() is None and robot.ping() < 1.0
            with pytest.raises(Unsupported, match="camera=off"):
                robot.configure_camera("jpeg", 0)
        with pytest.raises(LinkLost, match="cannot connect"):
            aibo_driver.connect(f"tekkotsu://127.0.0.1:{gui + 1}", timeout=1.0)


def test_a_tekkotsu_robot_records_and_replays(tmp_path):
    from aibo_driver.recording.writer import Recorder

    path = tmp_path / "tekkotsu.mcap"
    with aibo_driver.connect(LOCKSTEP) as robot:
        recorder = Recorder(robot, path, url=LOCKSTEP)
        for _ in range(20):
            robot.advance(CYCLE)
            recorder.capture()
        recorder.close()
        last = robot.sensors()
    with aibo_driver.connect(f"replay://{path}?speed=max") as replay:
        assert replay.lockstep
        seqs = []
        for _ in range(20):
            replay.advance(CYCLE)
            seqs.append(replay.sensors().seq)
        assert seqs[-1] == last.seq and replay.sensors().joints == last.joints
        assert replay.camera() is not None
