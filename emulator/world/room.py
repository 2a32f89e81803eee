"""The play room's planar physics: the robot's pose and the ball, stepped in robot time.

The robot's footprint for collisions is its trunk rectangle plus the nose; a captured ball sits in
front of the chest between the fore limbs and is carried as part of the footprint. The room's
constants are in :mod:`emulator.world.config`, its geometry in :mod:`emulator.world.geometry`.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.world.config import RoomConfig

__all__ = ["Room"]


class Room:
    """The robot's planar pose and the ball, stepped in robot time.

    ``step`` takes the commanded forward speed and turn rate and returns the events it produced as
    ``(name, detail)`` pairs. The realised speeds (after walls) are ``speed`` and ``turn_rate``.
    """

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self._rng = rng
        self.x, self.y, self.heading = cfg.robot_start
        self.ball_x, self.ball_y = cfg.ball_start
        self.ball_vx = self.ball_vy = 0.0
        self.captured = False
        self.speed = 0.0  # realised forward speed, m/s
        self.turn_rate = 0.0  # realised yaw rate, rad/s
        self._capture_blocked_until = -math.inf
        self._time = 0.0
        # The speaker box's centre and half sizes on the floor, the experimenter's spot, and the
        # footprint without and with a captured ball (all checked every frame: worked out once).
        sx, sy = cfg.speaker_position
        self._speaker = (sx, sy, 0.5 * cfg.speaker_size[0], 0.5 * cfg.speaker_size[1])
        ex, ey = cfg.experimenter_position
        self._spot = (min(max(ex, 0.0), cfg.size), min(max(ey, 0.0), cfg.size))
        self._outlines = (self._outline(), self._outline(with_ball=True))
        # Squared distance of a ball centre from the trunk centre beyond which it cannot touch the
        # trunk (its corners' distance plus the radius, and a margin for rounding).
        corner = math.hypot(max(-cfg.body_rear, cfg.body_front), cfg.body_half_width)
        self._touch_reach = (corner + cfg.ball_radius + 1e-6) ** 2
        self._wedged: tuple[tuple[float, float, float] | None, bool] = (None, False)  # last asked
        # Where a still ball lay when _roll_ball last left it unchanged (most frames: it rests).
        self._ball_rests_at: tuple[float, float] | None = None
        # Farthest point of the footprint from the trunk centre (a captured ball adds its own).
        self._reach = max(math.hypot(px, py) + r for px, py, r in self._outlines[0])

    # --- placement (the experimenter's hands, and tests)

    def place_robot(self, x: float, y: float, heading: float) -> None:
        self.x, self.y, self.heading = float(x), float(y), _wrap(float(heading))
        self._resolve_collisions()

    def place_ball(self, x: float, y: float, vx: float = 0.0, vy: float = 0.0) -> None:
        r = self.cfg.ball_radius
        self.captured = False
        self.ball_x = min(max(float(x), r), self.cfg.size - r)
        self.ball_y = min(max(float(y), r), self.cfg.size - r)
        self.ball_vx, self.ball_vy = float(vx), float(vy)

    def reset(self) -> None:
        """Put robot and ball back near their start positions, as the experimenter does."""
        cfg, rng = self.cfg, self._rng
        x, y, h = cfg.robot_start
        n = rng.normal(size=5)
        self.place_robot(
            x + cfg.reset_noise * n[0],
            y + cfg.reset_noise * n[1],
            h + cfg.reset_heading_noise * n[2],
        )
        bx, by = cfg.ball_start
        self.place_ball(bx + cfg.reset_noise * n[3], by + cfg.reset_noise * n[4])
        self.speed = self.turn_rate = 0.0

    # --- queries

    def ball_wedged(self, margin: float = 0.02) -> bool:
        """The free ball touches two obstacles (walls, the speaker box) at once: out of reach."""
        if self.captured:
            return False
        cfg = self.cfg
        x, y = self.ball_x, self.ball_y
        if self._wedged[0] == (x, y, margin):  # asked every frame, mostly of a ball lying still
            return self._wedged[1]
        reach = cfg.ball_radius + margin
        size = cfg.size
        touching = (x < reach) + (x > size - reach) + (y < reach) + (y > size - reach)
        if self.speaker_distance(x, y) < reach:
            touching += 1
        self._wedged = ((x, y, margin), touching >= 2)
        return touching >= 2

    def to_body(self, x: float, y: float) -> tuple[float, float]:
        c, s = math.cos(self.heading), math.sin(self.heading)
        rx, ry = x - self.x, y - self.y
        return c * rx + s * ry, -s * rx + c * ry

    def to_world(self, bx: float, by: float) -> tuple[float, float]:
        c, s = math.cos(self.heading), math.sin(self.heading)
        return self.x + c * bx - s * by, self.y + s * bx + c * by

    def front(self) -> tuple[float, float]:
        """Where a captured ball sits: the robot's 'front' for nearness."""
        return self.to_world(self.cfg.capture_offset, 0.0)

    def speaker_distance(self, x: float, y: float) -> float:
        """How far the floor point (x, y) is from the speaker box's outline (0 inside it)."""
        sx, sy, hx, hy = self._speaker
        return math.hypot(max(abs(x - sx) - hx, 0.0), max(abs(y - sy) - hy, 0.0))

    def near_speaker(self) -> bool:
        return self.nearness()[0]

    def experimenter_spot(self) -> tuple[float, float]:
        """The point in the room closest to the experimenter: where the robot brings the ball."""
        return self._spot

    def near_experimenter(self) -> bool:
        return self.nearness()[1]

    def nearness(self) -> tuple[bool, bool]:
        """Whether the robot's front is near the speaker and near the experimenter's spot (both
        from one :meth:`front`: the experimenter asks every frame)."""
        fx, fy = self.front()
        sx, sy = self._spot
        near = self.cfg.near_distance
        return self.speaker_distance(fx, fy) < near, math.hypot(fx - sx, fy - sy) < near

    # --- stepping

    def step(self, t: float, dt: float, speed: float, turn_rate: float) -> list[tuple[str, str]]:
        self._time = t
        events: list[tuple[str, str]] = []
        x0, y0, h0 = self.x, self.y, self.heading
        self.heading = _wrap(h0 + turn_rate * dt)
        mid = h0 + 0.5 * turn_rate * dt
        self.x += speed * math.cos(mid) * dt
        self.y += speed * math.sin(mid) * dt
        self._resolve_collisions()
        self.speed = ((self.x - x0) * math.cos(mid) + (self.y - y0) * math.sin(mid)) / dt
        self.turn_rate = _wrap(self.heading - h0) / dt
        if self.captured:
            self._carry_ball(dt, events)
        else:
            self._roll_ball(dt)
            self._touch_ball(events)
        return events

    def _outline(self, with_ball: bool = False) -> tuple[tuple[float, float, float], ...]:
        """Body-frame points (x, y, radius) that must stay clear of walls and the speaker."""
        c = self.cfg
        f, r, w = c.body_front, c.body_rear, c.body_half_width
        pts = [(f, w, 0.0), (f, -w, 0.0), (r, w, 0.0), (r, -w, 0.0), (0.0, w, 0.0), (0.0, -w, 0.0)]
        pts.append((c.nose_reach, 0.0, 0.02))
        if with_ball:
            pts.append((c.capture_offset, 0.0, c.ball_radius))
        return tuple(pts)

    def _resolve_collisions(self) -> None:
        cfg = self.cfg
        sx, sy, hx, hy = self._speaker
        # Most of the time the robot is clear of everything: check its bounding circle first.
        reach = self._reach + (cfg.ball_radius if self.captured else 0.0)
        clear_of_walls = reach < min(self.x, self.y, cfg.size - self.x, cfg.size - self.y)
        clear_of_speaker = max(abs(self.x - sx) - hx, abs(self.y - sy) - hy) > reach
        if clear_of_walls and clear_of_speaker:
            if self.captured:
                self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
            return
        # Pressed against something (pure floats: this runs every frame while the robot pushes
        # against a wall, and max() calls cost more than the comparisons).
        outline, size = self._outlines[self.captured], cfg.size
        c, s = math.cos(self.heading), math.sin(self.heading)
        for _ in range(2):  # a push off one obstacle can press into another; twice settles it
            lo_x = hi_x = lo_y = hi_y = 0.0
            x, y = self.x, self.y
            for bx, by, rad in outline:
                px, py = x + c * bx - s * by, y + s * bx + c * by  # to_world()
                # How far each wall must push this point back in.
                if rad - px > lo_x:
                    lo_x = rad - px
                if px + rad - size > hi_x:
                    hi_x = px + rad - size
                if rad - py > lo_y:
                    lo_y = rad - py
                if py + rad - size > hi_y:
                    hi_y = py + rad - size
                # Speaker box: push out along the axis of least penetration.
                pen_x = hx + rad - abs(px - sx)
                pen_y = hy + rad - abs(py - sy)
                if pen_x > 0.0 and pen_y > 0.0:
                    if pen_x < pen_y:
                        lo_x, hi_x = (
                            (max(lo_x, pen_x), hi_x) if px > sx else (lo_x, max(hi_x, pen_x))
                        )
                    else:
                        lo_y, hi_y = (
                            (max(lo_y, pen_y), hi_y) if py > sy else (lo_y, max(hi_y, pen_y))
                        )
            if lo_x == hi_x and lo_y == hi_y:
                break  # no push: a second pass from the same place would find none either
            self.x += lo_x - hi_x
            self.y += lo_y - hi_y
        if self.captured:
            self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)

    def _roll_ball(self, dt: float) -> None:
        if self._ball_rests_at == (self.ball_x, self.ball_y) and not (self.ball_vx or self.ball_vy):
            return  # lying still where the last call left it unchanged: it would again
        before = (self.ball_x, self.ball_y, self.ball_vx, self.ball_vy)
        self._ball_rests_at = None
        self._move_ball(dt)
        if not (self.ball_vx or self.ball_vy) and before == (
            self.ball_x,
            self.ball_y,
            self.ball_vx,
            self.ball_vy,
        ):
            self._ball_rests_at = (self.ball_x, self.ball_y)

    def _move_ball(self, dt: float) -> None:
        cfg = self.cfg
        v = math.hypot(self.ball_vx, self.ball_vy)
        if v > 0.0:
            scale = max(v - cfg.ball_deceleration * dt, 0.0) / v
            scale = min(scale, cfg.ball_max_speed / v)
            self.ball_vx *= scale
            self.ball_vy *= scale
        self.ball_x += self.ball_vx * dt
        self.ball_y += self.ball_vy * dt
        r, e = cfg.ball_radius, cfg.ball_wall_restitution
        if self.ball_x < r or self.ball_x > cfg.size - r:
            self.ball_x = min(max(self.ball_x, r), cfg.size - r)
            self.ball_vx = -e * self.ball_vx
        if self.ball_y < r or self.ball_y > cfg.size - r:
            self.ball_y = min(max(self.ball_y, r), cfg.size - r)
            self.ball_vy = -e * self.ball_vy
        # Speaker box: circle against the box, reflect the normal component.
        sx, sy, hx, hy = self._speaker
        qx = min(max(self.ball_x, sx - hx), sx + hx)
        qy = min(max(self.ball_y, sy - hy), sy + hy)
        dx, dy = self.ball_x - qx, self.ball_y - qy
        d = math.hypot(dx, dy)
        if 0.0 < d < r:
            nx, ny = dx / d, dy / d
            self.ball_x, self.ball_y = qx + nx * r, qy + ny * r
            vn = self.ball_vx * nx + self.ball_vy * ny
            if vn < 0.0:
                self.ball_vx -= (1.0 + e) * vn * nx
                self.ball_vy -= (1.0 + e) * vn * ny

    def _touch_ball(self, events: list[tuple[str, str]]) -> None:
        """Ball on the trunk: caught between the fore limbs if slow and centred, else pushed."""
        cfg, rng = self.cfg, self._rng
        r = cfg.ball_radius
        gx, gy = self.ball_x - self.x, self.ball_y - self.y
        if gx * gx + gy * gy > self._touch_reach:
            return  # beyond the trunk's corners by more than the ball's radius (most frames)
        px, py = self.to_body(self.ball_x, self.ball_y)
        qx = min(max(px, cfg.body_rear), cfg.body_front)
        qy = min(max(py, -cfg.body_half_width), cfg.body_half_width)
        dx, dy = px - qx, py - qy
        d = math.hypot(dx, dy)
        if d >= r:
            return
        nx, ny = (dx / d, dy / d) if d > 1e-9 else (1.0, 0.0)
        # Velocities in the body frame: the trunk's at the contact point and the ball's.
        c, s = math.cos(self.heading), math.sin(self.heading)
        rvx, rvy = self.speed - self.turn_rate * qy, self.turn_rate * qx
        bvx, bvy = c * self.ball_vx + s * self.ball_vy, -s * self.ball_vx + c * self.ball_vy
        closing = (rvx - bvx) * nx + (rvy - bvy) * ny
        in_mouth = px > cfg.body_front and abs(py) < cfg.mouth_half_width
        can_catch = in_mouth and closing > -0.01 and self._time >= self._capture_blocked_until
        if can_catch and rng.random() < self._capture_probability(closing):
            self.captured = True
            self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
            events.append(("ball_captured", f"{closing:.3f} m/s"))
            return
        # Not caught: separate the ball and, if the trunk was closing on it, knock it away.
        sep_x, sep_y = self.to_world(qx + nx * r, qy + ny * r)
        self.ball_x, self.ball_y = sep_x, sep_y
        self._roll_ball(0.0)  # keep it inside the walls and out of the speaker
        if abs(self.ball_x - sep_x) + abs(self.ball_y - sep_y) > 1e-9:
            # Pinned against a wall or the speaker: the ball stops the robot instead.
            self.x += self.ball_x - sep_x
            self.y += self.ball_y - sep_y
            self.speed = 0.0
            self.ball_vx = self.ball_vy = 0.0
            self._resolve_collisions()
            return
        if closing > 0.0:
            kick = rng.normal(0.0, cfg.push_spread * closing)
            bvx += (1.0 + cfg.push_restitution) * closing * nx - ny * kick
            bvy += (1.0 + cfg.push_restitution) * closing * ny + nx * kick
            self.ball_vx, self.ball_vy = c * bvx - s * bvy, s * bvx + c * bvy
            if closing > 0.01:
                events.append(("ball_pushed", f"{closing:.3f} m/s"))

    def _capture_probability(self, closing: float) -> float:
        cfg = self.cfg
        if closing <= cfg.capture_soft_speed:
            return 1.0
        frac = (closing - cfg.capture_soft_speed) / (
            cfg.capture_hard_speed - cfg.capture_soft_speed
        )
        return max(1.0 - frac * (1.0 - cfg.capture_min_probability), cfg.capture_min_probability)

    def _carry_ball(self, dt: float, events: list[tuple[str, str]]) -> None:
        """A captured ball moves with the robot; it rolls out faster when walking or turning."""
        cfg, rng = self.cfg, self._rng
        self.ball_x, self.ball_y = self.to_world(cfg.capture_offset, 0.0)
        fwd = self.speed / cfg.walk_max_forward
        rate = cfg.loss_rate_walk * max(fwd, 0.0) ** 2
        rate += cfg.loss_rate_turn * (self.turn_rate / cfg.turn_max) ** 2
        if self.speed < -1e-3:
            rate += cfg.loss_rate_backward
        if rng.random() >= rate * dt:
            return
        self.captured = False
        self._capture_blocked_until = self._time + cfg.recapture_delay
        # It rolls out sideways, to the outside of a turn (random side when going straight), a bit
        # ahead of the robot.
        side = (
            -math.copysign(1.0, self.turn_rate)
            if abs(self.turn_rate) > 0.05
            else rng.choice((-1.0, 1.0))
        )
        lateral = side * rng.uniform(0.15, 0.35)
        forward = max(self.speed, 0.0) + rng.uniform(0.0, 0.1)
        c, s = math.cos(self.heading), math.sin(self.heading)
        vx, vy = forward, lateral + self.turn_rate * cfg.capture_offset
        self.ball_vx, self.ball_vy = c * vx - s * vy, s * vx + c * vy
        events.append(("ball_lost", "left" if side > 0 else "right"))


def _wrap(a: float) -> float:
    """Angle into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
