"""Capture Ball (Fig. 3): creep toward the ball until it is between the fore limbs, then look."""

from __future__ import annotations

from typing import TYPE_CHECKING

from brain.aibo.skills.check_ball import CheckBall
from brain.aibo.skills.common import (
    BLOCKED,
    CHECK_NECK,
    CONTROL_PERIOD,
    DONE,
    INTERRUPTED,
    LOOK_DOWN,
    BallSkill,
    HeadTracker,
    Progress,
    Ticker,
    clip,
    view_pitch,
)
from brain.aibo.state import ball_pixels

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation

__all__ = ["CaptureBall"]


class CaptureBall(BallSkill):
    """Creep toward the ball, centred, until it is under the chin; then look down (K4).

    Walking fast knocks the ball away (the paper's reason for this skill), so the speed stays
    below what lets a centred ball settle between the fore limbs.
    """

    name = "capture_ball"

    def __init__(
        self,
        speed: float = 0.04,
        turn_gain: float = 0.8,
        push: float = 0.5,
        back: float = 1.5,
        lost_after: float = 0.7,
        stall: float = 4.0,
        timeout: float = 12.0,
    ) -> None:
        super().__init__(speed, turn_gain, back, lost_after, stall, timeout)
        self.push = push  # s of creeping on once the ball is at the chest
        self._look = CheckBall()

    def begin(self, robot: Robot, obs: Observation) -> None:
        super().begin(robot, obs)
        # Not in view: it may be right in front, below the look-ahead view.
        self._head = HeadTracker(robot, view_pitch(obs) if obs.ball.visible else LOOK_DOWN)
        self._pushed = 0.0
        self._close = False
        # Seen from a look down, the ball is already at the chest but not between the fore
        # limbs (or the last look would have said so): step back first to come at it centred.
        self._backing = self.back if obs.ball.visible and view_pitch(obs) <= LOOK_DOWN else 0.0
        # The head starts wherever the last skill left it: give tracking a second to frame.
        self._progress = Progress(self.stall, margin=0.02, grace=1.0)

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        if self._backing > 0.0:
            self._backing -= CONTROL_PERIOD
            self._head.track(obs, target_y=0.3)
            robot.walk(-self.speed, 0.0)
            return None
        if self._close:
            # Tracking took the head almost straight down: the ball is at the chest. Creep a
            # little further so it settles, then stop and look.
            self._pushed += CONTROL_PERIOD
            if self._pushed >= self.push:
                return DONE
            robot.walk(self.speed, 0.0)
            return None
        if not obs.ball.visible:
            return self.out_of_sight(robot)
        self.in_sight()
        self._head.track(obs, target_y=0.3)
        # Closing in, the tracked ball keeps growing; if it stops, the ball is out of reach
        # (against a wall, in the speaker's corner).
        if self._progress.stalled(ball_pixels(obs)):
            return BLOCKED
        x = obs.ball.x
        self._close = self._head.pitch <= CHECK_NECK + 0.05 and abs(x) < 0.25
        robot.walk(self.speed * clip(1.0 - 2.0 * abs(x), 0.0, 1.0), self.steer(x, 0.5))
        return None

    def end(self, ticker: Ticker, outcome: str) -> str:
        if outcome != INTERRUPTED:
            self._check = self._look.look(ticker)
        return outcome
