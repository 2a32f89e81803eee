"""Explore (Fig. 3): turn in place until the ball is in view."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from brain.aibo.skills.common import (
    CONTROL_PERIOD,
    DONE,
    GAVE_UP,
    LOOK_AHEAD,
    LOOK_DOWN,
    Skill,
    point_head,
)
from protocols.errors import BadArgument

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation

__all__ = ["Explore"]


class Explore(Skill):
    """Turn in place clockwise until the ball is visible or two full turns are done (K2).

    The first turn looks ahead (the far floor), the second looks down at the floor right around
    the robot, where a ball that rolled out from between the fore limbs usually lies.
    """

    name = "explore"

    def __init__(self, turn_rate: float = 1.0, turns: float = 2.0, confirm: int = 2) -> None:
        """Turn at ``turn_rate`` rad/s for at most ``turns`` full turns; the ball counts as seen
        after ``confirm`` frames in a row.

        Raises :class:`~protocols.errors.BadArgument` if ``turn_rate`` or ``turns`` is not
        positive or ``confirm`` is below 1.
        """
        if not turn_rate > 0 or not turns > 0 or confirm < 1:
            raise BadArgument(f"Explore: turn_rate and turns must be > 0 and confirm >= 1, got "
                              f"turn_rate={turn_rate!r}, turns={turns!r}, confirm={confirm!r}")
        self.turn_rate = turn_rate
        self.turns = turns
        self.confirm = confirm
        self.timeout = 2.0 * math.pi * turns / turn_rate * 1.5 + 2.0

    def begin(self, robot: Robot, obs: Observation) -> None:
        self.look(robot, LOOK_AHEAD)
        self._seen = 0
        self._turned = 0.0
        self._near = False

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        self._seen = self._seen + 1 if obs.ball.visible else 0
        if self._seen >= self.confirm:
            self.detail["turned"] = self._turned
            return DONE
        full = 2.0 * math.pi * self.turns
        if self._turned >= full:
            self.detail["turned"] = self._turned
            return GAVE_UP
        if not self._near and self._turned >= full / 2:
            point_head(robot, LOOK_DOWN)  # the neck alone reaches it: tilt 0
            self._near = True
        # The turned angle is dead-reckoned from the rate the walk realises (no gyro on the ERS-7).
        _, realised = robot.walk(0.0, -self.turn_rate)
        self._turned += abs(realised) * CONTROL_PERIOD
        return None
