"""Check Ball (Fig. 3): angle the neck down and look for the ball between the fore limbs."""

from __future__ import annotations

from typing import TYPE_CHECKING

from brain.aibo.skills.common import CHECK_NECK, CHECK_TILT, DONE, INTERRUPTED, Skill, Ticker

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation

__all__ = ["CheckBall"]


class CheckBall(Skill):
    """Angle the neck down and look for the ball between the fore limbs (K5)."""

    name = "check_ball"
    timeout = 3.0

    def __init__(self, settle: float = 0.5, looks: int = 5) -> None:
        self.settle = settle
        self.looks = looks

    def look(self, ticker: Ticker) -> bool:
        """Put the head in the check pose, wait for it, and vote over a few frames."""
        robot = ticker.robot
        robot.head(pan=0.0, neck=CHECK_NECK, tilt=CHECK_TILT, duration=None)
        ticker.wait(self.settle)
        votes = 0
        for _ in range(self.looks):
            votes += bool(ticker.step().ball.between_forelimbs)
        return 2 * votes > self.looks

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        return DONE  # the look itself happens in end(), once the robot is still

    def end(self, ticker: Ticker, outcome: str) -> str:
        if outcome != INTERRUPTED:
            self._check = self.look(ticker)
        return outcome
