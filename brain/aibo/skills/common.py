"""What the primitive options of Fig. 3 share: the control clock, the outcomes, the head poses,
the base class and the helpers their controllers use.

Each skill runs one control step per robot work cycle (32 ms of ROBOT time) until it terminates,
times out, or the experimenter's pat interrupts it, and returns a :class:`SkillResult` for the
learner. Skills read only :class:`~aibo_driver.perception.perceiver.Observation` and send only Robot
commands, so they run unchanged on a real ERS-7 (real time) and on the lockstep emulator.
Numbers the paper does not give (speeds, gains, poses, time-outs) are AIBO_DECISIONS.md K1-K9.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from brain.aibo.state import head_pitch
from protocols.errors import BadArgument

if TYPE_CHECKING:
    from aibo_driver import Robot
    from aibo_driver.perception.perceiver import Observation

__all__ = [
    "BACKED_CLEAR",
    "BLOCKED",
    "BOTTOM_EDGE",
    "CHECK_NECK",
    "CHECK_TILT",
    "CONTROL_PERIOD",
    "DONE",
    "GAVE_UP",
    "INTERRUPTED",
    "LOOK_AHEAD",
    "LOOK_DOWN",
    "LOST",
    "PITCH_MIN",
    "PROBE_PAN",
    "SETTLE_TIMEOUT",
    "TIMEOUT",
    "BallSkill",
    "HeadTracker",
    "Progress",
    "Skill",
    "SkillResult",
    "Ticker",
    "clip",
    "point_head",
    "view_pitch",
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
        """Raises :class:`~protocols.errors.BadArgument` if ``period`` is not positive."""
        if not period > 0:
            raise BadArgument(f"Ticker: the control period must be > 0 s, got {period!r}; "
                              f"the ERS-7's is {CONTROL_PERIOD} s")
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
                settling = (abs(view_pitch(obs) - self._settle) > 0.1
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
        point_head(robot, pitch)
        self._settle = pitch

    def control(self, robot: Robot, obs: Observation, elapsed: float) -> str | None:
        """One control step; return an outcome to terminate."""
        raise NotImplementedError

    def end(self, ticker: Ticker, outcome: str) -> str:
        """After the robot stopped: a final look if needed; returns the (final) outcome."""
        return outcome

    def count(self, key: str, amount: float = 1.0) -> None:
        """Add ``amount`` to the run's ``detail[key]`` (0 when not yet there)."""
        self.detail[key] = self.detail.get(key, 0.0) + amount


class BallSkill(Skill):
    """A skill that walks toward the ball in view (Approach Ball, Capture Ball): it steers toward
    it, stands still while it is out of sight and gives up (LOST) after ``lost_after`` s of that.
    """

    def __init__(self, speed: float, turn_gain: float, back: float, lost_after: float,
                 stall: float, timeout: float) -> None:
        self.speed = speed
        self.turn_gain = turn_gain
        self.back = back  # s of backing off before an approach from too close
        self.lost_after = lost_after
        self.stall = stall  # s without progress toward the ball that mean it is blocked
        self.timeout = timeout

    def begin(self, robot: Robot, obs: Observation) -> None:
        """Subclasses call this first: the ball has not been out of sight yet."""
        self._unseen = 0.0

    def steer(self, x: float, limit: float) -> float:
        """The turn rate (rad/s, within ``limit``) toward a ball at image x ``x`` (+1 right)."""
        return clip(-self.turn_gain * x, -limit, limit)

    def out_of_sight(self, robot: Robot) -> str | None:
        """One step with the ball out of sight: stand still; LOST once that lasted ``lost_after``
        s (the ball's next sighting resets the count: :meth:`in_sight`)."""
        self._unseen += CONTROL_PERIOD
        if self._unseen >= self.lost_after:
            return LOST
        robot.walk(0.0, 0.0)
        return None

    def in_sight(self) -> None:
        """The ball is in view this step."""
        self._unseen = 0.0


# ---------------------------------------------------------------------------- helpers


def point_head(robot: Robot, pitch: float) -> None:
    """Point the head straight ahead at ``pitch`` (rad): the neck first, down to CHECK_NECK,
    then headTilt for the rest."""
    neck = max(pitch, CHECK_NECK)
    robot.head(pan=0.0, neck=neck, tilt=pitch - neck, duration=None)


def clip(x: float, lo: float, hi: float) -> float:
    """``x`` limited to [``lo``, ``hi``]."""
    return lo if x < lo else hi if x > hi else x


def view_pitch(obs: Observation) -> float:
    """The head's pitch (rad); LOOK_AHEAD before the joints are reported."""
    p = head_pitch(obs)
    return p if math.isfinite(p) else LOOK_AHEAD


class Progress:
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


class HeadTracker:
    """Keeps the ball vertically centred by pitching the head (neck first, then headTilt), so
    that its pink pixel count grows steadily as the robot closes in."""

    def __init__(self, robot: Robot, pitch: float, gain: float = 0.6) -> None:
        self.robot = robot
        self.gain = gain
        self.pitch = pitch
        self._sent = math.nan
        self.point(pitch)

    def point(self, pitch: float) -> None:
        self.pitch = clip(pitch, PITCH_MIN, 0.0)
        if abs(self.pitch - self._sent) < 0.02:
            return  # avoid flooding the link with unchanged targets
        point_head(self.robot, self.pitch)
        self._sent = self.pitch

    def track(self, obs: Observation, target_y: float = 0.1) -> None:
        if obs.ball.visible and math.isfinite(obs.ball.y):
            # image y grows downward; a ball low in the image needs the head further down
            self.point(self.pitch - self.gain * (obs.ball.y - target_y) * CONTROL_PERIOD * 4)
