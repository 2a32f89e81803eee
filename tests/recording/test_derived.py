"""What recordings and the live view add to the streams: the touch edge detector (one rule,
the one perception applies), the emulator's ground truth as /tf records, the LED hook."""

import math

import pytest

from aibo_driver import connect
from aibo_driver.errors import InvalidCommand
from aibo_driver.perception.perceiver import Perception
from aibo_driver.perception.touch import TOUCH_SENSORS, TouchEdges, pad_pressed
from aibo_driver.recording.derived import Derived, ground_truth_reader
from aibo_driver.recording.messages import decode_foxglove, ground_truth_record
from aibo_driver.types import SensorFrame
from emulator.world.simulation import GroundTruth


def _frame(t, touch=None, chin=None, seq=0):
    buttons = {} if chin is None else {"chinSensor": chin}
    return SensorFrame(t, seq, {}, dict(touch or {}), buttons, {}, (0.0, 0.0, -9.81), 1.0)


def _events(edges):
    return [(e.sensor, "press" if e.pressed else "release") for e in edges]


def test_pads_press_at_on_and_release_below_off_with_the_chin_a_switch():
    edges = TouchEdges()
    # backSensorM: on at >= 14, off below 10 (Sony's hysteresis)
    assert edges.update(_frame(0.0, {"backSensorM": 13.0})) == []
    press = edges.update(_frame(0.032, {"backSensorM": 14.0}, chin=True))
    assert _events(press) == [("chinSensor", "press"), ("backSensorM", "press")]
    assert press[1].value == 14.0 and press[1].held is None
    assert edges.update(_frame(0.064, {"backSensorM": 10.0}, chin=True)) == []  # still on
    release = edges.update(_frame(0.096, {"backSensorM": 9.9}, chin=False))
    assert _events(release) == [("chinSensor", "release"), ("backSensorM", "release")]
    assert release[1].held == pytest.approx(0.064) and release[1].robot_time == 0.096
    assert not any(edges.pressed.values())


def test_a_sensor_pressed_in_the_first_frame_is_a_press_then():
    edges = TouchEdges()
    first = edges.update(_frame(5.0, {"headSensor": 30.0}))
    assert _events(first) == [("headSensor", "press")] and first[0].robot_time == 5.0


def test_missing_or_non_finite_readings_keep_the_state_and_old_frames_change_nothing():
    edges = TouchEdges()
    edges.update(_frame(1.0, {"headSensor": 30.0}))
    assert edges.update(_frame(1.1, {"headSensor": math.nan})) == []
    assert edges.update(_frame(1.2)) == []  # no reading at all
    assert edges.pressed["headSensor"]
    assert edges.update(_frame(0.5, {"headSensor": 0.0})) == []  # older than one seen
    assert edges.stale == 1 and edges.pressed["headSensor"]
    assert _events(edges.update(_frame(1.3, {"headSensor": 0.0}))) == [("headSensor", "release")]


@pytest.mark.parametrize(
    "frame",
    [
        "not a frame",
        {"robot_time": 1.0},
        _frame(math.nan),
        _frame(-1.0),
        _frame(math.inf),
        _frame(True),
        _frame(1.0, {"headSensor": "20"}),
        _frame(1.0, {"backSensorF": True}),
        _frame(1.0, chin=1.5),
        _frame(1.0, chin="yes"),
    ],
)
def test_bad_input_is_a_typed_error_and_changes_nothing(frame):
    edges = TouchEdges()
    edges.update(_frame(0.5, {"headSensor": 30.0}))
    before = edges.pressed
    with pytest.raises(InvalidCommand):
        edges.update(frame)
    assert edges.pressed == before
    assert _events(edges.update(_frame(0.6, {"headSensor": 0.0}))) == [("headSensor", "release")]


def test_the_detector_and_perception_apply_one_rule():
    values = [0.0, 8.0, 9.0, 9.5, 8.9, 12.0, 13.9, 14.0, 11.0, 10.0, 9.9, 20.0, 0.0]
    perception, edges, was = Perception(), TouchEdges(), False
    for i, v in enumerate(values):
        frame = _frame(i * 0.032, {"headSensor": v, "backSensorR": v}, seq=i)
        edges.update(frame)
        perception.update_sensors(frame)
        touch = perception.observation().touch
        was = pad_pressed("backSensorR", v, was)
        assert touch["headSensor"] == edges.pressed["headSensor"], (i, v)
        assert touch["backSensorR"] == edges.pressed["backSensorR"] == was, (i, v)
    assert set(TOUCH_SENSORS) == {
        "headSensor", "chinSensor", "backSensorF", "backSensorM", "backSensorR"}


def test_ground_truth_records_refuse_bad_input():
    good = GroundTruth(32, {"ball": ((0.1, 0.2, 0.04), (0.0, 0.0, 0.0, 1.0))})
    tf = decode_foxglove("foxglove.FrameTransforms", ground_truth_record(good).data)
    assert [t.child_frame_id for t in tf.transforms] == ["ball"]
    assert tf.transforms[0].timestamp.nanos == 32_000_000
    for bad in (
        GroundTruth(-1, good.frames),
        GroundTruth(1.5, good.frames),
        GroundTruth(0, {}),
        GroundTruth(0, {"ball": ((0.0, 0.0), (0.0, 0.0, 0.0, 1.0))}),
        GroundTruth(0, {"ball": ((0.0, 0.0, math.nan), (0.0, 0.0, 0.0, 1.0))}),
        GroundTruth(0, {"ball": ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 2.0))}),
        object(),
    ):
        with pytest.raises(InvalidCommand):
            ground_truth_record(bad)


def test_pose_interval_is_checked_and_the_led_hook_goes_with_close():
    with connect("emulator://?lockstep=1&seed=1") as robot:
        for bad in (0, -0.1, math.nan, math.inf, "0.1"):
            with pytest.raises(InvalidCommand):
                Derived(robot, pose_interval=bad)
        got = []
        derived = Derived(robot, emit=got.append)
        robot.set_led("ledF2", 0.25)
        derived.close()
        derived.close()
        robot.set_led("ledF2", 0.5)
        assert [r.topic for r in got] == ["/leds"] and robot.on_led == []

        def broken(name, value):
            raise RuntimeError("a broken hook")

        robot.on_led.append(broken)
        robot.set_led("ledF2", 0.75)  # a failing hook is logged; the command went out
        robot.advance(0.064)
        assert robot.emulator.with_world(lambda w: w.led("ledF2")) == pytest.approx(0.75)
        truth = ground_truth_reader(robot)()
        assert truth.time_ms == round(robot.time() * 1000)


def test_a_stuck_emulator_costs_a_pose_sample_not_the_recorders_30_s():
    import threading
    import time

    with connect("emulator://?lockstep=1&seed=1") as robot:
        robot.advance(0.128)
        frame = robot.camera()
        assert frame is not None
        derived = Derived(robot)
        started = threading.Event()

        def stick(world):
            started.set()
            time.sleep(4.0)  # the emulator's thread is busy: no ground truth for 4 s

        blocker = threading.Thread(target=robot.emulator.with_world, args=(stick,))
        blocker.start()
        started.wait(5)
        t0 = time.monotonic()
        records = derived.camera(frame)
        waited = time.monotonic() - t0
        blocker.join(10)
    assert records == [] and derived.pose_errors == 1
    assert waited < 3.5, f"waited {waited:.1f} s for the world"
