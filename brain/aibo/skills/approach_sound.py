"""Approach Sound (Fig. 3) for the speaker's tone: steer by the level difference between the
ears until the tone sounds near (a parameter)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from brain.aibo.skills.common import CONTROL_PERIOD, DONE, LOOK_AHEAD, Skill, clip
from brain.aibo.state import sound_level_db

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation, SoundLevel
    from brain.aibo.state import NearnessThresholds

__all__ = ["ApproachSound"]


class ApproachSound(Skill):
    """Walk toward the speaker's tone: the inter-aural level difference sets the turn rate while
    walking forward; stop when the tone's level reaches the nearness threshold (K6, K7)."""

    band = "tone"

    def __init__(
        self,
        thresholds: NearnessThresholds,
        speed: float = 0.04,
        turn_gain: float = 1.5,
        max_turn: float = 0.3,
        timeout: float = 10.0,
    ) -> None:
        self.thresholds = thresholds
        self.name = f"approach_sound:{self.band}"
        self.speed = speed
        self.turn_gain = turn_gain
        self.max_turn = max_turn  # gentle: turning makes a carried ball roll out
        self.timeout = timeout

    def _threshold(self) -> float:
        return self.thresholds.sound_db

    def begin(self, robot: Robot, obs: Observation) -> None:
        self.look(robot, LOOK_AHEAD)
        self._best = -math.inf  # loudest level heard since the last turn-around
        self._falling = 0.0  # s the level has been well below the best
        self._reverse = 0.0  # s of turning around still to do
        self.detail["threshold"] = self._threshold()

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        level: SoundLevel = getattr(obs, self.band)
        db = sound_level_db(level)
        self.detail["level"] = db
        if db >= self._threshold():
            return DONE
        # Front/back ambiguity: the level difference is ~0 with the source behind as well as
        # ahead. If the level keeps falling well below the best heard, turn around.
        self._best = max(self._best, db)
        self._falling = self._falling + CONTROL_PERIOD if db < self._best - 3.0 else 0.0
        if self._reverse > 0.0:
            self._reverse -= CONTROL_PERIOD
            robot.walk(0.0, self.max_turn)
            return None
        if self._falling >= 0.6:
            self._reverse, self._falling, self._best = math.pi / 2 / self.max_turn, 0.0, -math.inf
            return None
        d = level.direction
        forward = self.speed * clip(1.0 - 2.0 * abs(d), 0.2, 1.0)
        robot.walk(forward, clip(self.turn_gain * d, -self.max_turn, self.max_turn))
        return None
