"""The emulator's fast paths give exactly what the straightforward computations give: the camera's
frames (bare room in bands of rows, objects in their footprints) against a full-frame cast, the
IR cast's object culling against testing every object, and the shared argument checks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from emulator.clock import LockstepClock, RealTimeClock, check_advance, check_speed
from emulator.impairments import check_bandwidth, check_small_write_delay
from emulator.urbi.server import Emulator
from emulator.world import camera as cam_mod
from emulator.world.camera import Camera
from emulator.world.config import RoomConfig
from emulator.world.geometry import Surface, cast, closer, room_hit, solids
from emulator.world.simulation import World


def reference_frame(
    cam: Camera, origin: np.ndarray, rotation: np.ndarray, ball: tuple, light: str, w: int, h: int
) -> np.ndarray:
    """The frame as the camera defines it: every pixel ray cast against everything, then labels,
    shading, the colour table and noise, over the whole frame."""
    cfg, c = cam._cfg, cam_mod
    rays = cam._rays_for(w, h)
    d = (rotation.astype(np.float32) @ rays.dirs).reshape(3, h, w)
    o = tuple(float(v) for v in origin)
    t, surface = cast(cfg, ball, o, tuple(d), rays.dir_sq)
    label = c._SURFACE_LABEL[surface]
    floor = surface == Surface.FLOOR
    with np.errstate(invalid="ignore"):
        hx, hy = o[0] + t * d[0], o[1] + t * d[1]
        tile_x = (hx * (1.0 / c._TILE)).astype(np.int32)
        tile_y = (hy * (1.0 / c._TILE)).astype(np.int32)
        dark = (hx - ball[0]) ** 2 + (hy - ball[1]) ** 2 < (0.9 * cfg.ball_radius) ** 2
    label[floor & ((tile_x + tile_y) & 1).astype(bool)] = c._FLOOR_ALT
    label[floor & dark] = c._SHADOW
    person, z = surface == Surface.PERSON, o[2] + t * d[2]
    label[person & (z > 0.85)] = c._SHIRT
    label[person & (z > 1.45)] = c._HEAD
    level = label * np.int32(c._LEVELS) + rays.level
    on_ball = surface == Surface.BALL
    tb = np.where(on_ball, t, np.float32(0.0))
    cos = sum((o[k] - ball[k] + tb * d[k]) * c._LIGHT_DIR[k] for k in range(3))
    shade = rays.vignette * (0.45 + 0.75 * np.maximum(cos * (1.0 / cfg.ball_radius), 0.0))
    lit = (shade * ((c._LEVELS - 1) / c._SHADE_MAX)).astype(np.int32) + c._BALL * c._LEVELS
    level[on_ball] = lit[on_ball]
    bgra = cam._table(light)[level].view(np.uint8).reshape(h, w, 4)
    offset = cam._draw_noise(light, w * h * 3)  # as Camera.expose draws it
    return cam._add_noise(cv2.cvtColor(bgra, cv2.COLOR_BGRA2BGR), light, offset)


def poses(count: int, seed: int, config: RoomConfig | None = None):
    """Robots about the room and against its walls, looking up, down and sideways, with the ball
    ahead, under the chin or elsewhere."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        w = World(seed=i, config=config)
        if i % 2:
            x, y = rng.uniform(0.2, 1.0, 2)
            heading = rng.uniform(-math.pi, math.pi)
        else:  # close to a wall, facing it more or less
            along, gap = rng.uniform(0.25, 0.97), rng.uniform(0.14, 0.3)
            x, y, heading = [
                (gap, along, math.pi),
                (1.22 - gap, along, 0.0),
                (along, gap, -math.pi / 2),
                (along, 1.22 - gap, math.pi / 2),
            ][i // 2 % 4]
            heading += rng.uniform(-0.8, 0.8)
        w.place_robot(x, y, heading)
        reach = rng.uniform(0.17, 0.5)
        w.place_ball(x + reach * math.cos(heading), y + reach * math.sin(heading))
        w.set_joint("neck", rng.uniform(-1.3, 0.0))
        w.set_joint("headPan", rng.uniform(-1.5, 1.5))
        w.set_joint("headTilt", rng.uniform(-0.3, 0.7))
        if i % 5 == 0:
            w.sit()
        w.step(1600)
        yield w


@pytest.mark.parametrize("walls", [RoomConfig().wall_height, 0.12])  # 0.12 m: the camera sees over
def test_frames_are_the_full_cast_pixel_for_pixel(walls: float) -> None:
    seen = set()
    for k, w in enumerate(poses(48, seed=5, config=RoomConfig(wall_height=walls))):
        origin, rotation = w.camera_pose
        light = "dim" if k % 3 == 0 else "bright"
        fast = Camera(w.config, np.random.default_rng(k))
        slow = Camera(w.config, np.random.default_rng(k))
        for size in ((208, 160), (104, 80), (57, 31)):
            frame = fast.render(origin, rotation, w._ball_xyz(), light, *size)
            expected = reference_frame(slow, origin, rotation, w._ball_xyz(), light, *size)
            assert np.array_equal(frame, expected), (k, size)
        _, surface = fast.trace(origin, rotation, w._ball_xyz(), 104, 80)
        seen.update(np.unique(surface).tolist())
    assert seen == set(Surface)  # the poses showed every kind of surface


def test_a_shadow_whose_ball_is_out_of_view_is_drawn() -> None:
    # The ball's footprint is its exact image extent and its shadow has one of its own: here the
    # ball is just off the right edge while its shadow is in the frame.
    w = World(seed=0)
    origin = np.array([0.379112892415174, 0.44919795311973004, 0.1535940221850598])
    rotation = np.array([
        [0.42229024616204663, -0.8834798321649661, 0.20281601059620907],
        [0.7963915668657802, 0.4684691944597462, 0.3824880208154292],
        [-0.4329335055426708, 0.0, 0.9014258592799156],
    ])
    ball = (0.7, 0.6, 0.04)
    fast = Camera(w.config, np.random.default_rng(1))
    slow = Camera(w.config, np.random.default_rng(1))
    _, surface = fast.trace(origin, rotation, ball, 208, 160)
    assert not (surface == Surface.BALL).any()
    frame = fast.render(origin, rotation, ball, "bright", 208, 160)
    assert np.array_equal(frame, reference_frame(slow, origin, rotation, ball, "bright", 208, 160))


def test_a_repeated_scene_renders_as_a_fresh_one_with_fresh_noise() -> None:
    """The camera keeps its last noise-free frame for a robot standing still: every frame is
    still the one a camera without that memory renders, whatever changes between frames (pose,
    ball, light, size) and whatever does not."""
    w = World(seed=0)
    w.place_robot(0.3, 0.6, 0.0)
    w.place_ball(0.55, 0.6)
    w.set_joint("neck", -0.4)
    w.step(1600)
    origin, rotation = w.camera_pose
    ball = w._ball_xyz()
    _, surface = Camera(w.config, np.random.default_rng(0)).trace(origin, rotation, ball, 208, 160)
    assert (surface == Surface.BALL).any()  # so moving the ball changes the frame
    moved = origin + np.array([0.0, 0.0, 1e-12])
    shots = [
        (origin, rotation, ball, "bright", 208, 160),
        (origin, rotation, ball, "bright", 208, 160),
        (origin, rotation, (ball[0] + 0.01, ball[1], ball[2]), "bright", 208, 160),
        (origin, rotation, ball, "dim", 208, 160),
        (origin, rotation, ball, "dim", 104, 80),
        (moved, rotation, ball, "dim", 104, 80),
        (origin, rotation, ball, "dim", 104, 80),
    ]
    cached = Camera(w.config, np.random.default_rng(9))
    fresh = Camera(w.config, np.random.default_rng(9))
    frames = []
    for shot in shots:
        frames.append(cached.render(*shot))
        fresh._last = None  # forget: render every frame from scratch
        assert np.array_equal(frames[-1], fresh.render(*shot))
    assert not np.array_equal(frames[0], frames[1])  # the same scene, new noise
    assert frames[0].mean() != frames[3].mean()  # the light changed the frame


def test_a_sensor_list_reads_what_each_device_reads() -> None:
    """The driver's sensor loop list is read through the devices' quick readers: every item is
    exactly the device's SI value in wire units, and a list mixing in other names (a constant,
    a variable) still reads each of them."""
    from emulator.urbi.kernel import Kernel
    from protocols import ers7
    from protocols.urbi.script import ScriptParser

    names = [j.name for j in ers7.JOINTS] + [d.name for d in (*ers7.SENSORS, *ers7.BUTTONS)]
    kernel = Kernel(World(seed=4), lockstep=True)
    w = kernel.world
    w.walk(10.0)
    w.set_joint("headPan", 0.7)
    kernel.devices.assign(("gain",), 2.0, {})
    parser = ScriptParser()
    parser.feed(("[" + ", ".join(f"{n}.val" for n in names) + "];[pi, gain, headPan];").encode())
    plain, mixed = (parser.next_statement().body.expr for _ in range(2))
    for _ in range(3):
        w.step(96)
        expected = [
            ers7.to_wire(n, w.joint(n) if isinstance(ers7.device(n), ers7.Joint) else w.sensor(n))
            for n in names
        ]
        assert kernel._eval(plain) == tuple(expected)
        assert kernel._eval(mixed) == (math.pi, 2.0, ers7.to_wire("headPan", w.joint("headPan")))


def test_ir_cast_culling_changes_nothing() -> None:
    """cast() skips objects a few rays cannot reach before the room; the result is the same as
    testing every object, for unit, float32 and axis-aligned rays."""
    cfg = RoomConfig()
    rng = np.random.default_rng(2)
    for i in range(400):
        ball = (*rng.uniform(0.05, 1.17, 2), cfg.ball_radius)
        n = int(rng.integers(1, 9))
        origin = tuple(rng.uniform(0.05, 1.17, (3, n)) * np.array([[1.0], [1.0], [0.25]]))
        direction = rng.normal(size=(3, n))
        direction /= np.linalg.norm(direction, axis=0)
        if i % 4 == 0:
            direction[int(rng.integers(0, 3))] = 0.0  # exactly along a wall or the floor
        if i % 5 == 0:
            origin = tuple(v.astype(np.float32) for v in origin)
            direction = direction.astype(np.float32)
        t, surface = cast(cfg, ball, origin, tuple(direction))
        t_all, surface_all = room_hit(cfg, origin, tuple(direction))
        for solid in solids(cfg, ball):
            closer(t_all, surface_all, solid.hit(origin, tuple(direction), 1.0), solid.surface)
        assert np.array_equal(t, t_all) and np.array_equal(surface, surface_all)
    # A ray from the chest straight into a ball in front of it still finds the ball.
    t, surface = cast(
        cfg, (0.5, 0.5, 0.04), tuple(np.array([[0.3], [0.5], [0.04]])), (1.0, 0.0, 0.0)
    )
    assert surface[0] == Surface.BALL and t[0] == pytest.approx(0.16)


def test_the_ir_cast_meets_the_room_bit_for_bit_as_room_hit() -> None:
    """cast() works out a few float64 rays' room hits in plain floats: the same bits as
    room_hit's numpy (signed zeros and all), also for rays from a wall or the floor, along a wall,
    or with a zero component of either sign."""
    cfg = RoomConfig()
    rng = np.random.default_rng(3)
    far = (cfg.size + 1.0, cfg.size + 1.0, 0.02)  # a ball out of every ray's way
    edges = (0.0, -0.0, cfg.size, cfg.wall_height)
    for i in range(3000):
        n = int(rng.integers(1, 9))
        origin = rng.uniform(0.0, cfg.size, (3, n)) * np.array([[1.0], [1.0], [0.3]])
        direction = rng.normal(size=(3, n))
        if i % 3 == 0:  # a coordinate on a wall, the floor or the wall's top edge
            origin[int(rng.integers(0, 3)), int(rng.integers(0, n))] = rng.choice(edges)
        if i % 2 == 0:  # a zero component, either sign
            direction[int(rng.integers(0, 3)), int(rng.integers(0, n))] = rng.choice((0.0, -0.0))
        t, surface = cast(cfg, far, tuple(origin), tuple(direction))
        t_room, surface_room = room_hit(cfg, tuple(origin), tuple(direction))
        for solid in solids(cfg, far):
            closer(t_room, surface_room, solid.hit(tuple(origin), tuple(direction)), solid.surface)
        assert t.tobytes() == t_room.tobytes() and surface.tobytes() == surface_room.tobytes()


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_speed_is_checked_once_for_the_clock_and_the_emulator(bad: float) -> None:
    assert check_speed(2.5) == 2.5
    for make in (check_speed, RealTimeClock, lambda s: Emulator(speed=s)):
        with pytest.raises(ValueError, match="speed must be > 0"):
            make(bad)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_advance_is_checked_once_for_the_clock_and_the_emulator(bad: float) -> None:
    assert check_advance(0.0) == 0.0 and check_advance(32.5) == 32.5
    for advance in (check_advance, LockstepClock().advance):
        with pytest.raises(ValueError, match="finite number of ms >= 0"):
            advance(bad)
    with Emulator(lockstep=True) as emu, pytest.raises(ValueError, match="finite number of ms"):
        emu.advance(bad)


def test_link_impairments_are_checked_once_for_the_link_and_the_emulator() -> None:
    assert check_bandwidth(None) is None and check_bandwidth(2e6) == 2e6
    assert check_small_write_delay(0.0) == 0.0 and check_small_write_delay(0.2) == 0.2
    for bad in (0.0, -5.0, math.nan):
        with pytest.raises(ValueError, match="bandwidth must be > 0"):
            check_bandwidth(bad)
        with pytest.raises(ValueError, match="bandwidth must be > 0"):
            Emulator(bandwidth=bad)
    for bad in (-0.1, 10.5, math.nan):
        with pytest.raises(ValueError, match=r"small_write_delay must be 0\.\.10 s"):
            check_small_write_delay(bad)
        with pytest.raises(ValueError, match=r"small_write_delay must be 0\.\.10 s"):
            Emulator(small_write_delay=bad)
