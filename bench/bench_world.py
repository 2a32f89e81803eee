"""Cost of the emulated world per OPEN-R frame, camera frame, microphone buffer and URBI cycle.

The URBI server steps the world 4 x 8 ms per 32 ms cycle, reads the sensors and the microphones
once per cycle and renders about 30 camera frames a second. This prints medians of each part (and
of a still robot's frame, which only gets new noise), the JPEG size, and how many robot seconds a
cycle mix (4 steps + sensors + mic + camera + JPEG) runs per wall second. Then the camera (a ray
caster) and the rasterising camera render the same poses of the walking robot, alternately pose
by pose: median CPU ms per frame of each, and their ratio.
Run: ``python bench/bench_world.py [--cycles N] [--size 208x160] [--light dim]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from emulator.world.camera import Camera, RasterCamera, encode_jpeg
from emulator.world.simulation import World
from protocols import ers7


def median_us(
    fn: Callable[[], object], repeat: int, before: Callable[[], object] | None = None
) -> float:
    """Median wall time of ``fn`` in microseconds; ``before`` runs untimed before each call."""
    times = []
    for _ in range(repeat):
        if before is not None:
            before()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def busy_world(seed: int, light: str) -> World:
    """A robot walking circles of 0.2 m radius round the room's centre, past the ball."""
    w = World(seed=seed, light=light)
    w.place_robot(0.61, 0.41, 0.0)
    w.walk(1e6, period=0.8)
    w.turn(1e6, period=2.0)
    w.set_joint("headPan", 0.6, duration=2.0)
    w.set_joint("neck", -0.3, duration=1.0)
    w.step(1000)
    return w


def renderers_side_by_side(
    w: World, n: int, width: int, height: int, light: str
) -> dict[str, tuple[float, float]]:
    """Median CPU ms per frame of each camera on ``n`` poses of the walking world: the frame
    before noise and the whole render (noise too), each pose rendered by both in turn (ABBA)."""
    frame_ms = round(ers7.TIMING.frame * 1000)
    poses = []
    for _ in range(n):
        w.step(frame_ms * ers7.TIMING.frames_per_buffer)
        origin, rotation = w.camera_pose
        poses.append((origin, rotation, w._ball_xyz()))
    cams = {
        "raster": RasterCamera(w.config, np.random.default_rng(0)),
        "raycast": Camera(w.config, np.random.default_rng(0)),
    }
    scene: dict[str, list[float]] = {k: [] for k in cams}
    full: dict[str, list[float]] = {k: [] for k in cams}
    for i, (origin, rotation, ball) in enumerate(poses):
        order = ("raster", "raycast") if i % 2 else ("raycast", "raster")
        for name in (*order, *reversed(order)):
            cam = cams[name]
            t0 = time.process_time()
            cam.noise_free(origin, rotation, ball, light, width, height)
            t1 = time.process_time()
            cam._last = None  # so that render renders anew
            cam.render(origin, rotation, ball, light, width, height)
            t2 = time.process_time()
            scene[name].append((t1 - t0) * 1e3)
            full[name].append((t2 - t1) * 1e3)
    return {k: (statistics.median(scene[k]), statistics.median(full[k])) for k in cams}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=600, help="32 ms cycles per measurement")
    parser.add_argument("--size", default="208x160", help="camera frame WIDTHxHEIGHT")
    parser.add_argument("--quality", type=int, default=ers7.CAMERA.default_jpegfactor)
    parser.add_argument("--light", default="bright", choices=("bright", "dim"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))
    n = args.cycles
    frame_ms = round(ers7.TIMING.frame * 1000)
    steps = ers7.TIMING.frames_per_buffer

    w = busy_world(args.seed, args.light)
    step_us = median_us(lambda: w.step(frame_ms), n * steps)
    idle = World(seed=args.seed, light=args.light)
    idle_us = median_us(lambda: idle.step(frame_ms), n * steps)

    def next_cycle() -> None:
        w.step(frame_ms * steps)  # a new robot time, so nothing is cached

    # The IR sensors measure every other 32 ms snapshot: time snapshots in pairs.
    sensors_us = median_us(lambda: (w.sensors(), next_cycle(), w.sensors()), n, next_cycle) / 2
    sensors_us -= median_us(next_cycle, n) / 2
    mic_us = median_us(w.microphone, n, next_cycle)
    camera_us = median_us(lambda: w.camera(width, height), n, next_cycle)
    # A robot standing still sees the same scene: only the noise is new (a third of the frames
    # of experiment 2).
    still_us = median_us(lambda: idle.camera(width, height), n, lambda: idle.step(frame_ms * steps))
    frame = w.camera(width, height)
    jpeg_us = median_us(lambda: encode_jpeg(frame, args.quality), n)
    jpeg_size = statistics.median(
        len(encode_jpeg(w.camera(width, height), args.quality)) for _ in range(50)
    )

    def cycle() -> None:
        for _ in range(steps):
            w.step(frame_ms)
        w.sensors()
        w.microphone()
        encode_jpeg(w.camera(width, height), args.quality)

    t0 = time.perf_counter()
    cycle_us = median_us(cycle, n)
    wall = time.perf_counter() - t0
    robot_s = n * ers7.TIMING.cycle
    cycle_budget_us = ers7.TIMING.cycle * 1e6
    no_cam = steps * step_us + sensors_us + mic_us

    print(f"world bench: {n} cycles, camera {width}x{height}, q{args.quality}, {args.light} light")
    print(f"  step (8 ms frame), walking      {step_us:8.1f} us  (idle {idle_us:.1f} us)")
    print(f"  sensors snapshot (all of them)  {sensors_us:8.1f} us")
    print(f"  microphone (512 frames)         {mic_us:8.1f} us")
    print(f"  camera render                   {camera_us:8.1f} us  (still robot {still_us:.1f} us)")
    print(f"  JPEG encode                     {jpeg_us:8.1f} us  (median {jpeg_size:.0f} bytes)")
    print(f"  cycle, 4 steps + sensors + mic + camera + JPEG: median {cycle_us:.0f} us")
    print(
        f"  robot seconds per wall second: {cycle_budget_us / cycle_us:.1f} (median cycle), "
        f"{robot_s / wall:.1f} (all {n} cycles incl. outliers)"
    )
    print(
        f"  without the camera: {no_cam:.0f} us a cycle ({cycle_budget_us / no_cam:.0f}x real time)"
    )
    side = renderers_side_by_side(busy_world(args.seed, args.light), n, width, height, args.light)
    (rs, rf), (cs, cf) = side["raster"], side["raycast"]
    print(f"  renderers on the same {n} poses (CPU, median ms per frame), raster vs ray cast:")
    print(f"    before noise  {rs:.3f} vs {cs:.3f}  ({cs / rs:.2f}x)")
    print(f"    with noise    {rf:.3f} vs {cf:.3f}  ({cf / rf:.2f}x)")


if __name__ == "__main__":
    main()
