"""The same Robot API checks over every backend: ``emulator://`` (lockstep), ``link://`` (an
``aibo serve`` server on loopback, in this process) and ``replay://`` (a few seconds recorded
first). Everything is lockstep and stops by itself."""

from __future__ import annotations

import math

import numpy as np
import pytest

import aibo_driver
from aibo_driver import RobotAPI
from aibo_driver.base import StreamingRobot
from aibo_driver.clock import RobotClock
from aibo_driver.errors import BadArgument, EStopActive, InvalidCommand, Unsupported
from aibo_driver.link.server import LinkServer
from aibo_driver.perception.perceiver import Observation
from aibo_driver.recording.replay import ReplayRobot
from aibo_driver.recording.writer import Recorder
from aibo_driver.safety import RateLimiter, WalkDeadman
from aibo_driver.types import AudioChunk, CameraFrame, LinkStats, SensorFrame
from protocols import ers7

EMULATOR = "emulator://?lockstep=1&seed=7"
CYCLE = ers7.TIMING.cycle
BACKENDS = ["emulator", "link", "replay"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Three seconds of the lockstep emulator, recorded."""
    path = tmp_path_factory.mktemp("every_backend") / "three_seconds.mcap"
    with aibo_driver.connect(EMULATOR) as robot:
        rec = Recorder(robot, path, url=EMULATOR)
        for _ in range(round(3.0 / CYCLE)):
            robot.advance(CYCLE)
            rec.capture()
        rec.close()
    return path


@pytest.fixture(scope="module")
def link_server():
    with aibo_driver.connect(EMULATOR) as served, LinkServer(served, "tcp://127.0.0.1:0") as s:
        yield s


@pytest.fixture(params=BACKENDS)
def opener(request):
    """A function that connects a fresh robot of one backend."""
    if request.param == "emulator":
        return lambda: aibo_driver.connect(EMULATOR)
    if request.param == "link":
        server = request.getfixturevalue("link_server")
        return lambda: aibo_driver.connect(server.url)
    path = request.getfixturevalue("recording")
    return lambda: aibo_driver.connect(f"replay://{path}?speed=max")


@pytest.fixture
def robot(opener):
    with opener() as robot:
        if not isinstance(robot, ReplayRobot):
            robot.release_estop()
            robot.motors_on()
        robot.advance(CYCLE)
        yield robot


def _writable(robot) -> bool:
    return not isinstance(robot, ReplayRobot)


def test_every_backend_is_a_robot_api_on_the_shared_base(robot):
    assert isinstance(robot, RobotAPI)
    assert isinstance(robot, StreamingRobot)
    assert robot.lockstep and robot.connected
    assert isinstance(robot.clock, RobotClock)
    stats = robot.stats
    assert isinstance(stats, LinkStats) and stats.connected
    assert stats.sensor_frames > 0 and stats.camera_frames > 0 and stats.reconnects == 0
    assert robot.reconnects == 0
    assert 0.05 <= robot.command_expiry <= 10.0
    assert robot.ping() >= 0.0


def test_streams_have_the_same_shapes_everywhere(robot):
    for _ in range(3):
        robot.advance(CYCLE)
    frame = robot.sensors()
    assert isinstance(frame, SensorFrame)
    assert list(frame.joints) == list(ers7.URBI_JOINT_ORDER)
    assert all(math.isfinite(v) for v in frame.joints.values())
    assert len(frame.accel) == 3
    image = robot.camera()
    assert isinstance(image, CameraFrame)
    assert robot.wait_camera(timeout=0.0) is None  # nothing newer without an advance
    assert image.bgr().shape == (image.height, image.width, 3)
    chunks = list(robot.audio(timeout=0))
    assert chunks and all(isinstance(c, AudioChunk) for c in chunks)
    assert chunks[-1].samples.shape == (512, 2) and chunks[-1].samples.dtype == np.int16
    obs = robot.observe()
    assert isinstance(obs, Observation)
    assert obs.to_vector(np.float64).shape == (len(Observation.FIELDS),)


def test_time_is_monotone_and_steps_by_whole_milliseconds(robot):
    times = [robot.time()]
    for _ in range(5):
        times.append(robot.advance(CYCLE))
        assert robot.time() == times[-1]
    steps = np.diff(times)
    assert np.all(steps > 0) and np.allclose(steps, CYCLE, atol=1e-6)
    assert robot.sensors().robot_time <= robot.time() + 1e-9
    for bad in (0.0, 0.0004, -1.0, math.nan, math.inf, "0.032", None):
        with pytest.raises(InvalidCommand, match=r"dt >= 0\.001"):
            robot.advance(bad)


@pytest.mark.parametrize("opener", ["emulator", "link"], indirect=True)
def test_commands_clamp_and_respect_the_e_stop(robot):
    pan_low, pan_high = ers7.joint("headPan").limit
    for target, limit in ((10.0, pan_high), (-10.0, pan_low)):
        robot.head(pan=target, duration=None)  # far beyond the limit: clamped, not refused
        for _ in range(round(1.0 / CYCLE)):
            robot.advance(CYCLE)
        pan = robot.sensors().joints["headPan"]
        assert abs(pan - limit) < math.radians(5), (target, pan, limit)
    forward, _ = robot.walk(0.1, 0.0)
    assert forward > 0
    robot.stop()
    robot.estop()
    assert robot.estop_active
    for motion in (
        lambda: robot.walk(0.1),
        lambda: robot.set_joints({"headPan": 0.0}),
        lambda: robot.head(tilt=0.1),
        robot.motors_on,
    ):
        with pytest.raises(EStopActive):
            motion()
    robot.stop()  # always allowed
    robot.motors_off()
    robot.set_led("ledF1", 1.0)
    robot.release_estop()
    assert not robot.estop_active
    robot.motors_on()
    assert robot.walk(0.1, 0.5)[1] != 0.0
    robot.stop()


@pytest.mark.parametrize(
    "call",
    [
        lambda r: r.set_joints({"tail": 0.0}),
        lambda r: r.set_joints({}),
        lambda r: r.set_joints({"headPan": math.nan}),
        lambda r: r.set_joints({"headPan": 0.0}, duration=-1.0),
        lambda r: r.set_joints({"headPan": 0.0}, duration="soon"),
        lambda r: r.walk(math.nan),
        lambda r: r.walk(0.1, "left"),
        lambda r: r.set_led("ledNowhere", 1.0),
        lambda r: r.set_led("ledF1", math.inf),
        lambda r: r.play_sound(np.zeros(160, np.float32)),
        lambda r: r.play_sound(np.zeros(160, np.int16), rate=0),
    ],
)
def test_bad_commands_raise_invalid_command_or_read_only(robot, call):
    expected = InvalidCommand if _writable(robot) else Unsupported
    with pytest.raises(expected):
        call(robot)
    assert issubclass(InvalidCommand, BadArgument) and issubclass(InvalidCommand, ValueError)


def test_a_replay_refuses_commands_before_it_looks_at_them(recording):
    with aibo_driver.connect(f"replay://{recording}?speed=max") as robot:
        with pytest.raises(Unsupported, match=r"^set_joints\(\) cannot run on replay://"):
            robot.set_joints({"tail": 0.0})
        with pytest.raises(Unsupported, match=r"^head\(\) cannot run on .*read-only"):
            robot.head(pan=0.1)
        robot.stop()
        robot.estop()
        assert robot.estop_active


def test_close_is_idempotent_and_the_context_manager_closes(opener):
    robot = opener()
    assert robot.connected
    robot.close()
    robot.close()
    assert not robot.connected
    with opener() as robot:
        assert robot.__enter__() is robot
        assert robot.connected
    assert not robot.connected


def test_real_time_backends_refuse_advance():
    with aibo_driver.connect("emulator://?seed=7") as robot:
        assert not robot.lockstep
        with pytest.raises(Unsupported, match="lockstep"):
            robot.advance(CYCLE)
        t0 = robot.time()
        assert robot.wait_sensors(timeout=2.0) is not None
        assert robot.time() >= t0


def test_bad_clock_and_safety_arguments_are_bad_arguments():
    with pytest.raises(BadArgument, match="clock rate"):
        RobotClock(rate=0.0)
    with pytest.raises(BadArgument, match="before it was sent"):
        RobotClock().add_sample(2.0, 10.0, 1.0)
    with pytest.raises(BadArgument, match="burst"):
        RateLimiter(rate=10.0, burst=0)
    with pytest.raises(BadArgument, match="rate > 0"):
        RateLimiter(rate=math.nan, burst=5)
    with pytest.raises(BadArgument, match="expiry"):
        WalkDeadman(expiry=0.0)
