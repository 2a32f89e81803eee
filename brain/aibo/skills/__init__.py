"""The primitive options of Fig. 3 as closed-loop controllers on the Robot API, one module each.

- Explore (``explore``): turn in place clockwise until the ball is visible or two full turns are
  done.
- Approach Ball (``approach_ball``): walk quickly toward the ball, stop when its pink pixels
  exceed the nearness threshold (a parameter, hill-climbed by :mod:`brain.aibo.agent`).
- Capture Ball (``capture_ball``): creep toward the ball so that it ends up between the fore
  limbs, then look.
- Check Ball (``check_ball``): angle the neck down and look for the ball between the fore limbs.
- Approach Sound for the speaker's tone (``approach_sound``): the inter-aural level difference
  sets the turning rate while walking forward; stop when the tone's level exceeds a nearness
  threshold (a parameter).
- Approach Sound for the experimenter's whistle (``approach_experimenter``): they whistle and clap
  only now and then, so this variant listens, turns toward the last cue, walks on, and also stops
  at an obstacle.

What they share (the control clock :class:`Ticker`, the outcomes, the head poses, the base class
:class:`Skill` and the controllers' helpers) is ``common``. Numbers the paper does not give
(speeds, gains, poses, time-outs) are AIBO_DECISIONS.md K1-K9.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from brain.aibo.skills.approach_ball import ApproachBall
from brain.aibo.skills.approach_experimenter import ApproachExperimenter
from brain.aibo.skills.approach_sound import ApproachSound
from brain.aibo.skills.capture_ball import CaptureBall
from brain.aibo.skills.check_ball import CheckBall
from brain.aibo.skills.common import (
    BLOCKED,
    BOTTOM_EDGE,
    CONTROL_PERIOD,
    DONE,
    GAVE_UP,
    INTERRUPTED,
    LOOK_AHEAD,
    LOOK_DOWN,
    LOST,
    TIMEOUT,
    Skill,
    SkillResult,
    Ticker,
)
from brain.aibo.skills.explore import Explore

if TYPE_CHECKING:
    from brain.aibo.state import NearnessThresholds

__all__ = [
    "BLOCKED",
    "BOTTOM_EDGE",
    "CONTROL_PERIOD",
    "DONE",
    "GAVE_UP",
    "INTERRUPTED",
    "LOOK_AHEAD",
    "LOOK_DOWN",
    "LOST",
    "TIMEOUT",
    "ApproachBall",
    "ApproachExperimenter",
    "ApproachSound",
    "CaptureBall",
    "CheckBall",
    "Explore",
    "Skill",
    "SkillResult",
    "Ticker",
    "make_skills",
]


def make_skills(thresholds: NearnessThresholds) -> dict[str, Skill]:
    """The primitive options of Fig. 3, keyed by the action labels the learner uses."""
    skills: list[Skill] = [
        Explore(),
        ApproachBall(thresholds),
        CaptureBall(),
        CheckBall(),
        ApproachSound(thresholds),
        ApproachExperimenter(thresholds),
    ]
    return {s.name: s for s in skills}
