"""Sparse multi-time option models (SPS-98 §3) and the JSON encoding of states.

A model holds R^o(s) and the *discounted* P^o(x|s) of one option: rows sum to at most gamma and are
never renormalised (pitfall 1 in imrl-options.md §3.5). Rows are dicts, so a row only stores the
states the option can terminate in, however large the state space is.

Also here, because tests and model-accuracy plots need ground truth: exact models of a
deterministic option on a known tabular MDP, and synchronous value iteration (SVI) with models.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable, Iterable, Mapping, Sequence
from typing import Any

from brain.core.errors import BadDocument
from protocols.errors import BadArgument, UnknownName, WrongType

State = Hashable
Action = Hashable
# A known tabular MDP: transitions[s][a] = [(probability, next_state, reward), ...].
Transitions = Mapping[State, Mapping[Action, Sequence[tuple[float, State, float]]]]


class _Terminal:
    """Sentinel next-state for episode ends: every option terminates there and its value is 0."""

    _instance: _Terminal | None = None

    def __new__(cls) -> _Terminal:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "TERMINAL"

    def __reduce__(self) -> str:
        return "TERMINAL"


TERMINAL = _Terminal()


# ---------------------------------------------------------------------------------------------
# JSON encoding of states. JSON has no tuples, and states are never lists (lists are unhashable),
# so a JSON list always decodes to a tuple. The TERMINAL sentinel is the only dict.

_TERMINAL_JSON = {"terminal": True}


def encode_state(state: State) -> Any:
    """Turn a state made of tuples/str/int/float/bool/None into a JSON-ready value.

    Raises :class:`~protocols.errors.WrongType` for a component of another type or a float that
    is not finite (JSON holds neither).
    """
    if state is TERMINAL:
        return dict(_TERMINAL_JSON)
    if isinstance(state, tuple):
        return [encode_state(item) for item in state]
    # Subclasses (enums, numpy float64) become the plain builtin, which hashes equal.
    if state is None or isinstance(state, bool):
        return state
    if isinstance(state, int):
        return int(state)
    if isinstance(state, float):
        if not math.isfinite(state):
            raise WrongType(f"state component {state!r} is not finite; JSON cannot hold it")
        return float(state)
    if isinstance(state, str):
        return str.__str__(state)
    if hasattr(state, "item") and callable(state.item):  # numpy scalar
        return encode_state(state.item())
    raise WrongType(
        f"cannot encode state component {state!r} of type {type(state).__name__}: "
        "use tuples of str/int/float/bool/None"
    )


def decode_state(value: Any) -> State:
    """Inverse of :func:`encode_state`.

    Raises :class:`~brain.core.errors.BadDocument` if ``value`` is not an encoded state.
    """
    if isinstance(value, list):
        return tuple(decode_state(item) for item in value)
    if isinstance(value, dict):
        if value == _TERMINAL_JSON:
            return TERMINAL
        raise BadDocument(f"not an encoded state: {value!r}")
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise BadDocument(f"not an encoded state: {value!r}")


# ---------------------------------------------------------------------------------------------


class OptionModel:
    """R^o(s) and discounted P^o(x|s) of one option, learned from experience.

    ``intrinsic`` is a second reward table learned like R^o from the intrinsic reward alone,
    when the learner asks for one (DECISIONS D3): the behaviour plans with R^o plus it, while
    the options' own Q^o, backing up through this model, see R^o only.
    """

    __slots__ = ("intrinsic", "reward", "transition")

    def __init__(self) -> None:
        self.reward: dict[State, float] = {}
        self.intrinsic: dict[State, float] = {}
        self.transition: dict[State, dict[State, float]] = {}

    def r(self, s: State) -> float:
        """Expected discounted reward R^o(s) (0 where unknown)."""
        return self.reward.get(s, 0.0)

    def r_intrinsic(self, s: State) -> float:
        """Expected discounted intrinsic reward (0 where unknown or not learned)."""
        return self.intrinsic.get(s, 0.0)

    def p(self, x: State, s: State) -> float:
        """Discounted probability P^o(x|s) of terminating in x when started in s."""
        row = self.transition.get(s)
        return row.get(x, 0.0) if row else 0.0

    def row(self, s: State) -> Mapping[State, float]:
        """The row P^o(.|s); sums to at most gamma."""
        return self.transition.get(s, {})

    def intra_option_update(
        self, s: State, reward: float, s_next: State, beta_next: float, alpha: float,
        gamma: float, intrinsic: float | None = None,
    ) -> None:
        """One-step intra-option model learning, SPS-98 eqs. (17)-(18), for one consistent step.

        The target is built from the ROW of ``s_next`` (pitfall 4), read before ``s``'s row is
        touched, so a self-loop (s_next == s) uses the old estimate. ``intrinsic``, if given,
        is learned into the intrinsic table by the same rule as ``reward`` into R^o.
        """
        cont = gamma * (1.0 - beta_next)
        _learn_reward(self.reward, s, reward, s_next, cont, alpha)
        if intrinsic is not None:
            _learn_reward(self.intrinsic, s, intrinsic, s_next, cont, alpha)

        next_row = self.transition.get(s_next) if cont else None
        target = [(x, cont * px) for x, px in next_row.items()] if next_row else []
        row = _decayed_row(self.transition, s, alpha)
        for x, tx in target:
            row[x] = row.get(x, 0.0) + alpha * tx
        if beta_next:
            row[s_next] = row.get(s_next, 0.0) + alpha * gamma * beta_next

    def smdp_update(
        self, s: State, ret: float, k: int, s_end: State, alpha: float, gamma: float
    ) -> None:
        """SMDP model learning, SPS-98 eqs. (15)-(16), after one execution started in ``s``.

        ``ret`` is the discounted return over the ``k`` steps, ``s_end`` the termination state.
        Uses ``P += alpha * (gamma**k * onehot(s_end) - P)`` (pitfall 5: scale, then add).
        Raises :class:`~protocols.errors.BadArgument` if ``k`` is below 1.
        """
        if k < 1:
            raise BadArgument(f"an option execution lasts at least one step, got k={k}")
        r_old = self.reward.get(s, 0.0)
        self.reward[s] = r_old + alpha * (ret - r_old)
        row = _decayed_row(self.transition, s, alpha)
        row[s_end] = row.get(s_end, 0.0) + alpha * gamma**k

    def backup(
        self, s: State, value: Callable[[State], float], intrinsic: bool = False
    ) -> float:
        """R^o(s) + sum_x P^o(x|s) value(x); no extra gamma, P is already discounted.

        ``value`` must give 0 for TERMINAL (the episode has ended there). ``intrinsic`` adds
        the intrinsic reward table to R^o.
        """
        total = self.reward.get(s, 0.0)
        if intrinsic:
            total += self.intrinsic.get(s, 0.0)
        row = self.transition.get(s)
        if row:
            for x, px in row.items():
                total += px * value(x)
        return total

    def to_json(self) -> dict[str, Any]:
        """The model as JSON data. Raises :class:`~protocols.errors.WrongType` if a state cannot
        be encoded (:func:`encode_state`)."""
        return {
            "reward": [[encode_state(s), v] for s, v in self.reward.items()],
            "intrinsic": [[encode_state(s), v] for s, v in self.intrinsic.items()],
            "transition": [
                [encode_state(s), [[encode_state(x), px] for x, px in row.items()]]
                for s, row in self.transition.items()
            ],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> OptionModel:
        """Inverse of :meth:`to_json`. Raises :class:`~brain.core.errors.BadDocument` if
        ``data`` is malformed."""
        model = cls()
        try:
            for s, v in data["reward"]:
                model.reward[decode_state(s)] = float(v)
            for s, v in data["intrinsic"]:
                model.intrinsic[decode_state(s)] = float(v)
            for s, row in data["transition"]:
                model.transition[decode_state(s)] = {decode_state(x): float(px) for x, px in row}
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise BadDocument(f"malformed option model: {exc}") from exc
        return model


def _learn_reward(
    table: dict[State, float], s: State, reward: float, s_next: State, cont: float, alpha: float
) -> None:
    """R(s) += alpha (r + gamma (1 - beta(s')) R(s') - R(s)), eq. (17); ``cont`` is the
    gamma (1 - beta(s')) factor."""
    r_old = table.get(s, 0.0)
    r_next = table.get(s_next, 0.0) if cont else 0.0
    table[s] = r_old + alpha * (reward + cont * r_next - r_old)


def _decayed_row(
    table: dict[State, dict[State, float]], s: State, alpha: float
) -> dict[State, float]:
    """``s``'s row of P^o (made if new) with every entry scaled by ``1 - alpha``: the "scale"
    half of a model update, before its target is added in."""
    row = table.get(s)
    if row is None:
        row = table[s] = {}
    keep = 1.0 - alpha
    for x in row:
        row[x] *= keep
    return row


# ---------------------------------------------------------------------------------------------
# Ground truth on a known MDP.


def primitive_model(transitions: Transitions, action: Action, gamma: float) -> OptionModel:
    """Exact model of a primitive action: R = E[r], P = gamma * p(x|s,a) (SPS footnote 3)."""
    model = OptionModel()
    for s, by_action in transitions.items():
        outcomes = by_action.get(action)
        if not outcomes:
            continue
        model.reward[s] = sum(p * r for p, _, r in outcomes)
        row: dict[State, float] = {}
        for p, x, _ in outcomes:
            row[x] = row.get(x, 0.0) + gamma * p
        model.transition[s] = row
    return model


def exact_option_model(
    transitions: Transitions,
    policy: Callable[[State], Action],
    beta: Callable[[State], float],
    gamma: float,
    states: Iterable[State] | None = None,
    tol: float = 1e-12,
    max_iter: int = 100_000,
) -> OptionModel:
    """True model of a deterministic Markov option by iterating the intra-option Bellman equations.

    ``states`` (default: every state of ``transitions``) are the start states to model.
    Raises :class:`~protocols.errors.UnknownName` if ``transitions`` has no outcomes for a start
    state, or a state the option reaches, under the action its policy takes there.
    """
    starts = list(transitions if states is None else states)
    reward = {s: 0.0 for s in starts}
    trans: dict[State, dict[State, float]] = {s: {} for s in starts}
    for _ in range(max_iter):
        delta = 0.0
        new_r: dict[State, float] = {}
        new_p: dict[State, dict[State, float]] = {}
        for s in starts:
            r_s = 0.0
            row: dict[State, float] = {}
            try:
                outcomes = transitions[s][policy(s)]
            except KeyError:
                raise UnknownName(f"transitions have no outcomes for state {s!r} under action "
                                  f"{policy(s)!r}") from None
            for prob, x, rew in outcomes:
                b = beta(x)
                r_s += prob * (rew + gamma * (1.0 - b) * reward.get(x, 0.0))
                if b:
                    row[x] = row.get(x, 0.0) + prob * gamma * b
                if b < 1.0:
                    for y, py in trans.get(x, {}).items():
                        row[y] = row.get(y, 0.0) + prob * gamma * (1.0 - b) * py
            new_r[s], new_p[s] = r_s, row
            delta = max(delta, abs(r_s - reward[s]))
            keys = row.keys() | trans[s].keys()
            delta = max(delta, max((abs(row.get(k, 0.0) - trans[s].get(k, 0.0)) for k in keys),
                                   default=0.0))
        reward, trans = new_r, new_p
        if delta < tol:
            break
    model = OptionModel()
    model.reward, model.transition = reward, trans
    return model


def value_iteration(
    states: Iterable[State],
    models: Sequence[OptionModel],
    available: Callable[[State, int], bool] | None = None,
    beta: Callable[[State], float] | None = None,
    terminal_value: float = 0.0,
    tol: float = 1e-10,
    max_iter: int = 100_000,
) -> dict[State, list[float]]:
    """Synchronous value iteration with option models, SPS-98 eq. (12) in action-value form.

    Q(s,c) = R^c(s) + sum_x P^c(x|s) U(x) with U(x) = beta(x)*terminal_value + (1-beta(x)) *
    max_{c' available at x} Q(x,c'). With ``beta`` None this is plain SMDP planning; with the
    termination function of an option o and terminal_value = lambda^o it gives Q*^o, the target
    of the option's intra-option Q-learning (paper Fig. 1). TERMINAL is worth 0.
    """
    states = list(states)
    n = len(models)
    avail = available or (lambda s, c: True)
    q = {s: [0.0] * n for s in states}

    def u(x: State) -> float:
        if x is TERMINAL:
            return 0.0
        b = beta(x) if beta else 0.0
        row = q.get(x)
        v = max((row[c] for c in range(n) if avail(x, c)), default=0.0) if row else 0.0
        return b * terminal_value + (1.0 - b) * v

    for _ in range(max_iter):
        values = {x: u(x) for x in states}
        delta = 0.0
        for s in states:
            row = q[s]
            for c, model in enumerate(models):
                if not avail(s, c):
                    continue
                new = model.backup(s, lambda x, v=values: v.get(x, 0.0))  # TERMINAL: 0
                delta = max(delta, abs(new - row[c]))
                row[c] = new
        if delta < tol:
            break
    return q
