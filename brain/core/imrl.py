"""The IMRL agent of Soni & Singh's Fig. 2 (after Singh, Barto & Chentanez 2004).

Environment-agnostic: the caller passes hashable states, the extrinsic reward and the names of the
salient events seen on each transition, and gets back the next primitive action label::

    agent = IMRLAgent(actions=[...], rng=np.random.default_rng(seed), params=IMRLParams())
    a = agent.start(s)
    while ...:
        s, r, events = world(a)
        a = agent.step(r, s, events=frozenset(events))

Per step, in the order of Fig. 2 (DECISIONS D9): salient events (create o_e, grow I^{o_e}, make
s_{t+1} a termination state, intrinsic reward from the PRE-update model); initiation growth of the
other options; intra-option model learning of every consistent option; behaviour Q-learning for
the primitive a_t then SMDP planning for every option available in s_t; intra-option Q-learning
of the options' own Q^o; then act: an executing option continues until it terminates, otherwise
epsilon-greedy on the behaviour Q over primitives and available options.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Hashable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from brain.core.models import TERMINAL
from brain.core.options import Action, Option, SkillKB
from protocols.errors import BadArgument, WrongState, WrongType

State = Hashable
# Why an option execution ends: its beta, leaving its initiation set, the step limit (D8), the
# SPS-99 interruption (D19), the episode's end.
STOP_REASONS = ("terminated", "left_initiation", "time_out", "interrupted", "episode_end")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class IMRLParams:
    """Free parameters; the defaults and their reasons are in DECISIONS.md (Dn below).

    Raises :class:`~protocols.errors.BadArgument` if a step size, ``gamma``, ``epsilon``,
    ``tau``, ``option_reward``, ``max_option_steps`` or ``time_unit`` is outside its range (the
    message says it).
    """

    alpha: float = 0.1  # step size of the behaviour Q and of every Q^o (D1)
    alpha_model: float = 0.25  # step size of the option models (SPS-98's best, D1)
    alpha_plan: float | None = None  # SMDP planning step size (None: alpha, D1)
    gamma: float = 0.9  # D4
    epsilon: float = 0.1  # D4
    tau: float = 1.0  # intrinsic reward scale (D2)
    terminal_value: float = 1.0  # lambda^o of options created from salient events (D4)
    intrinsic: bool = True  # False: experiment 1/3, no option is created, no intrinsic reward
    salient_events: frozenset[str] | None = None  # events that count as salient; None: all (D16)
    learn_options: bool = True  # False freezes every option's I, model and Q^o (D16)
    # Reward the options learn from (D3): "extrinsic" (models and Q^o, the paper), "total"
    # (r_e + r_i for both), "model" (r_e for both, and the models learn r_i in a table of its
    # own that only the behaviour's planning adds).
    option_reward: str = "extrinsic"
    normalise_prediction: bool = False  # r_i = tau (1 - P/gamma) instead of tau (1 - P) (D2)
    max_option_steps: int | None = 50  # an executing option is interrupted after this many (D8)
    q_init: float = 0.0  # initial behaviour Q (optimism drives exploration, D11)
    nested_options: bool = True  # may learned options choose other options (Fig. 1)? D6
    # SMDP discounting (D17): None discounts gamma per decision; a time discounts gamma per that
    # much of the caller's clock, gamma ** (duration / time_unit) for a step lasting duration.
    time_unit: float | None = None
    # Fig. 2's initiation growth on a step that ends the episode (D18): True (as before) links
    # s to whatever state the caller reports after the end, though no action led there.
    grow_at_episode_end: bool = True
    # SPS-99 interruption (D19): an executing option stops in s as soon as the behaviour values
    # another choice available in s higher, Q_B(s, o) < max_c Q_B(s, c).
    interrupt_options: bool = False

    def __post_init__(self) -> None:
        for name in ("alpha", "alpha_model"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise BadArgument(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if self.alpha_plan is not None and not 0.0 < self.alpha_plan <= 1.0:
            raise BadArgument(f"alpha_plan must be in (0, 1] or None, got {self.alpha_plan}")
        if not 0.0 <= self.gamma < 1.0:
            raise BadArgument(f"gamma must be in [0, 1), got {self.gamma}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise BadArgument(f"epsilon must be in [0, 1], got {self.epsilon}")
        if self.tau < 0.0:
            raise BadArgument(f"tau must be >= 0, got {self.tau}")
        if self.option_reward not in ("extrinsic", "total", "model"):
            raise BadArgument(f"option_reward must be 'extrinsic', 'total' or 'model', got "
                             f"{self.option_reward!r}")
        if self.time_unit is not None and not 0.0 < self.time_unit < math.inf:
            raise BadArgument(f"time_unit must be a positive time or None, got {self.time_unit!r}")
        if self.max_option_steps is not None and self.max_option_steps < 1:
            raise BadArgument(f"max_option_steps must be >= 1 or None, got {self.max_option_steps}")
        if self.salient_events is not None and not isinstance(self.salient_events, frozenset):
            object.__setattr__(self, "salient_events", frozenset(self.salient_events))


@dataclass(frozen=True)
class SalientEvent:
    """One occurrence of a named event on the transition state -> next_state (Fig. 6 data)."""

    step: int  # index of the transition (1 = first call to step)
    time: float | None  # caller's clock (e.g. robot seconds), if given to step()
    event: str
    intrinsic_reward: float  # 0.0 when the event is not salient for this agent
    prediction: float  # P^{o_e}(next_state | state) before this step's model update
    state: State
    next_state: State
    option: str | None  # name of o_e, None when no option learns this event


@dataclass(frozen=True)
class OptionCreated:
    step: int
    time: float | None
    option: str
    event: str
    state: State
    next_state: State


LogRecord = SalientEvent | OptionCreated


@dataclass
class _Execution:
    option: Option
    choice: int  # its index among the behaviour's choices (its column of Q_B)
    steps: int = 0  # primitive actions taken so far
    path: tuple[Option, ...] = ()  # option, then the sub-options that chose the last action


class IMRLAgent:
    """Behaviour Q over primitives and learned options, with a skill KB learned intra-option."""

    def __init__(
        self,
        actions: Sequence[Action],
        rng: np.random.Generator,
        params: IMRLParams | None = None,
        skills: SkillKB | None = None,
    ) -> None:
        """An agent over the primitive ``actions``, drawing from ``rng``; ``skills`` preloads the
        options of an earlier run (experiment 3).

        Raises :class:`~protocols.errors.WrongType` if ``rng`` is not a ``numpy.random.Generator``
        or ``params`` not :class:`IMRLParams`; :class:`~protocols.errors.BadArgument` if
        ``actions`` are empty or repeat a label, or ``skills`` were learned with other actions or
        another ``gamma``.
        """
        if not isinstance(rng, np.random.Generator):
            raise WrongType(f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), "
                            f"got {type(rng).__name__}")
        if params is not None and not isinstance(params, IMRLParams):
            raise WrongType(f"params must be IMRLParams, got {type(params).__name__}")
        self.params = params or IMRLParams()
        p = self.params
        if skills is None:
            skills = SkillKB(actions, p.gamma, nested=p.nested_options, time_unit=p.time_unit)
        else:
            # A preloaded KB (experiment 3) must speak the same actions and discount.
            if tuple(actions) != skills.actions:
                raise BadArgument(f"skills were learned with actions {skills.actions!r}, not "
                                 f"{tuple(actions)!r}; load them with actions=... to reorder")
            if skills.gamma != p.gamma or skills.time_unit != p.time_unit:
                raise BadArgument(f"skills have gamma={skills.gamma} per "
                                 f"{skills.time_unit or 'decision'}, params gamma={p.gamma} per "
                                 f"{p.time_unit or 'decision'}: discounted models do not "
                                 "transfer across discounts")
        self.skills = skills
        self.rng = rng
        self.log: list[LogRecord] = []
        self.t = 0
        self.last_intrinsic_reward = 0.0
        self._listeners: list[Callable[[LogRecord], None]] = []
        self._q: dict[State, list[float]] = {}  # behaviour Q over choices
        self._v: dict[State, float] = {}  # cache: max over available choices
        self._s: State | None = None
        self._a: int | None = None
        self._exec: _Execution | None = None
        self.last_stop: str | None = None  # why the last option execution ended (STOP_REASONS)

    # -- public view ----------------------------------------------------------------------------

    @property
    def options(self) -> list[Option]:
        return self.skills.options

    @property
    def actions(self) -> tuple[Action, ...]:
        return self.skills.actions

    @property
    def current_option(self) -> str | None:
        """Name of the option now executing (it chose the last returned action), else None."""
        return self._exec.option.name if self._exec else None

    @property
    def option_path(self) -> tuple[str, ...]:
        """The executing option and the sub-options its policy went through to the last
        returned action (the last one chose it); empty when no option executes."""
        return tuple(o.name for o in self._exec.path) if self._exec else ()

    @property
    def option_steps(self) -> int:
        """Primitive actions the executing option has chosen so far (0 when none executes)."""
        return self._exec.steps if self._exec else 0

    @property
    def state(self) -> State | None:
        return self._s

    def q_values(self, s: State) -> dict[Action | Option, float]:
        """Behaviour Q-values of every choice available in s."""
        row = self._q.get(s, [])
        init = self.params.q_init
        return {self.skills.choice(c): (row[c] if c < len(row) else init)
                for c in self.skills.available(s)}

    def add_listener(self, callback: Callable[[LogRecord], None]) -> None:
        """Call ``callback(record)`` for every SalientEvent and OptionCreated, as it happens."""
        self._listeners.append(callback)

    def events(self, name: str | None = None) -> list[SalientEvent]:
        return [r for r in self.log
                if isinstance(r, SalientEvent) and (name is None or r.event == name)]

    def save_options(self, path: str) -> None:
        self.skills.save(path)

    # -- acting and learning --------------------------------------------------------------------

    def start(self, state: State) -> Action:
        """Begin an episode (or the one continuing run) in ``state``; returns the first action."""
        self._exec = None
        return self._act(state)

    def step(
        self,
        reward: float,
        next_state: State,
        events: Iterable[str] = frozenset(),
        *,
        terminated: bool = False,
        truncated: bool = False,
        time: float | None = None,
        duration: float | None = None,
    ) -> Action | None:
        """Learn from (s_t, a_t, reward, next_state, events); return the next primitive action.

        ``terminated``: next_state ends the episode, nothing is bootstrapped from it.
        ``truncated``: the episode is cut (time limit) but next_state is bootstrapped (pitfall 8).
        Either returns None; call :meth:`start` to go on. ``duration``: how long a_t took, in
        the caller's clock; needed (and only used) with ``params.time_unit`` (D17).

        Raises :class:`~protocols.errors.WrongState` if :meth:`start` was not called (or the
        episode ended), :class:`~protocols.errors.WrongType` if ``events`` is one str, and
        :class:`~protocols.errors.BadArgument` if a salient event names a hand-written option,
        or ``params.time_unit`` is set and ``duration`` is missing or not a time >= 0.
        """
        s, a = self._s, self._a
        if a is None:
            raise WrongState("call start(state) before step()")
        if isinstance(events, str):
            raise WrongType("events must be a collection of event names, not one str")
        p, kb = self.params, self.skills
        gamma = self._discount(duration)
        self.t += 1
        r_int = (self._salient_events(s, next_state, events, terminated, time, gamma)
                 if events else 0.0)
        self.last_intrinsic_reward = r_int
        # D3: what the models' R^o (and intrinsic tables) and the options' own Q^o learn from.
        r_model = reward + r_int if p.option_reward == "total" else reward
        # "model": the models learn r_i apart, for the behaviour's planning only, and only
        # while the agent has intrinsic reward: it plans with the rewards it learns from.
        plan_intrinsic = p.option_reward == "model" and p.intrinsic
        i_model = r_int if plan_intrinsic else None
        options = kb.options
        learn = p.learn_options and options
        if learn:
            if (p.grow_at_episode_end or not terminated) and kb.grow_initiation(s, next_state):
                self._v.pop(s, None)
            kb.update_models(s, a, r_model, next_state, p.alpha_model, terminated, i_model, gamma)

        # Behaviour: Q-learning for the primitive, then SMDP planning for options (D9, D10).
        row = self._row(s)
        target = reward + r_int
        if not terminated:
            target += gamma * self._value(next_state)
        row[a] += p.alpha * (target - row[a])
        self._v.pop(s, None)
        if options:
            alpha_plan = p.alpha if p.alpha_plan is None else p.alpha_plan
            n = kb.n_actions
            for j, o in enumerate(options):
                if o.initiation is not None and s not in o.initiation:
                    continue
                plan = o.model.backup(s, self._value, plan_intrinsic)  # no extra gamma
                row[n + j] += alpha_plan * (plan - row[n + j])
                self._v.pop(s, None)
        if learn:
            kb.update_option_values(s, a, r_model, next_state, p.alpha, terminated, gamma)

        if terminated or truncated:
            self._s = self._a = None
            if self._exec is not None:
                self.last_stop = "episode_end"
            self._exec = None
            return None
        return self._act(next_state)

    # -- internals ------------------------------------------------------------------------------

    def _emit(self, record: LogRecord) -> None:
        self.log.append(record)
        for callback in self._listeners:
            callback(record)

    def _discount(self, duration: float | None) -> float:
        """This step's discount: gamma, or gamma to the step's duration in time units (D17)."""
        p = self.params
        if p.time_unit is None:
            return p.gamma
        if duration is None or isinstance(duration, bool) or not 0.0 <= duration < math.inf:
            raise BadArgument(f"with time_unit={p.time_unit}, step() needs the action's "
                              f"duration (a time >= 0), got {duration!r}")
        return p.gamma ** (duration / p.time_unit)

    def _salient_events(
        self, s: State, s_next: State, events: Iterable[str], terminated: bool,
        time: float | None, gamma: float,
    ) -> float:
        p, kb = self.params, self.skills
        key = TERMINAL if terminated else s_next
        total = 0.0
        for e in sorted(events):  # a fixed order keeps seeded runs reproducible
            if not p.intrinsic or (p.salient_events is not None and e not in p.salient_events):
                self._emit(SalientEvent(self.t, time, e, 0.0, 0.0, s, s_next, None))
                continue
            if e in kb:
                o = kb[e]
                if not o.learned:
                    raise BadArgument(f"salient event {e!r} names a hand-written option")
            else:
                o = Option(e, initiation=(), terminal_value=p.terminal_value, event=e)
                kb.add(o)
                log.info("step %d: created option %r", self.t, e)
                self._emit(OptionCreated(self.t, time, e, e, s, s_next))
            if kb.add_initiation(o, s):
                self._v.pop(s, None)
            o.termination.add(s_next)
            # Reward from the model BEFORE it learns from this step (pitfall 9, D2).
            prediction = o.model.p(key, s)
            if p.normalise_prediction and gamma > 0.0:
                prediction /= gamma
            r_int = p.tau * (1.0 - prediction)
            total += r_int
            self._emit(SalientEvent(self.t, time, e, r_int, prediction, s, s_next, e))
        return total

    def _row(self, s: State) -> list[float]:
        n = self.skills.n_choices
        row = self._q.get(s)
        if row is None:
            row = self._q[s] = [self.params.q_init] * n
        elif len(row) < n:
            row.extend([self.params.q_init] * (n - len(row)))
        return row

    def _value(self, s: State) -> float:
        """max_{c available in s} Q_B(s, c), cached until Q_B(s) or availability in s changes."""
        v = self._v.get(s)
        if v is None:
            if s is TERMINAL:
                return 0.0
            row = self._q.get(s)
            if row is None:
                v = self.params.q_init
            else:
                init, size = self.params.q_init, len(row)
                v = max(row[c] if c < size else init for c in self.skills.available(s))
            self._v[s] = v
        return v

    def _choose(self, s: State) -> int:
        """Epsilon-greedy over available choices; ties broken at random (D5)."""
        avail = self.skills.available(s)
        rng = self.rng
        row = self._q.get(s)
        if row is None or rng.random() < self.params.epsilon:
            return avail[int(rng.random() * len(avail))]
        init, size = self.params.q_init, len(row)
        best = max(row[c] if c < size else init for c in avail)
        ties = [c for c in avail if (row[c] if c < size else init) == best]
        return ties[0] if len(ties) == 1 else ties[int(rng.random() * len(ties))]

    def _act(self, s: State) -> Action:
        kb, ex = self.skills, self._exec
        if ex is not None:
            reason = self._stop_reason(ex, s)
            if reason is not None:
                self.last_stop = reason
                self._exec = ex = None
        if ex is None:
            c = self._choose(s)
            if c < kb.n_actions:
                self._s, self._a = s, c
                return kb.actions[c]
            ex = self._exec = _Execution(kb.options[c - kb.n_actions], c)
        a, ex.path = kb.flat_path(ex.option, s)
        ex.steps += 1
        self._s, self._a = s, a
        return kb.actions[a]

    def _stop_reason(self, ex: _Execution, s: State) -> str | None:
        """Why the executing option ends in s (:data:`STOP_REASONS`: beta, leaving I, the
        time-out of D8, D19's interruption), or None if it goes on."""
        o, p = ex.option, self.params
        b = o.beta(s)
        if b >= 1.0 or (b > 0.0 and self.rng.random() < b):
            return "terminated"
        if not o.can_start(s):
            return "left_initiation"
        limit = p.max_option_steps
        if limit is not None and ex.steps >= limit:
            return "time_out"
        if p.interrupt_options and self._interrupts(ex.choice, s):
            return "interrupted"
        return None

    def _interrupts(self, choice: int, s: State) -> bool:
        """SPS-99's interruption test in s: another available choice is worth more than going
        on with ``choice``, Q_B(s, choice) < V(s) (ties go on: nothing better is known)."""
        row = self._q.get(s)
        q = row[choice] if row is not None and choice < len(row) else self.params.q_init
        return q < self._value(s)
