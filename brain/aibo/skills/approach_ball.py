"""Approach Ball (Fig. 3): walk quickly toward the ball until it looks near (a parameter)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from brain.aibo.skills.common import (
    BACKED_CLEAR,
    BLOCKED,
    BOTTOM_EDGE,
    CONTROL_PERIOD,
    DONE,
    LOOK_AHEAD,
    BallSkill,
    Progress,
    clip,
    view_pitch,
)
from brain.aibo.state import ball_pixels

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation
    from brain.aibo.state import NearnessThresholds

__all__ = ["ApproachBall"]


class ApproachBall(BallSkill):
    """Walk quickly toward the ball; stop when its pink pixels reach the nearness threshold.

    The head stays at the look-ahead pose (K3): the ball's pixel count then grows as the robot
    closes in until the ball slips out of the bottom of the view. A threshold above that peak is
    never exceeded and the robot runs into the ball, knocking it away; the peak is lower in dim
    light. That is the trade-off the hill-climber of :mod:`brain.aibo.agent` settles.
    """

    name = "approach_ball"

    def __init__(
        self,
        thresholds: NearnessThresholds,
        speed: float = 0.16,
        turn_gain: float = 1.5,
        lost_after: float = 0.5,
        stall: float = 3.0,
        timeout: float = 15.0,
        back: float = 2.0,
        back_speed: float = 0.08,
    ) -> None:
        super().__init__(speed, turn_gain, back, lost_after, stall, timeout)
        self.thresholds = thresholds
        self.back_speed = back_speed

    def begin(self, robot: Robot, obs: Observation) -> None:
        super().begin(robot, obs)
        # Seen with the head lower than the look-ahead pose (Explore's second turn, a Capture
        # Ball that lost it), the ball may be too close for the look-ahead view: back off,
        # turning toward it, until it is half-way up that view (K3). The first look-ahead frame
        # decides the same for a ball cut off by the view's bottom edge.
        low = obs.ball.visible and view_pitch(obs) < LOOK_AHEAD - 0.1
        self._backing = self.back if low else 0.0
        self._back_turn = self.steer(obs.ball.x, 0.5) if low else 0.0
        self._first = True
        self.look(robot, LOOK_AHEAD)
        self._progress = Progress(self.stall)
        self.detail["threshold"] = self.thresholds.ball_pixels
        self.detail["max_pixels"] = 0.0

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        pixels = ball_pixels(obs)
        self.detail["pixels"] = pixels
        self.detail["max_pixels"] = max(self.detail["max_pixels"], pixels)
        if pixels >= self.thresholds.ball_pixels:
            return DONE
        if self._first:
            self._first = False
            if obs.ball.visible and obs.ball.y >= BOTTOM_EDGE:
                # Too close to approach: walking on runs into it before the count can grow.
                self._backing = self.back
        if self._backing > 0.0 and not (obs.ball.visible and obs.ball.y < BACKED_CLEAR):
            if obs.ball.visible:  # keep turning toward it while it is in view
                self._back_turn = self.steer(obs.ball.x, 0.5)
            self._backing -= CONTROL_PERIOD
            self.count("backed", CONTROL_PERIOD)
            robot.walk(-self.back_speed, self._back_turn)
            return None
        self._backing = 0.0  # in view: approach as usual from here
        if self._progress.stalled(pixels):
            return BLOCKED  # walking, but the ball grows no bigger: a wall or the speaker box
        if not obs.ball.visible:
            return self.out_of_sight(robot)
        self.in_sight()
        x = obs.ball.x
        # Full speed when the ball is ahead, slower while it is off to one side.
        forward = self.speed * clip(1.0 - 1.5 * abs(x), 0.0, 1.0)
        robot.walk(forward, self.steer(x, 1.5))
        return None
