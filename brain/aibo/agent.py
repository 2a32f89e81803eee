"""The Aibo agent loop: IMRL over the primitive options of Fig. 3, on any Robot, in robot time.

One decision = the IMRL agent (:class:`brain.core.imrl.IMRLAgent`) picks a primitive option (when a
learned option is executing, that option picks it), the skill runs on the robot until it
terminates, the abstract state of Fig. 4 is computed (:mod:`brain.aibo.state`) and the agent learns
from the transition: extrinsic reward 1 for the experimenter's pat (the episode ends there, and the
experimenter resets the room), salient events from the state abstraction. In parallel two
hill-climbers (:class:`brain.core.hillclimb.HillClimber`) tune Approach Ball's and Approach Sound's
nearness thresholds (see :class:`BallTuner` and :class:`SoundTuner`).

Everything the run does is reported as plain dict records to a ``sink`` (the experiment runner
writes them as JSONL) and summarised in :class:`RunRecord`.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from brain.aibo.skills import BLOCKED, DONE, INTERRUPTED, Skill, SkillResult, Ticker, make_skills
from brain.aibo.state import (
    ARRIVE_WITH_BALL,
    BALL_TO_SOUND,
    CAPTURE_UNSURE,
    CAPTURED,
    CAPTURED_FIRST_TIME,
    EVENTS,
    LOST,
    NEAR,
    VISIBLE,
    NearnessThresholds,
    StateTracker,
    Transition,
)
from brain.core.hillclimb import HillClimber
from brain.core.imrl import IMRLAgent, IMRLParams, OptionCreated, SalientEvent
from brain.core.options import SkillKB
from protocols.errors import BadArgument, WrongState, WrongType

if TYPE_CHECKING:
    from aibo_driver import Robot

__all__ = [
    "ACTIONS",
    "DESTINATION_EXCLUDED",
    "PRIMITIVE_INITIATION",
    "AiboAgent",
    "AiboConfig",
    "BallTuner",
    "OptionExecution",
    "PlayroomSkills",
    "RunRecord",
    "SoundTuner",
    "primitive_available",
]

log = logging.getLogger(__name__)

#: The primitive options, in the order the learner numbers them (fixed: saved options use it).
ACTIONS: tuple[str, ...] = (
    "explore",
    "approach_ball",
    "capture_ball",
    "check_ball",
    "approach_sound:tone",
    "approach_sound:whistle",
)

Sink = Callable[[dict[str, Any]], None]

#: Initiation sets of the primitive options (Fig. 1: every option has one), by ball status: the
#: skills need a ball to look for, approach or capture, and Check Ball one that may be held
#: (AIBO_DECISIONS.md A2).
PRIMITIVE_INITIATION: dict[str, frozenset[str]] = {
    "explore": frozenset({LOST}),
    "approach_ball": frozenset({VISIBLE}),
    "capture_ball": frozenset({NEAR}),
    "check_ball": frozenset({CAPTURED_FIRST_TIME, CAPTURED, CAPTURE_UNSURE}),
}
#: ...and by destination: once the ball was taken to the sound the destination no longer tells
#: whether the robot is near the speaker (S5), so Approach Sound(tone) has nothing to reach.
DESTINATION_EXCLUDED: dict[str, frozenset[str]] = {
    "approach_sound:tone": frozenset({BALL_TO_SOUND}),
}


def primitive_available(action: str, state: tuple[str, str]) -> bool:
    """Whether a primitive option may start in this Fig. 4 state (A2)."""
    ball, destination = state
    return (ball in PRIMITIVE_INITIATION.get(action, (ball,))
            and destination not in DESTINATION_EXCLUDED.get(action, ()))


class PlayroomSkills(SkillKB):
    """The skill KB with the primitive options' initiation sets applied to the behaviour's
    choices (learned options' own policies still see every primitive)."""

    def available(self, s: Any, owner: Any = None) -> list[int]:
        choices = super().available(s, owner)
        if owner is not None or not isinstance(s, tuple) or len(s) != 2:
            return choices
        n = self.n_actions
        return [c for c in choices if c >= n or primitive_available(self.actions[c], s)]


@dataclass(frozen=True)
class AiboConfig:
    """Everything that shapes one run besides the robot and the seed (AIBO_DECISIONS.md A1-A10)."""

    imrl: IMRLParams = field(default_factory=lambda: IMRLParams(
        alpha=0.3, alpha_model=0.5, gamma=0.95, epsilon=0.05, tau=1.0, max_option_steps=10,
        normalise_prediction=True, option_reward="model",  # A5, A10
        salient_events=frozenset(EVENTS)))
    thresholds: NearnessThresholds = field(default_factory=NearnessThresholds)
    check_timeout: float = 10.0  # robot s after a check before "captured" becomes unsure
    # Reward -(decision_cost + time_cost * robot seconds) per decision: A3.
    decision_cost: float = 0.01
    time_cost: float = 0.001
    tune_ball: bool = True
    tune_sound: bool = True
    ball_step: float = 1000.0  # hill-climbing step of the Approach Ball threshold (pixels)
    ball_bounds: tuple[float, float] = (500.0, 12000.0)
    sound_step: float = 2.0  # dB
    sound_bounds: tuple[float, float] = (-40.0, -12.0)
    trip_limit: float = 180.0  # robot s a ball-to-sound-to-experimenter trip may take
    ball_trials: int = 1  # hill-climbing trials per candidate threshold (H1: acquisitions are few)
    sound_trials: int = 2
    pat_wait: float = 3.0  # robot s to wait for the experimenter to finish patting


class BallTuner:
    """Hill-climbs Approach Ball's threshold: stop as close to the ball as possible without
    losing it (the paper's design; that is what speeds acquisition up).

    A trial starts when Approach Ball starts with the proposed threshold and ends with the
    Capture Ball that directly follows it. Cost: -threshold when the ball ended up between the
    fore limbs, +threshold when the approach or the capture lost it, so any kept ball beats any
    lost one, a higher kept threshold beats a lower one and a lower lost one beats a higher
    (AIBO_DECISIONS.md H1). Any other skill in between voids the trial.
    """

    def __init__(self, climber: HillClimber, thresholds: NearnessThresholds) -> None:
        self.climber = climber
        self.thresholds = thresholds
        self.captures = 0
        self.trace: list[tuple[int, float]] = [(0, climber.value)]  # (captures, theta) Fig. 8
        self._trial_start: float | None = None
        thresholds.ball_pixels = climber.propose()

    def before(self, action: str, now: float) -> None:
        if action == "approach_ball":
            self.thresholds.ball_pixels = self.climber.propose()
            self._trial_start = now
        elif action != "capture_ball":
            self._trial_start = None

    def after(self, result: SkillResult) -> dict[str, float] | None:
        """Score the trial if this result ends one; returns the trial record."""
        if result.name == "capture_ball" and result.check:
            self.captures += 1
        if self._trial_start is None or result.outcome == INTERRUPTED:
            self._trial_start = None
            return None
        if result.name == "approach_ball":
            if result.outcome == DONE:
                return None  # the capture that follows decides
            if result.outcome == BLOCKED or not result.detail.get("max_pixels"):
                # Blocked by a wall, or no ball in view from the start: that says nothing
                # about the threshold (H1).
                self._trial_start = None
                return None
            kept = False  # lost sight of it, or never got near enough
        elif result.name == "capture_ball":
            kept = bool(result.check)
        else:
            return None
        value = self.climber.propose()
        cost = -value if kept else value
        self.climber.report(cost)
        seconds = result.end - self._trial_start
        self._trial_start = None
        self.thresholds.ball_pixels = self.climber.propose()
        self.trace.append((self.captures, self.climber.value))
        return {"param": "ball_pixels", "tried": value, "kept": kept, "seconds": seconds,
                "cost": cost, "value": self.climber.value, "step": self.climber.step}


class SoundTuner:
    """Hill-climbs Approach Sound's threshold: a fast trip that the experimenter rewards.

    Being near the speaker is judged only by the experimenter, so a trial is one trip: it starts
    at the first Approach Sound(tone) while the ball is known to be held and the sound leg is not
    done, and costs the robot seconds until the pat. A trip that is not rewarded within
    ``trip_limit`` (a threshold so low that the robot stops short, or so high that it dawdles and
    loses the ball) costs ``trip_limit`` (AIBO_DECISIONS.md H2).
    """

    def __init__(self, climber: HillClimber, thresholds: NearnessThresholds,
                 trip_limit: float) -> None:
        self.climber = climber
        self.thresholds = thresholds
        self.trip_limit = trip_limit
        self.trace: list[tuple[float, float]] = [(0.0, climber.value)]  # (robot s, theta)
        self._trip_start: float | None = None
        thresholds.sound_db = climber.propose()

    def before(self, action: str, state: tuple[str, str], now: float) -> None:
        ball, dest = state
        if (self._trip_start is None and action == "approach_sound:tone"
                and ball in (CAPTURED, CAPTURED_FIRST_TIME) and dest != BALL_TO_SOUND):
            self.thresholds.sound_db = self.climber.propose()
            self._trip_start = now

    def after(self, now: float, patted: bool, since: float) -> dict[str, float] | None:
        if self._trip_start is None:
            return None
        elapsed = now - self._trip_start
        if not patted and elapsed < self.trip_limit:
            return None
        cost = min(elapsed, self.trip_limit) if patted else self.trip_limit
        value = self.climber.propose()
        self.climber.report(cost)
        self._trip_start = None
        self.thresholds.sound_db = self.climber.propose()
        self.trace.append((now - since, self.climber.value))
        return {"param": "sound_db", "tried": value, "cost": cost,
                "value": self.climber.value, "step": self.climber.step}


@dataclass
class OptionExecution:
    """One execution of a learned option chosen by the behaviour (times: robot s since the run
    started): how many skills it ran and whether its own salient event happened meanwhile (the
    paper's Fig. 7 claim, that the learned options accomplish their events)."""

    option: str
    start: float  # its first skill began
    skills: int = 0
    end: float | None = None  # its last skill so far ended
    reached: float | None = None  # its event happened on one of its skills, first at this time
    ended: str | None = None  # why it ended (brain.core.imrl.STOP_REASONS); None: still running


@dataclass
class RunRecord:
    """The summary of one run; times are robot seconds since the run started."""

    duration: float = 0.0
    decisions: int = 0
    successes: list[float] = field(default_factory=list)
    events: dict[str, list[tuple[float, float]]] = field(default_factory=dict)  # (t, r_int)
    options_created: dict[str, float] = field(default_factory=dict)
    option_decisions: Counter[str] = field(default_factory=Counter)  # decisions under an option
    option_starts: Counter[str] = field(default_factory=Counter)  # executions begun
    # Decisions a learned option's policy made for another option that called it (D6).
    option_calls: Counter[str] = field(default_factory=Counter)
    executions: list[OptionExecution] = field(default_factory=list)
    skill_outcomes: Counter[str] = field(default_factory=Counter)  # "skill:outcome"
    # Robot seconds of skills begun at each destination (Fig. 4), e.g. on the last leg.
    destination_time: Counter[str] = field(default_factory=Counter)
    ball_threshold: list[tuple[int, float]] = field(default_factory=list)
    sound_threshold: list[tuple[float, float]] = field(default_factory=list)
    final_thresholds: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "duration": self.duration,
            "decisions": self.decisions,
            "successes": self.successes,
            "events": {k: [list(x) for x in v] for k, v in self.events.items()},
            "options_created": self.options_created,
            "option_decisions": dict(self.option_decisions),
            "option_starts": dict(self.option_starts),
            "option_calls": dict(self.option_calls),
            "option_executions": [vars(x) for x in self.executions],
            "skill_outcomes": dict(self.skill_outcomes),
            "destination_time": dict(self.destination_time),
            "ball_threshold": [list(x) for x in self.ball_threshold],
            "sound_threshold": [list(x) for x in self.sound_threshold],
            "final_thresholds": self.final_thresholds,
        }


class AiboAgent:
    """Runs the IMRL agent on a robot. ``skills`` preloads learned options (experiment 3)."""

    def __init__(
        self,
        robot: Robot,
        rng: np.random.Generator,
        config: AiboConfig | None = None,
        skills: SkillKB | None = None,
        sink: Sink | None = None,
    ) -> None:
        """Raises :class:`~protocols.errors.WrongType` if ``skills`` is not a
        :class:`PlayroomSkills` (load them with ``PlayroomSkills.load(path, ACTIONS)``), and
        what :class:`~brain.core.imrl.IMRLAgent` raises for ``rng`` and the preloaded skills."""
        self.robot = robot
        self.config = cfg = config or AiboConfig()
        self.sink = sink or (lambda record: None)
        self.thresholds = replace(cfg.thresholds)  # this run's own, tuned copy
        self.skills: dict[str, Skill] = make_skills(self.thresholds)
        if set(self.skills) != set(ACTIONS):
            raise WrongState(f"skills {sorted(self.skills)} do not match ACTIONS")
        agent_rng, ball_rng, sound_rng = rng.spawn(3)
        if skills is None:
            skills = PlayroomSkills(ACTIONS, cfg.imrl.gamma, q_init=cfg.imrl.q_init,
                                    nested=cfg.imrl.nested_options, time_unit=cfg.imrl.time_unit)
        elif not isinstance(skills, PlayroomSkills):
            raise WrongType("load preloaded options with PlayroomSkills.load(path, ACTIONS)")
        self.agent = IMRLAgent(ACTIONS, agent_rng, cfg.imrl, skills=skills)
        self.agent.add_listener(self._on_learner_record)
        self.tracker = StateTracker(self.thresholds, check_timeout=cfg.check_timeout,
                                    trip_timeout=cfg.trip_limit)
        t = self.thresholds
        self.ball_tuner = BallTuner(
            HillClimber(t.ball_pixels, cfg.ball_step, lower=cfg.ball_bounds[0],
                        upper=cfg.ball_bounds[1], rng=ball_rng,
                        trials_per_candidate=cfg.ball_trials),
            t) if cfg.tune_ball else None
        self.sound_tuner = SoundTuner(
            HillClimber(t.sound_db, cfg.sound_step, lower=cfg.sound_bounds[0],
                        upper=cfg.sound_bounds[1], rng=sound_rng,
                        trials_per_candidate=cfg.sound_trials),
            t, cfg.trip_limit) if cfg.tune_sound else None
        self.record = RunRecord(events={e: [] for e in EVENTS})
        self._t0 = 0.0
        self._last_option: str | None = None
        self._execution: OptionExecution | None = None  # the one the current skill runs under

    # -- the loop -------------------------------------------------------------------------------

    def run(self, duration: float, progress: Callable[[float, RunRecord], None] | None = None,
            ) -> RunRecord:
        """Act and learn for ``duration`` robot seconds; returns the summary.

        Raises :class:`~protocols.errors.BadArgument` if ``duration`` is not positive.
        """
        if not duration > 0:
            raise BadArgument(f"duration must be > 0 robot s, got {duration}")
        robot = self.robot
        robot.motors_on()
        ticker = Ticker(robot)
        ticker.wait(0.1)  # a first complete observation
        self._t0 = t0 = ticker.now
        tr = self.tracker.reset(ticker.last)
        action = self.agent.start(tr.state)
        rec = self.record
        self._emit("start", ticker.now, state=list(tr.state), thresholds=self._thresholds())
        while ticker.now - t0 < duration:
            state = self.tracker.state
            option = self._note_option(self._rel(ticker.now))
            if self.ball_tuner:
                self.ball_tuner.before(action, ticker.now)
            if self.sound_tuner:
                self.sound_tuner.before(action, state, ticker.now)
            result = self.skills[action].run(ticker)
            if self._execution is not None:
                self._execution.end = self._rel(result.end)
            rec.decisions += 1
            rec.skill_outcomes[f"{result.name}:{result.outcome}"] += 1
            rec.destination_time[state[1]] += result.duration
            self._tune_ball(result)
            cost = -(self.config.decision_cost + self.config.time_cost * result.duration)
            if result.patted:
                tr = self._rewarded(ticker, result)
                self.agent.step(1.0 + cost, tr.state, tr.events, terminated=True,
                                time=self._rel(result.end), duration=result.duration)
                action = self.agent.start(tr.state)
            else:
                tr = self.tracker.update(result.observation, check=result.check,
                                         at_experimenter=result.arrived)
                self._tune_sound(ticker.now, patted=False)
                action = self.agent.step(cost, tr.state, tr.events, time=self._rel(result.end),
                                         duration=result.duration)
            self._log_decision(state, option, result, tr)
            if progress is not None:
                progress(min(1.0, (ticker.now - t0) / duration), rec)
        robot.stop()
        rec.duration = ticker.now - t0
        # The climbers' current values, not the candidate that happened to be on trial.
        rec.final_thresholds = {
            **self._thresholds(),
            **({"ball_pixels": self.ball_tuner.climber.value} if self.ball_tuner else {}),
            **({"sound_db": self.sound_tuner.climber.value} if self.sound_tuner else {}),
        }
        if self.ball_tuner:
            rec.ball_threshold = list(self.ball_tuner.trace)
        if self.sound_tuner:
            rec.sound_threshold = list(self.sound_tuner.trace)
        self._emit("end", ticker.now, thresholds=rec.final_thresholds)
        return rec

    def save_options(self, path: str) -> None:
        """Write the learned options (I, beta, Q^o and models) as JSON for experiment 3."""
        self.agent.save_options(path)

    # -- internals ------------------------------------------------------------------------------

    def _rel(self, t: float) -> float:
        return t - self._t0

    def _rewarded(self, ticker: Ticker, result: SkillResult) -> Transition:
        """The pat: wait for the experimenter to let go (they reset the room), then start over."""
        rel = self._rel(result.end)
        self.record.successes.append(rel)
        self._emit("pat", result.end)
        self._tune_sound(ticker.now, patted=True)
        end = ticker.now + self.config.pat_wait
        ticker.wait(0.1)
        while ticker.patting and ticker.now < end:
            ticker.step()
        ticker.wait(0.2)  # the experimenter's hands are off; the room is reset
        return self.tracker.reset(ticker.last)

    def _tune_ball(self, result: SkillResult) -> None:
        if self.ball_tuner:
            trial = self.ball_tuner.after(result)
            if trial is not None:
                self._emit("tune", result.end, captures=self.ball_tuner.captures, **trial)

    def _tune_sound(self, now: float, patted: bool) -> None:
        if self.sound_tuner:
            trial = self.sound_tuner.after(now, patted, self._t0)
            if trial is not None:
                self._emit("tune", now, **trial)

    def _note_option(self, now: float) -> str | None:
        """Count decisions taken by learned options, the executions they begin, and the
        decisions sub-options make for the option that called them; note each execution
        (:class:`OptionExecution`) from the skill that begins at ``now``."""
        path = self.agent.option_path
        name = path[0] if path else None
        rec = self.record
        new = name is None or self.agent.option_steps == 1 or self._execution is None
        if new and self._execution is not None:  # the previous execution has ended
            self._execution.ended = self.agent.last_stop
        if name is None:
            self._execution = None
        else:
            rec.option_decisions[name] += 1
            if name != self._last_option:
                rec.option_starts[name] += 1
            rec.option_calls.update(path[1:])
            if new:
                self._execution = OptionExecution(name, now)
                rec.executions.append(self._execution)
            self._execution.skills += 1
        self._last_option = name
        return name

    def _thresholds(self) -> dict[str, float]:
        t = self.thresholds
        return {"ball_pixels": t.ball_pixels, "sound_db": t.sound_db,
                "experimenter_db": t.experimenter_db}

    def _on_learner_record(self, record: SalientEvent | OptionCreated) -> None:
        t = record.time if record.time is not None else math.nan
        if isinstance(record, SalientEvent):
            self.record.events.setdefault(record.event, []).append(
                (t, record.intrinsic_reward))
            ex = self._execution
            if ex is not None and ex.option == record.event and ex.reached is None:
                ex.reached = t
            self._emit("salient", self._t0 + t, event=record.event,
                       intrinsic_reward=record.intrinsic_reward, prediction=record.prediction,
                       state=list(record.state), next_state=list(record.next_state))
        else:
            self.record.options_created[record.option] = t
            self._emit("option_created", self._t0 + t, option=record.option,
                       state=list(record.state), next_state=list(record.next_state))
            log.info("t=%.0f s: created option %s", t, record.option)

    def _log_decision(
        self, state: tuple[str, str], option: str | None, result: SkillResult, tr: Transition
    ) -> None:
        self._emit(
            "decision", result.end,
            skill=result.name, option=option,
            outcome=result.outcome, duration=round(result.duration, 3),
            check=result.check, patted=result.patted, state=list(state),
            next_state=list(tr.state), events=sorted(tr.events),
            intrinsic_reward=self.agent.last_intrinsic_reward, detail=result.detail,
            thresholds=self._thresholds(),
        )
        if ARRIVE_WITH_BALL in tr.events:
            log.debug("t=%.0f s: ball taken to sound", self._rel(result.end))

    def _emit(self, kind: str, robot_time: float, **data: Any) -> None:
        self.sink({"kind": kind, "t": round(self._rel(robot_time), 3), **data})
