"""World: time, joints, walking, walls, sensors, the experimenter's script, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from emulator.world.config import RoomConfig
from emulator.world.simulation import SIT, World
from protocols import ers7

FRAME = 0.008


def run(w: World, seconds: float) -> None:
    w.step(round(seconds * 1000))


def capture(w: World, x: float, y: float, heading: float) -> None:
    """Put the robot down with the ball just in front of its chest and creep onto it."""
    w.place_robot(x, y, heading)
    ahead = w.config.capture_offset + 0.004
    w.place_ball(x + ahead * math.cos(heading), y + ahead * math.sin(heading))
    w.walk(0.3, period=4.0)
    run(w, 0.3)
    assert w.ball_captured, w.events


def test_time_advances_in_frames_and_rejects_bad_steps() -> None:
    w = World(seed=0)
    for _ in range(4):
        w.step(8)
    assert w.time_ms == 32
    w.step(20)  # two full frames and a short one
    assert w.time_ms == 52
    for bad in (0, -8, 8.0, True):
        with pytest.raises(ValueError):
            w.step(bad)  # type: ignore[arg-type]
    assert w.time_ms == 52


@pytest.mark.parametrize("name", ["headPan", "neck", "headTilt", "legLF1", "tailPan"])
def test_joint_never_exceeds_max_speed_and_reaches_target(name: str) -> None:
    w = World(seed=0)
    joint = ers7.joint(name)
    lo, hi = joint.limit
    start = w.joint(name)
    target = hi if hi - start > start - lo else lo
    w.set_joint(name, target)
    angles = [start]
    for _ in range(300):
        w.step(8)
        angles.append(w.joint(name))
    steps = np.abs(np.diff(angles))
    assert steps.max() <= joint.max_speed * FRAME + 1e-12
    assert steps.max() > 0.9 * joint.max_speed * FRAME  # it does use the full speed
    assert w.joint(name) == pytest.approx(target, abs=1e-9)


def test_joint_duration_slower_speed_and_clamping() -> None:
    w = World(seed=0)
    w.set_joint("headPan", 0.5, duration=1.0)
    run(w, 0.5)
    assert w.joint("headPan") == pytest.approx(0.25, abs=0.01)
    run(w, 0.5)
    assert w.joint("headPan") == pytest.approx(0.5, abs=1e-6)

    w.set_joint("headPan", -0.5, speed=0.5)
    run(w, 1.0)
    assert w.joint("headPan") == pytest.approx(0.0, abs=0.01)

    # A duration too short for the distance is capped at the maximum speed.
    w.set_joint("neck", -1.0, duration=0.01)
    w.step(8)
    assert abs(w.joint("neck")) <= ers7.joint("neck").max_speed * FRAME + 1e-12

    w.set_joint("headPan", 10.0)
    run(w, 1.0)
    assert w.joint("headPan") == pytest.approx(ers7.joint("headPan").limit[1])

    for kwargs in ({"duration": -1.0}, {"speed": 0.0}, {"duration": 1.0, "speed": 1.0}):
        with pytest.raises(ValueError):
            w.set_joint("headPan", 0.0, **kwargs)
    with pytest.raises(KeyError):
        w.set_joint("ledF1", 0.0)


def test_unloaded_joint_stays_put_and_ears_switch() -> None:
    w = World(seed=0)
    w.set_load("headPan", False)
    w.set_joint("headPan", 1.0)
    run(w, 0.5)
    assert w.joint("headPan") == 0.0 and not w.load("headPan")
    w.set_load("headPan", True)
    run(w, 0.5)
    assert w.joint("headPan") == pytest.approx(1.0)
    w.set_joint("earL", 1.0)
    assert w.joint("earL") == 1.0 and w.joint("earR") == 0.0


def test_the_room_walks_by_the_ers7_walk_model() -> None:
    cfg, walk = RoomConfig(), ers7.WALK
    assert (cfg.walk_max_forward, cfg.walk_max_backward, cfg.turn_max, cfg.walk_min_period) == (
        walk.max_forward,
        walk.max_backward,
        walk.max_turn,
        walk.min_period,
    )


def test_walking_and_turning_speeds_follow_the_period_model() -> None:
    cfg = RoomConfig()
    for period, expected in (
        (1.0, cfg.walk_max_forward * cfg.walk_min_period),
        (0.5, cfg.walk_max_forward),
    ):
        w = World(seed=0)
        w.place_robot(0.3, 0.61, 0.0)
        w.walk(2.0, period=period)
        run(w, 3.0)  # the walk ends by itself after 2 s
        assert w.robot_pose[0] - 0.3 == pytest.approx(2.0 * expected, rel=0.02)
        assert w.robot_pose[1] == pytest.approx(0.61, abs=1e-9)

    w = World(seed=0)
    w.place_robot(0.7, 0.61, 0.0)
    w.walk(-1.0)
    run(w, 1.0)
    assert w.robot_pose[0] == pytest.approx(
        0.7 - cfg.walk_max_backward * cfg.walk_min_period, rel=0.02
    )

    w = World(seed=0)
    w.place_robot(0.61, 0.61, 0.0)
    w.turn(1.0)
    run(w, 1.0)
    assert w.robot_pose[2] == pytest.approx(cfg.turn_max * cfg.walk_min_period, rel=0.02)
    w.turn(-0.5, period=0.67)
    run(w, 0.5)
    assert w.robot_pose[2] == pytest.approx(cfg.turn_max * (cfg.walk_min_period - 0.5), rel=0.03)


def test_walls_stop_the_robot() -> None:
    w = World(seed=0)
    cfg = w.config
    w.place_robot(0.6, 0.3, 0.0)
    w.walk(20.0, period=0.67)
    run(w, 10.0)
    x, y, _ = w.robot_pose
    assert x == pytest.approx(cfg.size - cfg.nose_reach - 0.02, abs=1e-6)  # the nose touches
    w.turn(5.0)
    run(w, 5.0)  # turning against walls pushes it off; it never leaves the room
    x, y, h = w.robot_pose
    for bx, by in ((cfg.body_front, cfg.body_half_width), (cfg.body_rear, -cfg.body_half_width)):
        px = x + bx * math.cos(h) - by * math.sin(h)
        py = y + bx * math.sin(h) + by * math.cos(h)
        assert 0.0 <= px <= cfg.size and 0.0 <= py <= cfg.size


def test_no_walking_while_sitting_or_with_motors_off() -> None:
    w = World(seed=0)
    w.place_robot(0.4, 0.6, 0.0)
    w.sit()
    run(w, 1.5)
    w.stand()  # walking would stand up by itself; stand first to test motors off
    run(w, 1.5)
    for name in ("legLF1", "legRH2"):
        w.set_load(name, False)
    w.walk(2.0)
    run(w, 2.0)
    assert w.robot_pose[0] == pytest.approx(0.4)


def test_sensors_at_rest_and_sitting() -> None:
    w = World(seed=0)
    w.place_robot(0.4, 0.61, 0.0)  # facing the east wall
    run(w, 0.1)
    s = w.sensors()
    assert s["accelZ"] == pytest.approx(-9.81, abs=0.3)
    assert abs(s["accelX"]) < 0.3 and abs(s["accelY"]) < 0.3
    assert all(s[f"paw{leg}"] == 1.0 for leg in ("LF", "RF", "LH", "RH"))
    nose = 0.4 + 0.0675 + 0.0811  # neck base + camera offset ahead of the trunk centre
    assert s["distance"] == pytest.approx(w.config.size - nose, abs=0.03)
    assert s["distanceNear"] == ers7.device("distanceNear").range[1]  # out of range reads max
    for name in ("headSensor", "backSensorF", "backSensorM", "backSensorR"):
        assert s[name] < ers7.device(name).on_threshold
    assert w.sensor("distanceFar") == s["distance"]  # compat.u alias

    w.sit()
    run(w, 1.5)
    assert w.joint("legLH3") == pytest.approx(SIT["legLH3"])
    s = w.sensors()
    assert s["accelX"] < -3.0  # nose up: gravity pulls backwards
    assert s["pawLF"] == 1.0 and s["pawLH"] == 0.0

    w.press("headSensor", 0.5)
    assert w.sensor("headSensor") > ers7.device("headSensor").on_threshold
    run(w, 0.6)
    assert w.sensor("headSensor") < ers7.device("headSensor").on_threshold
    with pytest.raises(KeyError):
        w.sensor("headPan")
    with pytest.raises(KeyError):
        w.sensor("noSuchSensor")


def test_a_still_robot_sees_a_rolling_ball_come_and_go() -> None:
    """The pose frames and IR rays are kept while the robot stands still, but not past a ball
    that moves: the chest IR (forward and down) reads the floor, the ball, the floor again."""
    w = World(seed=0)
    w.place_robot(0.4, 0.61, 0.0)
    w.place_ball(0.70, 0.31, 0.0, 0.5)  # rolling north, across the chest IR's ray
    pose = w.camera_pose
    readings = []
    for _ in range(60):
        w.step(32)
        readings.append(w.sensor("distanceChest"))
    assert w.camera_pose[0] is pose[0]  # the robot never moved: its frames were kept
    floor, ball = min(readings[:5]), min(readings)
    assert floor > 0.24 and ball < 0.2  # the ball, under 20 cm ahead, hides the floor...
    assert min(readings[-10:]) > 0.24  # ...until it has rolled past


def test_walking_lifts_paws_and_shakes_the_accelerometer() -> None:
    w = World(seed=0)
    w.place_robot(0.3, 0.61, 0.0)
    w.walk(3.0, period=0.67)
    paws, accel = [], []
    for _ in range(250):
        w.step(8)
        s = w.sensors()
        paws.append([s[f"paw{leg}"] for leg in ("LF", "RF", "LH", "RH")])
        accel.append(s["accelZ"])
    paws_arr = np.array(paws)
    assert (paws_arr == 0.0).any(axis=0).all()  # each paw leaves the floor
    assert (paws_arr.sum(axis=1) >= 2).all()  # a trot keeps two on the floor
    assert np.std(accel) > 0.2


def test_battery_drains_faster_when_walking() -> None:
    idle, walking = World(seed=0), World(seed=0)
    walking.place_robot(0.3, 0.61, 0.0)
    walking.walk(-5.0)
    run(idle, 5.0)
    run(walking, 5.0)
    assert 0.99 < walking.battery < idle.battery < 1.0


def test_pat_only_after_ball_to_sound_then_to_experimenter() -> None:
    w = World(seed=0)
    cfg = w.config
    sx, sy = cfg.speaker_position
    ex, ey = w.room.experimenter_spot()
    near_sound = (sx + cfg.speaker_size[0] / 2 + 0.30, sy, math.pi)
    near_experimenter = (ex - 0.27, ey, 0.0)

    # Ball to the experimenter first: nothing.
    capture(w, *near_experimenter)
    run(w, 1.0)
    # The sound without the ball, then the experimenter with it: still nothing.
    w.place_ball(0.6, 0.6)
    w.place_robot(*near_sound)
    run(w, 0.5)
    capture(w, *near_experimenter)
    run(w, 1.0)
    names = [e[1] for e in w.events]
    assert "at_sound" in names and "at_experimenter" in names
    assert "pat" not in names and "ball_to_sound" not in names

    # With the ball at the sound, then at the experimenter: a pat, then a reset.
    w.place_robot(*near_sound)
    run(w, 0.1)
    assert w.ball_captured and w.events[-1][1] == "ball_to_sound"
    w.place_robot(*near_experimenter)
    backs = []
    for _ in range(round(1.5 / FRAME)):
        w.step(8)
        backs.append(
            [
                w.sensor(n) > ers7.device(n).on_threshold
                for n in ("backSensorF", "backSensorM", "backSensorR")
            ]
        )
    names = [e[1] for e in w.events]
    assert names.index("ball_to_sound") < names.index("pat") < names.index("reset")
    touched = np.array(backs).all(axis=1)
    assert touched.sum() * FRAME == pytest.approx(cfg.pat_duration, abs=0.02)
    assert not touched[-10:].any()
    # Put back near the start, ball released near its start.
    x, y, _ = w.robot_pose
    assert math.hypot(x - cfg.robot_start[0], y - cfg.robot_start[1]) < 0.25
    bx, by = w.ball_position
    assert math.hypot(bx - cfg.ball_start[0], by - cfg.ball_start[1]) < 0.25
    assert not w.ball_captured and w.experimenter.ball_was_at_sound is False


def test_experimenter_calls_the_robot_once_the_ball_was_at_the_sound() -> None:
    """Claps come every few seconds after ball -> sound, and at the usual rate before."""
    w = World(seed=4)
    cfg = w.config
    sx, sy = cfg.speaker_position

    def claps(seconds: float) -> int:
        start = len(w.events)
        run(w, seconds)
        return sum(1 for e in w.events[start:] if e[1] == "clap")

    before = claps(60.0)
    w.place_ball(0.6, 0.6)
    capture(w, sx + cfg.speaker_size[0] / 2 + 0.30, sy, math.pi)
    run(w, 0.2)
    assert w.experimenter.ball_was_at_sound
    after = claps(60.0)
    assert before <= 6  # clap_interval 30 s: a Poisson count this high is ~1e-3 likely
    assert after >= 60.0 / cfg.call_interval / 2


def test_experimenter_frees_a_ball_wedged_out_of_reach() -> None:
    """A ball lying between the speaker box and the west wall is put back into the room after
    free_ball_after seconds; one lying still in the open is left where it is."""
    w = World(seed=2)
    cfg = w.config
    w.place_robot(0.7, 0.3, 0.0)
    w.place_ball(0.6, 0.6)
    run(w, cfg.free_ball_after + 2.0)
    assert w.ball_position == pytest.approx((0.6, 0.6))
    sy = cfg.speaker_position[1]
    w.place_ball(cfg.ball_radius, sy)  # against the wall, touching the box
    assert w.room.ball_wedged()
    run(w, cfg.free_ball_after - 1.0)
    assert w.ball_position == pytest.approx((cfg.ball_radius, sy))
    run(w, 3.0)
    assert any(e[1] == "ball_freed" for e in w.events)
    assert not w.room.ball_wedged()
    bx, by = w.ball_position
    middle = (cfg.size / 2, cfg.size / 2)
    assert math.dist((bx, by), middle) == pytest.approx(
        math.dist((cfg.ball_radius, sy), middle) - cfg.free_ball_distance)


def test_experimenter_does_not_put_the_freed_ball_onto_the_robot() -> None:
    w = World(seed=2)
    cfg = w.config
    sy = cfg.speaker_position[1]
    w.place_ball(cfg.ball_radius, sy)
    # The robot stands where the ball would go (0.3 m toward the middle), facing it.
    w.place_robot(0.30, 0.90, math.pi - 0.7)
    run(w, cfg.free_ball_after + 3.0)
    assert w.ball_position == pytest.approx((cfg.ball_radius, sy))
    assert not any(e[1] == "ball_freed" for e in w.events)
    w.place_robot(0.8, 0.3, 0.0)  # out of the way: the ball is freed at once
    run(w, 0.1)
    assert any(e[1] == "ball_freed" for e in w.events)
    with pytest.raises(ValueError, match="free_ball_after"):
        RoomConfig(free_ball_after=0.0)


def _script(w: World) -> list:
    out = []
    w.set_joint("neck", -0.5, duration=0.5)
    w.walk(4.0, period=0.8)
    w.turn(1.5)
    for i in range(125):
        w.step(8)
        if i % 4 == 3:
            out.append(w.microphone())
            out.append(w.sensors())
        if i % 8 == 0:
            out.append(w.camera())
    out.append((w.robot_pose, w.ball_position, list(w.events), w.battery))
    return out


def test_same_seed_same_calls_same_outputs() -> None:
    a, b, c = (_script(World(seed=s, light="dim")) for s in (7, 7, 8))
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y)
        else:
            assert x == y
    differs = [
        not np.array_equal(x, z) for x, z in zip(a, c, strict=True) if isinstance(x, np.ndarray)
    ]
    assert any(differs)


def test_reading_the_camera_does_not_change_the_physics() -> None:
    def pose(read_camera: bool) -> tuple:
        w = World(seed=3)
        w.place_robot(0.25, 0.61, 0.0)
        w.place_ball(0.6, 0.62)
        w.walk(6.0, period=0.67)
        for i in range(750):
            w.step(8)
            if read_camera and i % 4 == 0:
                w.camera()
                w.sensors()
        return w.robot_pose, w.ball_position

    assert pose(True) == pose(False)


def test_bad_arguments_raise_and_change_nothing() -> None:
    w = World(seed=0)
    with pytest.raises(ValueError):
        World(seed=0, light="disco")
    with pytest.raises(ValueError):
        w.walk(1.0, period=0.0)
    with pytest.raises(ValueError):
        w.walk(float("nan"))
    with pytest.raises(ValueError):
        w.set_joint("headPan", float("inf"))
    with pytest.raises(KeyError):
        w.set_led("headPan", 1.0)
    with pytest.raises(ValueError):
        RoomConfig(ball_start=(2.0, 0.5))
    run(w, 0.5)
    assert w.robot_pose == pytest.approx(RoomConfig().robot_start)
    w.set_led("ledF1", 0.3)
    w.set_led("modeR", 0.7)  # on/off LED
    assert w.led("ledF1") == pytest.approx(0.3) and w.led("modeR") == 1.0


def test_step_listeners_follow_every_step_until_removed():
    world = World(seed=0)
    seen = []
    remove = world.on_step(lambda: seen.append(world.time_ms))
    world.step(32)
    world.step(8)
    remove()
    world.step(32)
    remove()  # a second removal is harmless
    assert seen == [32, 40]
