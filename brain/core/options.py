"""Tabular options (SPS-98) and the skill knowledge base that learns them intra-option.

An :class:`Option` is <I, pi, beta> plus, for a learned option, its own action values Q^o over the
*choices* of the knowledge base (its primitive actions, then its options in creation order) and a
learned :class:`~brain.core.models.OptionModel`. A :class:`SkillKB` owns the choice list and
applies, for one observed primitive transition (s, a, r, s'):

- intra-option model learning (SPS-98 eqs. 17-18) to every option whose greedy policy picks a in s
  (the consistency test; pitfalls 2-4 of imrl-options.md §3.5);
- intra-option Q-learning of every learned option's Q^o with its terminal value lambda^o, the
  paper's Fig. 1 equations: a primitive backup, then backups through every other option's model.

States are any hashable values; choices are ints (``c < n_actions``: primitive, else option
``c - n_actions``). Choices made where the paper is silent are numbered D1..Dn in DECISIONS.md.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from brain.core.errors import BadDocument
from brain.core.models import TERMINAL, OptionModel, decode_state, encode_state
from protocols.errors import BadArgument, UnknownName, WrongType

State = Hashable
Action = Hashable

FORMAT = "imrl-skills"
VERSION = 2  # 2: option models keep the intrinsic reward apart (D3)


class Option:
    """A Markov option. With ``policy`` None it is *learned*: greedy on its own Q^o.

    - ``initiation``: states where it may start (``None``: everywhere). Its policy is only defined
      there, so an executing option stops when it leaves I (DECISIONS D8).
    - ``termination``: states with beta = 1 (the paper's "termination state"); ``beta`` overrides it
      with any S -> [0, 1] function (hand-written options).
    - ``terminal_value``: lambda^o, the pseudo-reward on reaching a termination state (Fig. 1).
    - ``policy``: for a fixed option, state -> primitive action label.
    """

    __slots__ = (
        "_best", "beta_fn", "event", "initiation", "model", "name", "policy", "q",
        "terminal_value", "termination",
    )

    def __init__(
        self,
        name: str,
        *,
        initiation: Iterable[State] | None = (),
        termination: Iterable[State] = (),
        terminal_value: float = 1.0,
        policy: Callable[[State], Action] | None = None,
        beta: Callable[[State], float] | None = None,
        event: str | None = None,
    ) -> None:
        """Raises :class:`~protocols.errors.BadArgument` if ``name`` is not a non-empty str, or a
        learned option (no ``policy``) has ``initiation=None``."""
        if not isinstance(name, str) or not name:
            raise BadArgument(f"option name must be a non-empty str, got {name!r}")
        if policy is None and initiation is None:
            raise BadArgument(f"learned option {name!r} needs an explicit (growing) initiation set")
        self.name = name
        self.initiation: set[State] | None = None if initiation is None else set(initiation)
        self.termination: set[State] = set(termination)
        self.terminal_value = float(terminal_value)
        self.event = event
        self.policy = policy
        self.beta_fn = beta
        self.q: dict[State, list[float]] = {}
        self.model = OptionModel()
        # Cache: state -> (first maximising choice, its value) over the choices available to o.
        self._best: dict[State, tuple[int, float]] = {}

    @classmethod
    def primitive(cls, action: Action) -> Option:
        """A primitive action as a one-step option: available everywhere, beta == 1."""
        return cls(f"primitive:{action!r}", initiation=None, policy=lambda s: action,
                   beta=lambda s: 1.0)

    @property
    def learned(self) -> bool:
        return self.policy is None

    def can_start(self, s: State) -> bool:
        return self.initiation is None or s in self.initiation

    def beta(self, s: State) -> float:
        """Termination probability in s; every option terminates at TERMINAL."""
        if s is TERMINAL:
            return 1.0
        if self.beta_fn is not None:
            return float(self.beta_fn(s))
        return 1.0 if s in self.termination else 0.0

    def __repr__(self) -> str:
        size = "all" if self.initiation is None else len(self.initiation)
        return f"Option({self.name!r}, |I|={size}, |T|={len(self.termination)})"

    def to_json(self) -> dict[str, Any]:
        """The option as JSON data (:meth:`SkillKB.from_json` reads it back).

        Raises :class:`~protocols.errors.WrongType` for a hand-written option (its policy or
        beta is code), and :class:`~protocols.errors.WrongType` if a state cannot be encoded.
        """
        if not self.learned or self.beta_fn is not None:
            raise WrongType(f"option {self.name!r} has a hand-written policy/beta; only learned "
                            "options can be saved")
        return {
            "name": self.name,
            "event": self.event,
            "terminal_value": self.terminal_value,
            "initiation": [encode_state(s) for s in self.initiation or ()],
            "termination": [encode_state(s) for s in self.termination],
            "q": [[encode_state(s), row] for s, row in self.q.items()],
            "model": self.model.to_json(),
        }


class SkillKB:
    """The primitive actions plus the options, and the intra-option learning rules over them."""

    def __init__(
        self,
        actions: Sequence[Action],
        gamma: float,
        *,
        q_init: float = 0.0,
        nested: bool = True,
        options: Iterable[Option] = (),
        time_unit: float | None = None,
    ) -> None:
        """``time_unit``: None if ``gamma`` discounts per decision, else the time (in the
        caller's unit, e.g. robot seconds) over which it discounts once (DECISIONS D17); the
        models are learned with it, so it travels with them.

        Raises :class:`~protocols.errors.BadArgument` if ``actions`` are empty or repeat a
        label, ``gamma`` is not in [0, 1), ``time_unit`` is not positive, or two ``options``
        share a name."""
        self.actions: tuple[Action, ...] = tuple(actions)
        self.n_actions = len(self.actions)
        if not self.actions:
            raise BadArgument("need at least one primitive action")
        self._action_index = {a: i for i, a in enumerate(self.actions)}
        if len(self._action_index) != len(self.actions):
            raise BadArgument(f"primitive action labels must be unique: {self.actions!r}")
        if not 0.0 <= gamma < 1.0:
            raise BadArgument(f"gamma must be in [0, 1), got {gamma}")
        self.gamma = float(gamma)
        if time_unit is not None and not 0.0 < time_unit < math.inf:
            raise BadArgument(f"time_unit must be a positive time or None, got {time_unit!r}")
        self.time_unit = None if time_unit is None else float(time_unit)
        self.q_init = float(q_init)
        self.nested = bool(nested)  # may an option's policy choose other options? (D6)
        self.options: list[Option] = []
        self._by_name: dict[str, Option] = {}
        for option in options:
            self.add(option)

    # -- the choice list ------------------------------------------------------------------------

    @property
    def n_choices(self) -> int:
        return self.n_actions + len(self.options)

    def add(self, option: Option) -> int:
        """Append an option; returns its choice index.

        Raises :class:`~protocols.errors.BadArgument` if an option of that name is already there.
        """
        if option.name in self._by_name:
            raise BadArgument(f"an option named {option.name!r} already exists")
        self.options.append(option)
        self._by_name[option.name] = option
        return self.n_actions + len(self.options) - 1

    def __getitem__(self, name: str) -> Option:
        """The option named ``name``.

        Raises :class:`~protocols.errors.UnknownName` if there is none (``in`` tells first).
        """
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownName(f"no option named {name!r}; the options are "
                              f"{sorted(self._by_name)!r}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __iter__(self) -> Iterator[Option]:
        return iter(self.options)

    def __len__(self) -> int:
        return len(self.options)

    def action_index(self, action: Action) -> int:
        """The index of primitive ``action``.

        Raises :class:`~protocols.errors.BadArgument` if it is not one of :attr:`actions`.
        """
        try:
            return self._action_index[action]
        except KeyError:
            raise BadArgument(f"unknown primitive action {action!r}; the actions are "
                              f"{self.actions!r}") from None

    def choice_index(self, option: Option) -> int:
        return self.n_actions + self.options.index(option)

    def choice(self, c: int) -> Action | Option:
        """The primitive action label or the Option behind choice index c."""
        return self.actions[c] if c < self.n_actions else self.options[c - self.n_actions]

    def available(self, s: State, owner: Option | None = None) -> list[int]:
        """Choices available in s to ``owner`` (None: the behaviour).

        Every primitive, and the options other than owner whose I contains s (none for an
        owner when the KB is not nested).
        """
        n = self.n_actions
        if owner is not None and not self.nested:
            return list(range(n))
        return list(range(n)) + [
            n + j for j, o in enumerate(self.options) if o is not owner and o.can_start(s)
        ]

    # -- option policies ------------------------------------------------------------------------

    def _best(self, o: Option, s: State) -> tuple[int, float]:
        """First maximising choice of learned option o in s, and its value (DECISIONS D5).

        Cached until Q^o(s) or the availability of options in s changes.
        """
        cached = o._best.get(s)
        if cached is not None:
            return cached
        row = o.q.get(s)
        if row is None:
            return 0, self.q_init  # no row: every choice ties at q_init
        n = self.n_actions
        best_c, best = 0, row[0]
        for c in range(1, n):
            if row[c] > best:
                best_c, best = c, row[c]
        size = len(row)
        for j, other in enumerate(self.options if self.nested else ()):
            if other is o or (other.initiation is not None and s not in other.initiation):
                continue
            c = n + j
            v = row[c] if c < size else self.q_init
            if v > best:
                best_c, best = c, v
        o._best[s] = (best_c, best)
        return best_c, best

    def ranked_choices(self, o: Option, s: State) -> list[int]:
        """Choices available to learned option o in s, best first (ties: lower index first)."""
        row = o.q.get(s, [])
        size, init = len(row), self.q_init
        return sorted(self.available(s, owner=o),
                      key=lambda c: (-(row[c] if c < size else init), c))

    def greedy_choice(self, o: Option, s: State) -> int:
        """What o picks in s: a primitive or another option available in s."""
        if o.policy is not None:
            return self.action_index(o.policy(s))
        return self._best(o, s)[0]

    def flat_action(self, o: Option, s: State) -> int:
        """The primitive o's hierarchical policy takes in s, resolved afresh in every state.

        o's greedy choice is followed down through sub-options (Markov, no commitment to a
        sub-option: DECISIONS D6). A sub-option whose own choice is one of its callers is of no
        use here, so its caller falls back to its next-best choice.
        """
        return self.flat_path(o, s)[0]

    def flat_path(self, o: Option, s: State) -> tuple[int, tuple[Option, ...]]:
        """:meth:`flat_action`, and the options it went through: o first, the one whose own
        choice is the primitive last."""
        resolved = self._resolve(o, s, (o,))
        if resolved is None:  # impossible: o's ranked choices include every primitive
            raise RuntimeError(f"option {o.name!r} has no primitive to take in {s!r}")
        return resolved

    def _resolve(
        self, o: Option, s: State, path: tuple[Option, ...]
    ) -> tuple[int, tuple[Option, ...]] | None:
        n = self.n_actions
        c = self.greedy_choice(o, s)
        ranked = None
        while c >= n:
            sub = self.options[c - n]
            if sub in path:
                return None
            resolved = self._resolve(sub, s, (*path, sub))
            if resolved is not None:
                return resolved
            if ranked is None:
                ranked = iter(self.ranked_choices(o, s)[1:])  # [0] is c
            c = next(ranked)
        return c, path

    def consistent(self, o: Option, s: State, a: int) -> bool:
        """Would o, in s, take primitive a? (the test of intra-option learning, pitfall 2)"""
        return o.can_start(s) and self.flat_action(o, s) == a

    def option_value(self, o: Option, s: State) -> float:
        """max over available choices of Q^o(s, .), cached until Q^o(s) or availability changes."""
        return self._best(o, s)[1]

    def _q_row(self, o: Option, s: State) -> list[float]:
        row = o.q.get(s)
        if row is None:
            row = o.q[s] = [self.q_init] * self.n_choices
        elif len(row) < self.n_choices:
            row.extend([self.q_init] * (self.n_choices - len(row)))
        return row

    def forget_cached(self, s: State) -> None:
        """Availability in s changed (an initiation set gained s): drop cached greedy choices."""
        for o in self.options:
            o._best.pop(s, None)

    def add_initiation(self, o: Option, s: State) -> bool:
        """Add s to I^o, keeping the caches right; returns whether I^o grew."""
        if o.initiation is None or s in o.initiation:
            return False
        o.initiation.add(s)
        self.forget_cached(s)
        return True

    # -- learning from one primitive transition -------------------------------------------------

    def grow_initiation(self, s: State, s_next: State) -> bool:
        """Fig. 2: if s_next is in I^o (or is a termination state of o), add s to I^o.

        Only learned options grow (DECISIONS D7). Returns whether any set grew.
        """
        grew = False
        for o in self.options:
            if o.policy is not None or s in o.initiation:
                continue
            if s_next in o.initiation or s_next in o.termination:
                o.initiation.add(s)
                grew = True
        if grew:
            self.forget_cached(s)
        return grew

    def update_models(
        self, s: State, a: int, reward: float, s_next: State, alpha: float,
        terminated: bool = False, intrinsic: float | None = None, gamma: float | None = None,
    ) -> list[Option]:
        """Intra-option model learning for every option consistent with (s, a); returns them.

        On an episode end (``terminated``) the next state is TERMINAL: every option stops there.
        ``intrinsic``: also learn the models' intrinsic reward tables (D3). ``gamma``: this
        step's discount (D17: ``self.gamma`` to the step's duration in time units), by default
        ``self.gamma``.
        """
        updated = [o for o in self.options if self.consistent(o, s, a)]
        key = TERMINAL if terminated else s_next
        gamma = self.gamma if gamma is None else gamma
        for o in updated:
            o.model.intra_option_update(s, reward, key, o.beta(key), alpha, gamma, intrinsic)
        return updated

    def update_option_values(
        self, s: State, a: int, reward: float, s_next: State, alpha: float,
        terminated: bool = False, gamma: float | None = None,
    ) -> None:
        """Intra-option Q-learning of every learned option available in s (paper Fig. 1).

        Primitive backup first, then backups through the other options' models, options in
        creation order (pitfall 9; DECISIONS D9). No gamma in the model backups: P is discounted.
        ``gamma``: the primitive backup's discount, as in :meth:`update_models`.
        """
        gamma, n = (self.gamma if gamma is None else gamma), self.n_actions
        options = self.options
        for o in options:
            if o.policy is not None or s not in o.initiation:
                continue
            lam = o.terminal_value
            row = self._q_row(o, s)
            b = o.beta(s_next)
            if terminated:
                target = reward + gamma * b * lam
            elif b >= 1.0:
                target = reward + gamma * lam
            else:
                target = reward + gamma * (b * lam + (1.0 - b) * self.option_value(o, s_next))
            row[a] += alpha * (target - row[a])
            best = o._best
            best.pop(s, None)
            for j, other in enumerate(options if self.nested else ()):
                if other is o or (other.initiation is not None and s not in other.initiation):
                    continue
                model = other.model
                target = model.reward.get(s, 0.0)
                prow = model.transition.get(s)
                if prow:
                    target += self._expected_u(o, prow, lam, best)
                row[n + j] += alpha * (target - row[n + j])
                best.pop(s, None)

    def _expected_u(
        self, o: Option, prow: Mapping[State, float], lam: float,
        best: dict[State, tuple[int, float]],
    ) -> float:
        """sum_x P(x) [beta^o(x) lambda^o + (1 - beta^o(x)) max_c Q^o(x, c)]; TERMINAL is 0."""
        total = 0.0
        if o.beta_fn is None:  # the common case: beta^o is the indicator of o.termination
            term = o.termination
            for x, px in prow.items():
                if x in term:
                    total += px * lam
                elif x is not TERMINAL:
                    cached = best.get(x)
                    total += px * (cached[1] if cached is not None else self._best(o, x)[1])
            return total
        for x, px in prow.items():
            if x is TERMINAL:
                continue
            b = o.beta(x)
            u = b * lam
            if b < 1.0:
                u += (1.0 - b) * self.option_value(o, x)
            total += px * u
        return total

    # -- persistence ----------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        """Learned options with I, termination states, Q^o and models.

        Raises :class:`~protocols.errors.WrongType` if an option is hand-written or a state cannot
        be encoded as JSON.
        """
        return {
            "format": FORMAT,
            "version": VERSION,
            "gamma": self.gamma,
            **({} if self.time_unit is None else {"time_unit": self.time_unit}),
            "q_init": self.q_init,
            "nested": self.nested,
            "actions": [encode_state(a) for a in self.actions],
            "options": [o.to_json() for o in self.options],
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write JSON atomically (a crash mid-write leaves the old file intact).

        Raises what :meth:`to_json` raises, and ``OSError`` if the file cannot be written.
        """
        text = json.dumps(self.to_json(), allow_nan=False)
        target = Path(path)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def from_json(
        cls, data: Mapping[str, Any], actions: Sequence[Action] | None = None
    ) -> SkillKB:
        """Rebuild from :meth:`to_json`. ``actions`` may reorder the saved primitive labels.

        Raises :class:`~brain.core.errors.BadDocument` if ``data`` is not an ``imrl-skills``
        document of this version, is malformed, or saved other actions than ``actions``;
        :class:`~protocols.errors.BadArgument` if it is well-formed but its content is not
        valid (repeated action labels or option names, gamma out of range).
        """
        if not isinstance(data, Mapping) or data.get("format") != FORMAT:
            raise BadDocument(f"not an {FORMAT!r} document (its 'format' field)")
        if data.get("version") != VERSION:
            raise BadDocument(f"unsupported {FORMAT} version {data.get('version')!r}")
        try:
            saved_actions = [decode_state(a) for a in data["actions"]]
            unit = data.get("time_unit")  # absent: per decision (documents from before D17)
            kb = cls(saved_actions if actions is None else actions, float(data["gamma"]),
                     q_init=float(data["q_init"]), nested=bool(data["nested"]),
                     time_unit=None if unit is None else float(unit))
            if set(saved_actions) != set(kb.actions) or len(saved_actions) != kb.n_actions:
                raise BadDocument(f"saved actions {saved_actions!r} differ from {kb.actions!r}")
            records = list(data["options"])
            # Saved choice index -> new choice index.
            remap = [kb.action_index(a) for a in saved_actions]
            remap += [kb.n_actions + j for j in range(len(records))]
            for rec in records:
                opt = Option(
                    rec["name"],
                    initiation=[decode_state(s) for s in rec["initiation"]],
                    termination=[decode_state(s) for s in rec["termination"]],
                    terminal_value=float(rec["terminal_value"]),
                    event=rec["event"],
                )
                for s, row in rec["q"]:
                    if len(row) > len(remap):
                        raise BadDocument(f"Q row of {opt.name!r} longer than the choice list")
                    new = [kb.q_init] * len(remap)
                    for c, v in enumerate(row):
                        new[remap[c]] = float(v)
                    opt.q[decode_state(s)] = new
                opt.model = OptionModel.from_json(rec["model"])
                kb.add(opt)
        except BadArgument:
            raise  # already says what is wrong (a BadDocument, or content such as gamma)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise BadDocument(f"malformed {FORMAT} document: {exc!r}") from exc
        return kb

    @classmethod
    def load(cls, path: str | os.PathLike[str], actions: Sequence[Action] | None = None) -> SkillKB:
        """Read a file :meth:`save` wrote.

        Raises :class:`~brain.core.errors.BadDocument` if it is not JSON, and what
        :meth:`from_json` raises; ``OSError`` if it cannot be read.
        """
        with open(path, encoding="utf-8") as fh:
            try:
                data = json.load(fh)
            except json.JSONDecodeError as exc:
                raise BadDocument(f"{path}: not JSON: {exc}") from exc
        return cls.from_json(data, actions)
