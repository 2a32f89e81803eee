"""The primitive options of Fig. 3 as closed-loop controllers on the Robot API.

Each skill runs one control step per robot work cycle (32 ms of ROBOT time) until it terminates,
times out, or the experimenter's pat interrupts it, and returns a :class:`SkillResult` for the
learner. Skills read only :class:`~aibo_driver.perception.perceiver.Observation` and send only Robot
commands, so they run unchanged on a real ERS-7 (real time) and on the lockstep emulator.

- Explore: turn in place clockwise until the ball is visible or two full turns are done.
- Approach Ball: walk quickly toward the ball, stop when its pink pixels exceed the nearness
  threshold (a parameter, hill-climbed by :mod:`brain.aibo.agent`).
- Capture Ball: creep toward the ball so that it ends up between the fore limbs, then look.
- Check Ball: angle the neck down and look for the ball between the fore limbs.
- Approach Sound (the speaker's tone): the inter-aural level difference sets the turning rate
  while walking forward; stop when the tone's level exceeds a nearness threshold (a parameter).
- Approach Sound for the experimenter's whistle: they whistle and clap only now and then, so
  this variant listens, turns toward the last cue, walks on, and also stops at an obstacle.

Numbers the paper does not give (speeds, gains, poses, time-outs) are AIBO_DECISIONS.md K1-K9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from brain.aibo.state import NearnessThresholds, ball_pixels, head_pitch, sound_level_db

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation, SoundLevel

__all__ = [
    "CONTROL_PERIOD",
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


#: One ERS-7 work cycle: the control period of every skill (robot seconds).
CONTROL_PERIOD = 0.032

# Outcomes a skill reports.
DONE = "done"  # its termination condition held
TIMEOUT = "timeout"
LOST = "lost"  # the ball it was going for went out of sight
GAVE_UP = "gave_up"  # Explore: two full turns without seeing the ball
BLOCKED = "blocked"  # Approach/Capture Ball: no progress toward the ball (a wall in the way)
INTERRUPTED = "interrupted"  # the experimenter's pat (they hold the robot and reset the room)

# Head pitch (neck + headTilt, radians, negative down) for each job (K1).
LOOK_AHEAD = -0.45  # the floor from ~0.2 m ahead of the nose to the far wall
LOOK_DOWN = -0.95  # the floor right around the fore limbs
BOTTOM_EDGE = 0.8  # a ball centred below this image y (+1 bottom) is cut off by the frame
BACKED_CLEAR = 0.5  # Approach Ball backs off until the ball is this far up the view (K3)
PITCH_MIN = -1.45  # tracking a ball right in front of the chest
CHECK_NECK, CHECK_TILT = -1.0, -0.25  # the fore limbs fill the view, in bright and dim light
SETTLE_TIMEOUT = 0.6  # robot s a skill waits at most for its head pose
PROBE_PAN = 1.5  # head turned left (rad): the ears then tell a clap ahead from one behind (K8)


@dataclass(frozen=True)
class SkillResult:
    """What one execution of a skill did, for the learner and the event log."""

    name: str
    start: float  # robot time (s)
    end: float
    outcome: str  # done | timeout | lost | gave_up | blocked | interrupted
    observation: Observation  # the last observation
    check: bool | None = None  # ball seen between the fore limbs (Check/Capture Ball), or None
    arrived: bool | None = None  # Approach Sound(experimenter): stopped because it got there
    patted: bool = False  # the experimenter's pat was felt while the skill ran
    detail: dict[str, float] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return self.end - self.start


class Ticker:
    """The skills' clock: one control step = one robot work cycle, then a fresh observation.

    In lockstep it advances the emulator by ``period`` (the runner's ``robot.advance(0.032)``);
    on a real-time robot it waits for the next sensor frame. It also counts the experimenter's
    pats (rising edges of ``back_pat``), so no skill can miss one, and keeps the robot time of the
    last clap heard (``last_clap``), whatever skill ran then.
    """

    def __init__(self, robot: Robot, period: float = CONTROL_PERIOD) -> None:
        if not period > 0:
            raise ValueError(f"control period must be > 0 s, got {period}")
        self.robot = robot
        self.period = period
        self.lockstep = bool(getattr(robot, "lockstep", False))
        self.steps = 0
        self.pats = 0
        self._patting = False
        self.last_clap = -math.inf  # robot time of the last clap heard (any skill running)
        self.last: Observation = robot.observe()
        self._note_pat(self.last)

    @property
    def now(self) -> float:
        """Robot time of the latest observation (s)."""
        return float(self.last.robot_time)

    def step(self) -> Observation:
        robot = self.robot
        if self.lockstep:
            robot.advance(self.period)
        else:
            robot.wait_sensors(timeout=max(1.0, 10 * self.period))
        # observe() hears the microphones through its own subscription; the Robot's public audio
        # queue has no other reader here, so keep it empty rather than let it overflow.
        for _ in robot.audio(timeout=0):
            pass
        obs = robot.observe()
        self.last = obs
        self.steps += 1
        self._note_pat(obs)
        return obs

    def wait(self, seconds: float) -> Observation:
        """Step for ``seconds`` of robot time (at least one step)."""
        end = self.now + seconds
        obs = self.step()
        while self.now < end - 1e-9:
            obs = self.step()
        return obs

    @property
    def patting(self) -> bool:
        return self._patting

    def _note_pat(self, obs: Observation) -> None:
        if obs.back_pat and not self._patting:
            self.pats += 1
        self._patting = bool(obs.back_pat)
        if obs.clap:
            self.last_clap = float(obs.robot_time)


class Skill:
    """A primitive option: :meth:`begin`, then :meth:`control` once per step until it returns an
    outcome, the time-out passes or a pat interrupts; then :meth:`end` (stop walking).

    Subclasses keep per-run state in attributes set by :meth:`begin`.
    """

    name = "skill"
    timeout = 10.0

    def run(self, ticker: Ticker) -> SkillResult:
        robot = ticker.robot
        start = ticker.now
        pats = ticker.pats
        self._check: bool | None = None
        self._arrived: bool | None = None
        self.detail: dict[str, float] = {}
        self._settle: float | None = None
        self.begin(robot, ticker.last)
        outcome = None
        settling = self._settle is not None
        while outcome is None:
            obs = ticker.step()
            if ticker.pats > pats:
                outcome = INTERRUPTED
            elif ticker.now - start >= self.timeout:
                outcome = TIMEOUT
            elif settling:
                # What the camera sees while the head swings to its pose is not what the skill
                # means to look at (a ball still seen from the check pose, say): wait for it.
                settling = (abs(_pitch(obs) - self._settle) > 0.1
                            and ticker.now - start < SETTLE_TIMEOUT)
            else:
                outcome = self.control(robot, obs, ticker.now - start)
        robot.stop()
        outcome = self.end(ticker, outcome)
        return SkillResult(
            name=self.name,
            start=start,
            end=ticker.now,
            outcome=outcome,
            observation=ticker.last,
            check=self._check,
            arrived=self._arrived,
            patted=ticker.pats > pats,
            detail=dict(self.detail),
        )

    def begin(self, robot: Robot, obs: Observation) -> None:
        """Set the head and per-run state; :meth:`look` to wait for the head's pose."""

    def look(self, robot: Robot, pitch: float) -> None:
        """Point the head straight ahead at ``pitch`` (rad). Called from :meth:`begin`, it also
        holds off control until the head is there (at most SETTLE_TIMEOUT); later it only moves
        the head."""
        neck = max(pitch, CHECK_NECK)
        robot.head(pan=0.0, neck=neck, tilt=pitch - neck, duration=None)
        self._settle = pitch

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        """One control step; return an outcome to terminate."""
        raise NotImplementedError

    def end(self, ticker: Ticker, outcome: str) -> str:
        """After the robot stopped: a final look if needed; returns the (final) outcome."""
        return outcome


# ---------------------------------------------------------------------------- helpers


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _pitch(obs: Observation) -> float:
    """The head's pitch (rad); LOOK_AHEAD before the joints are reported."""
    p = head_pitch(obs)
    return p if math.isfinite(p) else LOOK_AHEAD


class _Progress:
    """Tells when a measure of closeness (the ball's pink pixels) has not improved by
    ``margin`` (relative) for ``patience`` robot seconds."""

    def __init__(self, patience: float, margin: float = 0.05, grace: float = 0.0) -> None:
        self.patience = patience
        self.margin = margin
        self._grace = grace  # s during which the view is still being framed: no verdict
        self._best = -math.inf
        self._since = 0.0

    def stalled(self, value: float) -> bool:
        if self._grace > 0.0:
            self._grace -= CONTROL_PERIOD
            self._best, self._since = value, 0.0
            return False
        if value > self._best + self.margin * abs(self._best):
            self._best, self._since = value, 0.0
            return False
        self._since += CONTROL_PERIOD
        return self._since >= self.patience


class _HeadTracker:
    """Keeps the ball vertically centred by pitching the head (neck first, then headTilt), so
    that its pink pixel count grows steadily as the robot closes in."""

    def __init__(self, robot: Robot, pitch: float, gain: float = 0.6) -> None:
        self.robot = robot
        self.gain = gain
        self.pitch = pitch
        self._sent = math.nan
        self.point(pitch)

    def point(self, pitch: float) -> None:
        self.pitch = _clip(pitch, PITCH_MIN, 0.0)
        if abs(self.pitch - self._sent) < 0.02:
            return  # avoid flooding the link with unchanged targets
        neck = max(self.pitch, CHECK_NECK)
        self.robot.head(pan=0.0, neck=neck, tilt=self.pitch - neck, duration=None)
        self._sent = self.pitch

    def track(self, obs: Observation, target_y: float = 0.1) -> None:
        if obs.ball.visible and math.isfinite(obs.ball.y):
            # image y grows downward; a ball low in the image needs the head further down
            self.point(self.pitch - self.gain * (obs.ball.y - target_y) * CONTROL_PERIOD * 4)


# ---------------------------------------------------------------------------- the skills


class Explore(Skill):
    """Turn in place clockwise until the ball is visible or two full turns are done (K2).

    The first turn looks ahead (the far floor), the second looks down at the floor right around
    the robot, where a ball that rolled out from between the fore limbs usually lies.
    """

    name = "explore"

    def __init__(self, turn_rate: float = 1.0, turns: float = 2.0, confirm: int = 2) -> None:
        if not turn_rate > 0 or not turns > 0 or confirm < 1:
            raise ValueError("turn_rate and turns must be > 0, confirm >= 1")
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
            robot.head(pan=0.0, neck=LOOK_DOWN, tilt=0.0, duration=None)
            self._near = True
        # The turned angle is dead-reckoned from the rate the walk realises (no gyro on the ERS-7).
        _, realised = robot.walk(0.0, -self.turn_rate)
        self._turned += abs(realised) * CONTROL_PERIOD
        return None


class ApproachBall(Skill):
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
        self.thresholds = thresholds
        self.speed = speed
        self.turn_gain = turn_gain
        self.lost_after = lost_after
        self.stall = stall
        self.timeout = timeout
        self.back = back
        self.back_speed = back_speed

    def begin(self, robot: Robot, obs: Observation) -> None:
        # Seen with the head lower than the look-ahead pose (Explore's second turn, a Capture
        # Ball that lost it), the ball may be too close for the look-ahead view: back off,
        # turning toward it, until it is half-way up that view (K3). The first look-ahead frame
        # decides the same for a ball cut off by the view's bottom edge.
        low = obs.ball.visible and _pitch(obs) < LOOK_AHEAD - 0.1
        self._backing = self.back if low else 0.0
        self._back_turn = _clip(-self.turn_gain * obs.ball.x, -0.5, 0.5) if low else 0.0
        self._first = True
        self.look(robot, LOOK_AHEAD)
        self._unseen = 0.0
        self._progress = _Progress(self.stall)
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
                self._back_turn = _clip(-self.turn_gain * obs.ball.x, -0.5, 0.5)
            self._backing -= CONTROL_PERIOD
            self.detail["backed"] = self.detail.get("backed", 0.0) + CONTROL_PERIOD
            robot.walk(-self.back_speed, self._back_turn)
            return None
        self._backing = 0.0  # in view: approach as usual from here
        if self._progress.stalled(pixels):
            return BLOCKED  # walking, but the ball grows no bigger: a wall or the speaker box
        if not obs.ball.visible:
            self._unseen += CONTROL_PERIOD
            if self._unseen >= self.lost_after:
                return LOST
            robot.walk(0.0, 0.0)
            return None
        self._unseen = 0.0
        x = obs.ball.x
        # Full speed when the ball is ahead, slower while it is off to one side.
        forward = self.speed * _clip(1.0 - 1.5 * abs(x), 0.0, 1.0)
        robot.walk(forward, _clip(-self.turn_gain * x, -1.5, 1.5))
        return None


class CaptureBall(Skill):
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
        self.speed = speed
        self.turn_gain = turn_gain
        self.push = push
        self.back = back
        self.stall = stall
        self.lost_after = lost_after
        self.timeout = timeout
        self._look = CheckBall()

    def begin(self, robot: Robot, obs: Observation) -> None:
        # Not in view: it may be right in front, below the look-ahead view.
        self._head = _HeadTracker(robot, _pitch(obs) if obs.ball.visible else LOOK_DOWN)
        self._unseen = 0.0
        self._pushed = 0.0
        self._close = False
        # Seen from a look down, the ball is already at the chest but not between the fore
        # limbs (or the last look would have said so): step back first to come at it centred.
        self._backing = self.back if obs.ball.visible and _pitch(obs) <= LOOK_DOWN else 0.0
        # The head starts wherever the last skill left it: give tracking a second to frame.
        self._progress = _Progress(self.stall, margin=0.02, grace=1.0)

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
            self._unseen += CONTROL_PERIOD
            if self._unseen >= self.lost_after:
                return LOST
            robot.walk(0.0, 0.0)
            return None
        self._unseen = 0.0
        self._head.track(obs, target_y=0.3)
        # Closing in, the tracked ball keeps growing; if it stops, the ball is out of reach
        # (against a wall, in the speaker's corner).
        if self._progress.stalled(ball_pixels(obs)):
            return BLOCKED
        x = obs.ball.x
        self._close = self._head.pitch <= CHECK_NECK + 0.05 and abs(x) < 0.25
        robot.walk(self.speed * _clip(1.0 - 2.0 * abs(x), 0.0, 1.0),
                   _clip(-self.turn_gain * x, -0.5, 0.5))
        return None

    def end(self, ticker: Ticker, outcome: str) -> str:
        if outcome != INTERRUPTED:
            self._check = self._look.look(ticker)
        return outcome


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
        forward = self.speed * _clip(1.0 - 2.0 * abs(d), 0.2, 1.0)
        robot.walk(forward, _clip(self.turn_gain * d, -self.max_turn, self.max_turn))
        return None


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
        self.detail["claps"] = self.detail.get("claps", 0.0) + 1.0
        self._quiet = 0.0
        self._listen = self.listen  # heard: listen for the next one as long as usual
        if self._probing:
            if not obs.joints.get("headPan", math.nan) >= PROBE_PAN - 0.2:
                return  # the head is still on its way (or unreported): this clap says nothing
            self._probing = False
            self.look(robot, LOOK_AHEAD)
            if cue >= self.behind:  # louder on the ear that now faces back: turn around
                self.detail["behind"] = self.detail.get("behind", 0.0) + 1.0
                self._turn_left, self._walk_left, self._last_cue = math.pi, self.leg, 0.0
            else:
                self._walk_left, self._last_cue = self.leg, 0.0
            return
        if self._at_wall:  # at the wall, not patted: slide along it to the side the clap is on
            self.detail["slides"] = self.detail.get("slides", 0.0) + 1.0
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
            self.detail["walked"] = self.detail.get("walked", 0.0) + CONTROL_PERIOD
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
