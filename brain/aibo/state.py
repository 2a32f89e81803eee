"""The play room's abstract state (Soni & Singh, Fig. 4): ball status x destination.

The learner sees 6 x 5 = 30 states, each a plain ``(ball_status, destination)`` tuple of strings
(so they hash, save to JSON and load back equal). A :class:`StateTracker` turns what the robot
observed at the end of each primitive option into the next abstract state and names the salient
events (bold in Fig. 4) of that transition:

- ``acquire_ball``: the ball status became ``captured_first_time``;
- ``arrive_at_sound``: the destination became ``near_sound_first_time``;
- ``arrive_at_sound_with_ball``: the destination became ``ball_taken_to_sound``.

The tracker has memory, because the paper's statuses do: "captured" holds only while the robot
checked the ball recently (after ``check_timeout`` robot seconds without a check it decays to
``capture_unsure``), and the "first time" values mark transitions. Decisions the paper leaves open
are listed in AIBO_DECISIONS.md (S1-S8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from aibo_driver.perception.perceiver import Observation, SoundLevel
from protocols.errors import BadArgument

__all__ = [
    "ALL_STATES",
    "BALL_STATUSES",
    "DESTINATIONS",
    "EVENTS",
    "NearnessThresholds",
    "State",
    "StateTracker",
    "Transition",
    "ball_pixels",
    "head_pitch",
    "sound_level_db",
]

LOST, VISIBLE, NEAR = "lost", "visible", "near"
CAPTURED_FIRST_TIME, CAPTURED, CAPTURE_UNSURE = "captured_first_time", "captured", "capture_unsure"
BALL_STATUSES: tuple[str, ...] = (
    LOST, VISIBLE, NEAR, CAPTURED_FIRST_TIME, CAPTURED, CAPTURE_UNSURE,
)

NO_DESTINATION = "near_no_destination"
SOUND_FIRST_TIME = "near_sound_first_time"
NEAR_SOUND = "near_sound"
NEAR_EXPERIMENTER = "near_experimenter"
BALL_TO_SOUND = "ball_taken_to_sound"
DESTINATIONS: tuple[str, ...] = (
    NO_DESTINATION, SOUND_FIRST_TIME, NEAR_SOUND, NEAR_EXPERIMENTER, BALL_TO_SOUND,
)

ACQUIRE_BALL = "acquire_ball"
ARRIVE_AT_SOUND = "arrive_at_sound"
ARRIVE_WITH_BALL = "arrive_at_sound_with_ball"
#: The salient events of experiment 2, simplest first.
EVENTS: tuple[str, ...] = (ACQUIRE_BALL, ARRIVE_AT_SOUND, ARRIVE_WITH_BALL)

State = tuple[str, str]
ALL_STATES: tuple[State, ...] = tuple((b, d) for b in BALL_STATUSES for d in DESTINATIONS)

_HELD = frozenset({CAPTURED_FIRST_TIME, CAPTURED, CAPTURE_UNSURE})  # the ball may be held
_KNOWN_HELD = frozenset({CAPTURED_FIRST_TIME, CAPTURED})  # ...and checked recently
_AT_SOUND = frozenset({SOUND_FIRST_TIME, NEAR_SOUND, BALL_TO_SOUND})


#: dB below the Approach Sound threshold at which a robot near the sound stops being near (S6).
SOUND_HYSTERESIS = 3.0

#: With the head pitched up to here or higher (neck + headTilt, rad), a ball held between the
#: fore limbs is below the camera's view (its lower edge is then ~62 degrees below horizontal).
HEAD_UP_PITCH = -0.7


def head_pitch(obs: Observation) -> float:
    """How far the head looks down: neck + headTilt (rad, negative down); NaN before the joints
    were reported."""
    return obs.joints.get("neck", math.nan) + obs.joints.get("headTilt", math.nan)


def sound_level_db(level: SoundLevel) -> float:
    """The louder ear's level of one band (dB re full scale); -inf before any sound arrived."""
    values = [v for v in (level.left_db, level.right_db) if not math.isnan(v)]
    return max(values) if values else -math.inf


def ball_pixels(obs: Observation) -> float:
    """Pink pixels in 208x160 units (the paper's Fig. 8 unit x 16), 0 when no ball is seen."""
    return float(obs.ball.pink_pixels_208) if obs.ball.visible else 0.0


@dataclass
class NearnessThresholds:
    """What "near" means, shared by the skills (their termination) and the state abstraction.

    Mutable on purpose: the hill-climbers move ``ball_pixels`` and ``sound_db`` between decisions
    and every reader sees the new value at once. Raises :class:`~protocols.errors.BadArgument` if
    ``ball_pixels`` is not positive or a dB level is not finite.
    """

    ball_pixels: float = 4000.0  # Approach Ball stops at this many pink pixels (208x160): A9
    sound_db: float = -22.0  # Approach Sound(tone) stops at this tone level (dB FS, louder ear)
    # Approach Sound(whistle) stops at this whistle level. The experimenter whistles from 1.6 m up,
    # so the level hardly grows across the room: by default only the IR stop applies (S7).
    experimenter_db: float = -20.0

    def __post_init__(self) -> None:
        if not self.ball_pixels > 0:
            raise BadArgument(f"ball_pixels must be > 0, got {self.ball_pixels}")
        for name in ("sound_db", "experimenter_db"):
            if not math.isfinite(getattr(self, name)):
                raise BadArgument(f"{name} must be a finite dB level, got {getattr(self, name)}")


@dataclass(frozen=True)
class Transition:
    """One step of the abstraction: the new state and the salient events that led into it."""

    state: State
    events: frozenset[str]
    robot_time: float


@dataclass
class StateTracker:
    """Builds the abstract state from the Observation at the end of each primitive option.

    In :meth:`update`, ``check`` is the verdict of a skill that looked between the fore limbs
    (Check Ball, Capture Ball): True = the ball is there, False = it is not, None = nobody looked;
    ``at_experimenter`` is True when Approach Sound(experimenter) stopped because it got there.
    Raises :class:`~protocols.errors.BadArgument` if ``check_timeout`` or ``trip_timeout`` is not
    positive.
    """

    thresholds: NearnessThresholds = field(default_factory=NearnessThresholds)
    check_timeout: float = 10.0  # robot s without a check after which "captured" is unsure
    trip_timeout: float = 180.0  # robot s after the sound leg without a pat: the trip failed (S5)
    ball: str = LOST
    destination: str = NO_DESTINATION
    last_check: float = -math.inf  # robot time the ball was last seen between the fore limbs
    sound_done: bool = False  # the ball was taken to the sound since the last reset (S5)
    sound_done_at: float = -math.inf  # robot time it was
    _near_sound: bool = field(default=False, repr=False)  # the last update found it near (S6)

    def __post_init__(self) -> None:
        if not self.check_timeout > 0:
            raise BadArgument(f"check_timeout must be > 0 s, got {self.check_timeout}")
        if not self.trip_timeout > 0:
            raise BadArgument(f"trip_timeout must be > 0 s, got {self.trip_timeout}")

    @property
    def state(self) -> State:
        return (self.ball, self.destination)

    def reset(self, obs: Observation) -> Transition:
        """The experimenter picked the robot up and reset the room: forget the ball and the trip."""
        self.ball = self._vision(obs)
        self.destination = NO_DESTINATION
        self.last_check = -math.inf
        self.sound_done = False
        self.sound_done_at = -math.inf
        self._near_sound = False
        return Transition(self.state, frozenset(), float(obs.robot_time))

    def update(
        self, obs: Observation, check: bool | None = None, at_experimenter: bool | None = None
    ) -> Transition:
        """Advance the abstraction with the observation at the end of a skill (S1-S7)."""
        now = float(obs.robot_time)
        if self.sound_done and now - self.sound_done_at > self.trip_timeout:
            # No pat long after the sound leg: the experimenter did not see it done (or the trip
            # failed); start the task over rather than wait for a pat that cannot come (S5).
            self.sound_done = False
        was_done = self.sound_done
        self.ball = self._ball_status(obs, check, now)
        self.destination = self._destination(obs, bool(at_experimenter), now)
        events = set()
        if self.ball == CAPTURED_FIRST_TIME:
            events.add(ACQUIRE_BALL)
        if self.destination == SOUND_FIRST_TIME:
            events.add(ARRIVE_AT_SOUND)
        if self.sound_done and not was_done:
            events.add(ARRIVE_WITH_BALL)
        return Transition(self.state, frozenset(events), now)

    # -- internals ------------------------------------------------------------------------------

    def _vision(self, obs: Observation) -> str:
        pixels = ball_pixels(obs)
        if pixels <= 0.0:
            return LOST
        return NEAR if pixels >= self.thresholds.ball_pixels else VISIBLE

    def _ball_status(self, obs: Observation, check: bool | None, now: float) -> str:
        prev = self.ball
        if check is True:
            self.last_check = now
            return CAPTURED if prev in _HELD else CAPTURED_FIRST_TIME
        if check is False:
            self.last_check = -math.inf
            # The look went to the fore limbs, not ahead: it says where the ball is not. A ball
            # seen before the look keeps its status unless the camera sees it now (S2).
            if prev in _HELD or obs.ball.visible:
                return self._vision(obs)
            return prev
        if prev not in _HELD:
            return self._vision(obs)
        # Unchecked but believed held. A ball seen ahead with the head up is not between the fore
        # limbs (a captured ball is out of view unless the head looks down): S3.
        if obs.ball.visible and head_pitch(obs) >= HEAD_UP_PITCH:
            self.last_check = -math.inf
            return self._vision(obs)
        return CAPTURED if now - self.last_check <= self.check_timeout else CAPTURE_UNSURE

    def _destination(self, obs: Observation, at_experimenter: bool, now: float) -> str:
        t = self.thresholds
        if at_experimenter or sound_level_db(obs.whistle) >= t.experimenter_db:
            return NEAR_EXPERIMENTER
        # Near once the level reaches the threshold; still near until it falls SOUND_HYSTERESIS
        # below it (turning in place changes the louder ear's level by a few dB): S6.
        level = sound_level_db(obs.tone)
        margin = SOUND_HYSTERESIS if self._near_sound else 0.0
        near_sound = self._near_sound = level >= t.sound_db - margin
        # The sound leg needs the threshold itself: the margin only keeps "near" from flickering.
        if level >= t.sound_db and self.ball in _KNOWN_HELD and not self.sound_done:
            self.sound_done, self.sound_done_at = True, now
        # The sound leg, once done, is remembered until the experimenter resets the room (they
        # do not undo it when the ball is lost on the way), so the last leg has states of its
        # own: S5.
        if self.sound_done:
            return BALL_TO_SOUND
        if near_sound:
            return NEAR_SOUND if self.destination in _AT_SOUND else SOUND_FIRST_TIME
        return NO_DESTINATION
