"""Approach Sound (Fig. 3) for the experimenter's whistle and claps, heard only now and then:
listen, turn toward the last clap, walk on; stop at the wall they stand behind."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from brain.aibo.skills.approach_sound import ApproachSound
from brain.aibo.skills.common import (
    CONTROL_PERIOD,
    DONE,
    LOOK_AHEAD,
    PROBE_PAN,
    TIMEOUT,
    SkillResult,
    Ticker,
)
from brain.aibo.state import sound_level_db

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation
    from brain.aibo.state import NearnessThresholds

__all__ = ["ApproachExperimenter"]


class ApproachExperimenter(ApproachSound):
    """Approach Sound for the experimenter, who is heard only now and then (K8).

    The experimenter claps and whistles at random, and calls the robot over (claps every few
    seconds) once the ball has been to the sound. The robot goes in legs: listen standing still
    (a still robot loses no carried ball), turn toward each clap (a right angle for one fully to
    one side), walk toward it for ``leg`` s, listen again. A clap straight ahead or straight
    behind reads the same level at both ears; the robot then turns its head to the left (the
    ears turn with it) and hears the next clap: louder on the left ear it came from behind, and
    the robot turns around; otherwise it was ahead. The nose IR seeing an obstacle close ahead
    with the last clap ahead is the wall the experimenter stands behind (a wall with the clap to
    one side is turned away from): a pat comes at once if the robot is near enough; if not, the
    next clap's side (a guess when it reads straight ahead) says which way to slide along the
    wall for ``slide`` s. It stops, arrived, when that slide ends, when nothing is heard for
    ``listen`` s at the wall, or when the whistle's level reaches the nearness threshold. It gives
    up (``timeout``) when nothing is heard for ``listen`` s elsewhere, or for only
    ``first_listen`` s when no clap was heard in the ``recall`` s before it began (nobody is
    calling: a sound that is not there cannot be approached), or after ``timeout`` s. A turn
    around or a slide can outlast one run; the next run starts afresh from the next clap.
    """

    band = "whistle"

    def __init__(
        self,
        thresholds: NearnessThresholds,
        speed: float = 0.04,
        turn_rate: float = 0.3,
        listen: float = 8.0,
        leg: float = 8.0,
        heard_db: float = -50.0,
        ahead: float = 0.12,
        behind: float = 0.2,
        burst: float = 1.5,
        obstacle: float = 0.13,
        timeout: float = 12.0,
        recall: float = 10.0,
        first_listen: float = 1.0,
        slide: float = 4.0,
    ) -> None:
        super().__init__(thresholds, speed=speed, timeout=timeout)
        self.turn_rate = turn_rate
        self.listen = listen
        self.recall = recall
        self.first_listen = first_listen
        self.slide = slide  # s walked along the wall toward the clap's side
        self._called = True  # a clap was heard lately (set by run() from the Ticker)
        self.leg = leg
        self.heard_db = heard_db
        self.ahead = ahead  # |ILD| below which a clap is straight ahead (or straight behind)
        self.behind = behind  # ILD above which a clap heard with the head turned left is behind
        self.burst = burst  # s after a clap during which more claps are the same burst
        self.obstacle = obstacle

    def _threshold(self) -> float:
        return self.thresholds.experimenter_db

    def run(self, ticker: Ticker) -> SkillResult:
        # begin() sees only the robot and an observation; whether anyone called lately is the
        # Ticker's to know.
        self._called = ticker.now - ticker.last_clap <= self.recall
        return super().run(ticker)

    def begin(self, robot: Robot, obs: Observation) -> None:
        super().begin(robot, obs)
        self._listen = self.listen if self._called else self.first_listen
        self._turn_left = 0.0  # rad still to turn toward the last clap
        self._walk_left = 0.0  # s still to walk toward it
        self._quiet = 0.0  # s listened without hearing anything
        self._hearing = False  # a clap is held now (act on its onset only)
        self._probing = False  # the head is turned left to tell ahead from behind
        self._at_wall = False  # stopped at the wall with the clap ahead, no pat yet
        self._sliding = False  # walking along that wall toward the clap's side
        self._last_cue = 0.0
        self._last_onset = -math.inf

    def _on_cue(self, robot: Robot, obs: Observation, cue: float) -> None:
        self.count("claps")
        self._quiet = 0.0
        self._listen = self.listen  # heard: listen for the next one as long as usual
        if self._probing:
            if not obs.joints.get("headPan", math.nan) >= PROBE_PAN - 0.2:
                return  # the head is still on its way (or unreported): this clap says nothing
            self._probing = False
            self.look(robot, LOOK_AHEAD)
            if cue >= self.behind:  # louder on the ear that now faces back: turn around
                self.count("behind")
                self._turn_left, self._walk_left, self._last_cue = math.pi, self.leg, 0.0
            else:
                self._walk_left, self._last_cue = self.leg, 0.0
            return
        if self._at_wall:  # at the wall, not patted: slide along it to the side the clap is on
            self.count("slides")
            self._at_wall, self._sliding = False, True
            self._turn_left = math.copysign(math.pi / 2, cue)
            self._walk_left, self._last_cue = self.slide, 0.0
            return
        self._last_cue = cue
        if abs(cue) >= self.ahead:  # to one side: turn toward it, then walk
            self._turn_left = math.copysign(min(abs(cue) / 0.35, 1.0) * math.pi / 2, cue)
            self._walk_left = self.leg
        elif self._walk_left > 0.0:
            self._walk_left = self.leg  # ahead: (still) walking toward it
        else:  # ahead or behind: turn the head (and the ears) left and hear the next clap
            self._probing = True
            robot.head(pan=PROBE_PAN, duration=None)

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        db = sound_level_db(obs.whistle)
        self.detail["level"] = db
        if db >= self._threshold():
            self._arrived = True
            return DONE
        if db >= self.heard_db:
            self._quiet = 0.0  # whistling: someone is there, but see below for the direction
        # Only claps give the direction: a whistle is narrow-band, and the room's echoes make its
        # level difference between the ears depend on where the robot stands (K8).
        if obs.clap and not self._hearing and elapsed - self._last_onset >= self.burst:
            self._last_onset = elapsed  # one turn per burst of claps
            self._on_cue(robot, obs, obs.clap_direction)
        self._hearing = bool(obs.clap)
        if abs(self._turn_left) >= 0.05:
            _, realised = robot.walk(0.0, math.copysign(self.turn_rate, self._turn_left))
            left = self._turn_left - realised * CONTROL_PERIOD
            self._turn_left = 0.0 if left * self._turn_left <= 0.0 else left
            if self._turn_left == 0.0:
                self._last_cue = 0.0  # turned toward it: the clap is ahead now
            return None
        if self._walk_left > 0.0:
            # The nose IR turns with the head: only with the head (back) straight ahead does it
            # see what the robot walks into.
            facing = abs(obs.joints.get("headPan", 0.0)) <= 0.2
            ahead = obs.distances.get("distanceNear", math.nan) if facing else math.nan
            if math.isfinite(ahead) and ahead <= self.obstacle:
                self.detail["obstacle"] = ahead
                if self._sliding:  # along the wall into a corner: as near as it gets
                    self._arrived = True
                    return DONE
                if abs(self._last_cue) < self.ahead:
                    # The wall they stand behind. A pat comes at once if the robot is near
                    # enough; if not, the next clap says which way along the wall they are.
                    self._at_wall, self._walk_left, self._quiet = True, 0.0, 0.0
                    return None
                # A wall, with the experimenter off to one side: turn along it toward them.
                self._turn_left = math.copysign(math.pi / 2, self._last_cue)
                self._last_cue = 0.0
                return None
            self._walk_left -= CONTROL_PERIOD
            self.count("walked", CONTROL_PERIOD)
            robot.walk(self.speed, 0.0)
            if self._walk_left <= 0.0 and self._sliding:
                self._arrived = True
                return DONE
            return None
        self._quiet += CONTROL_PERIOD
        if self._quiet >= self._listen:
            if self._at_wall:
                self._arrived = True
                return DONE
            return TIMEOUT
        robot.walk(0.0, 0.0)  # listen
        return None
