"""The pink ball: rolling, walls, pushes, capture between the fore limbs, and losing it."""

from __future__ import annotations

import math

import pytest

from emulator.world.simulation import World
from tests.emulator.test_world import capture

SEEDS = range(10)


def first_contact(seed: int, period: float) -> tuple[str, float]:
    """Walk straight at a resting ball; return how the first contact went and how far the ball
    ended up from where it was."""
    w = World(seed=seed)
    w.place_robot(0.25, 0.61, 0.0)
    w.place_ball(0.65, 0.61)
    w.walk(8.0, period=period)
    outcome = "none"
    for _ in range(1000):
        w.step(8)
        touches = [e[1] for e in w.events if e[1] in ("ball_captured", "ball_pushed")]
        if touches and outcome == "none":
            outcome = touches[0]
            w.walk(0.5, period=period)  # stop soon after the first contact
    x, y = w.ball_position
    return outcome, math.hypot(x - 0.65, y - 0.61)


def test_fast_approach_knocks_the_ball_away_slow_approach_captures_it() -> None:
    fast = [first_contact(s, period=0.67) for s in SEEDS]
    slow = [first_contact(s, period=3.0) for s in SEEDS]
    pushed_fast = sum(o == "ball_pushed" for o, _ in fast)
    pushed_slow = sum(o == "ball_pushed" for o, _ in slow)
    assert pushed_fast >= 8 and pushed_slow <= 2
    assert all(o != "none" for o, _ in fast + slow)  # every run reached the ball
    # Knocked balls roll off; captured ones move only with the robot for the half second after.
    assert sum(d for _, d in fast) > 2 * sum(d for _, d in slow)


def carry(seed: int, walk_period: float | None, turn_period: float | None) -> bool:
    """Capture the ball, then walk and/or turn for 6 s; True if the ball was lost."""
    w = World(seed=seed)
    capture(w, 0.3, 0.61, 0.0)
    if walk_period is not None:
        w.walk(6.0, period=walk_period)
    if turn_period is not None:
        w.turn(6.0, period=turn_period)
    for _ in range(750):
        w.step(8)
        if not w.ball_captured:
            assert w.events[-1][1] == "ball_lost"
            return True
    return False


def test_captured_ball_is_lost_sometimes_walking_more_often_turning_never_standing() -> None:
    seeds = range(16)
    standing = sum(carry(s, None, None) for s in seeds)
    walking = sum(carry(s, 1.0, None) for s in seeds)
    turning = sum(carry(s, None, 1.0) for s in seeds)
    assert standing == 0
    assert 0 < walking < len(seeds)
    assert turning > walking


def test_captured_ball_moves_with_the_robot() -> None:
    w = World(seed=1)
    capture(w, 0.3, 0.61, 0.0)
    w.place_robot(0.6, 0.4, math.pi / 2)
    bx, by = w.ball_position
    assert bx == pytest.approx(0.6, abs=1e-9)
    assert by == pytest.approx(0.4 + w.config.capture_offset, abs=1e-9)


def test_ball_rolls_to_a_stop_with_rolling_friction() -> None:
    w = World(seed=0)
    w.place_robot(0.25, 0.25, 0.0)
    w.place_ball(0.4, 0.8, vx=0.3, vy=0.0)
    w.step(3000)
    travelled = w.ball_position[0] - 0.4
    assert travelled == pytest.approx(0.3**2 / (2 * w.config.ball_deceleration), rel=0.05)
    before = w.ball_position
    w.step(1000)
    assert w.ball_position == before


def test_ball_bounces_off_walls_and_stays_in_the_room() -> None:
    w = World(seed=0)
    cfg = w.config
    w.place_robot(0.25, 0.25, 0.0)
    w.place_ball(0.9, 0.9, vx=1.0, vy=0.7)
    xs, ys = [], []
    for _ in range(500):
        w.step(8)
        x, y = w.ball_position
        xs.append(x)
        ys.append(y)
    r = cfg.ball_radius
    assert min(xs) >= r and max(xs) <= cfg.size - r and min(ys) >= r and max(ys) <= cfg.size - r
    assert max(xs) == pytest.approx(cfg.size - r) and xs[-1] < max(xs)  # it came back off the wall


def test_robot_cannot_push_a_ball_through_a_wall() -> None:
    w = World(seed=0)
    cfg = w.config
    w.place_robot(0.7, 0.61, 0.0)
    w.place_ball(cfg.size - cfg.ball_radius - 0.1, 0.64)  # off-centre: a push, not a capture
    w.walk(10.0, period=0.67)
    w.step(10000)
    x, _ = w.ball_position
    assert x <= cfg.size - cfg.ball_radius
    assert w.robot_pose[0] < cfg.size - cfg.body_front
    pushes = [e for e in w.events if e[1] == "ball_pushed"]
    assert len(pushes) < 20  # a pinned ball stops the robot; it is not pushed every frame
