"""The playroom of Singh, Barto & Chentanez (NIPS 2004) as a Gymnasium environment.

A ``size`` x ``size`` grid holds a light switch, a blue and a red block (music on / off), a ball, a
bell and a toy monkey. The agent has an eye, a hand and a visual marker; it observes what is under
each of them, whether the light is on, whether music plays, and whether the bell / the monkey
sounded on this step. Actions (imrl-options.md §1.3): move the eye to the hand, to the marker, one
cell N/S/E/W or to a random object; move the hand or the marker to the eye; and ``interact``, the
object action available when eye and hand are on the same object:

- switch: toggles the light;
- blue / red block: music on / off; blocks only work, and only show their colour, in the light;
- ball: kicked in a straight line to the marker; if the marker is on an object the ball hits it
  and stops just before it, and if that object is the bell, the bell rings (for one step);
- the monkey cries out when the bell rings while music is on and the room is dark.

Salient events come in ``info["events"]``: light_on, light_off, music_on, music_off, bell,
monkey. The reward is ``monkey_reward`` when the monkey cries, else 0. The run never ends by
itself unless ``terminate_on_monkey``; ``max_steps`` truncates it. The objects' cells come from
the ``layout`` seed (one fixed room, so skills learned in it transfer to a fresh run in it);
``reset(seed=...)`` places the eye, hand and marker.

The module needs the ``[gym]`` extra: importing it without gymnasium raises
:class:`~protocols.extras.MissingExtra`, which names it.
"""

from __future__ import annotations

import operator
from typing import Any, ClassVar, NamedTuple

import numpy as np

from brain.core.imrl import IMRLParams
from protocols.errors import BadArgument, WrongState, WrongType
from protocols.extras import MissingExtra

try:
    import gymnasium as gym
    from gymnasium import spaces
except ModuleNotFoundError as err:  # the [gym] extra
    raise MissingExtra("gym", "gymnasium", "brain.playroom2004") from err

ACTIONS = (
    "eye_to_hand", "eye_to_marker", "eye_north", "eye_south", "eye_east", "eye_west",
    "eye_to_random_object", "hand_to_eye", "marker_to_eye", "interact",
)
(EYE_TO_HAND, EYE_TO_MARKER, EYE_N, EYE_S, EYE_E, EYE_W, EYE_TO_RANDOM, HAND_TO_EYE,
 MARKER_TO_EYE, INTERACT) = range(len(ACTIONS))

# What a sensor can see. GRAY_BLOCK is either block in the dark.
SEEN = ("nothing", "switch", "blue_block", "red_block", "ball", "bell", "monkey", "gray_block")
NOTHING, SWITCH, BLUE, RED, BALL, BELL, MONKEY, GRAY_BLOCK = range(len(SEEN))
OBJECTS = (SWITCH, BLUE, RED, BALL, BELL, MONKEY)
EVENTS = ("light_on", "light_off", "music_on", "music_off", "bell", "monkey")

_N_SEEN = len(SEEN)
_MOVES = {EYE_N: (-1, 0), EYE_S: (1, 0), EYE_E: (0, 1), EYE_W: (0, -1)}


class PlayroomObs(NamedTuple):
    eye: int  # index into SEEN
    hand: int
    marker: int
    light: bool
    music: bool
    bell: bool  # rang on the last step
    monkey: bool  # cried on the last step


def encode(obs: PlayroomObs) -> int:
    code = (obs.eye * _N_SEEN + obs.hand) * _N_SEEN + obs.marker
    for flag in obs[3:]:
        code = code * 2 + int(flag)
    return code


def decode(code: int) -> PlayroomObs:
    """The observation an int of the observation space stands for (inverse of :func:`encode`).

    Raises :class:`~protocols.errors.BadArgument` if ``code`` is not in [0, N_OBSERVATIONS).
    """
    if not 0 <= code < N_OBSERVATIONS:
        raise BadArgument(f"not a playroom observation: {code} (they are 0..{N_OBSERVATIONS - 1})")
    flags = []
    for _ in range(4):
        code, bit = divmod(code, 2)
        flags.append(bool(bit))
    code, marker = divmod(code, _N_SEEN)
    eye, hand = divmod(code, _N_SEEN)
    light, music, bell, monkey = reversed(flags)
    return PlayroomObs(eye, hand, marker, light, music, bell, monkey)


N_OBSERVATIONS = _N_SEEN**3 * 16

# IMRL settings measured to learn every playroom event within ~40k steps (DECISIONS.md D13):
# optimistic behaviour values to find the compound events, the normalised prediction so that
# mastered light toggling stops paying (pitfall 6), and options interrupted after 20 steps.
PLAYROOM_PARAMS = IMRLParams(alpha=0.2, q_init=0.5, normalise_prediction=True,
                             max_option_steps=20)


class PlayroomEnv(gym.Env[int, int]):
    """The 2004 playroom; observations are ints (see :func:`decode`)."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(
        self,
        size: int = 5,
        monkey_reward: float = 1.0,
        terminate_on_monkey: bool = False,
        max_steps: int | None = None,
        layout: int | None = 0,
        render_mode: str | None = None,
    ) -> None:
        """Raises :class:`~protocols.errors.BadArgument` if ``size`` is below 3, ``max_steps``
        below 1, or ``render_mode`` neither None nor "ansi"."""
        if size < 3:
            raise BadArgument(f"size must be >= 3 to hold six objects, got {size}")
        if max_steps is not None and max_steps < 1:
            raise BadArgument(f"max_steps must be >= 1 or None, got {max_steps}")
        if render_mode not in (None, "ansi"):
            raise BadArgument(f"unsupported render_mode {render_mode!r}")
        self.size = size
        self.monkey_reward = float(monkey_reward)
        self.terminate_on_monkey = terminate_on_monkey
        self.max_steps = max_steps
        self.layout = layout
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = spaces.Discrete(N_OBSERVATIONS)
        self._where: dict[int, tuple[int, int]] = {}  # object -> cell
        self._at: dict[tuple[int, int], int] = {}  # cell -> object
        self._eye = self._hand = self._marker = (0, 0)
        self._light = self._music = False
        self._steps = 0

    # -- Gymnasium API ---------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        super().reset(seed=seed)
        cells = [(r, c) for r in range(self.size) for c in range(self.size)]
        # One fixed room (the 2004 setting) unless layout is None: then a new room per reset.
        layout_rng = self.np_random if self.layout is None else np.random.default_rng(self.layout)
        order = layout_rng.permutation(len(cells))
        self._where = {obj: cells[int(i)] for obj, i in zip(OBJECTS, order, strict=False)}
        self._at = {cell: obj for obj, cell in self._where.items()}
        self._eye, self._hand, self._marker = (cells[self._randint(len(cells))] for _ in range(3))
        self._light = self._music = False
        self._steps = 0
        return self._observe(False, False), {"events": frozenset()}

    def step(self, action: int) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Take ``action`` (an index into ACTIONS); Gymnasium's (obs, reward, terminated,
        truncated, info), with the salient events in ``info["events"]``.

        Raises :class:`~protocols.errors.WrongType` if ``action`` is not an int,
        :class:`~protocols.errors.BadArgument` if it is not an action, and
        :class:`~protocols.errors.WrongState` before the first :meth:`reset`.
        """
        if not self._where:
            raise WrongState("call reset() before step(): the room has no objects yet")
        try:
            action = operator.index(action)
        except TypeError:
            raise WrongType(f"playroom actions are ints, got {action!r}") from None
        if not 0 <= action < len(ACTIONS):
            raise BadArgument(f"invalid playroom action {action}: they are 0..{len(ACTIONS) - 1}")
        events: list[str] = []
        bell = monkey = False
        if action == EYE_TO_HAND:
            self._eye = self._hand
        elif action == EYE_TO_MARKER:
            self._eye = self._marker
        elif action in _MOVES:
            dr, dc = _MOVES[action]
            r, c = self._eye
            self._eye = (min(max(r + dr, 0), self.size - 1), min(max(c + dc, 0), self.size - 1))
        elif action == EYE_TO_RANDOM:
            self._eye = self._where[OBJECTS[self._randint(len(OBJECTS))]]
        elif action == HAND_TO_EYE:
            self._hand = self._eye
        elif action == MARKER_TO_EYE:
            self._marker = self._eye
        elif self._eye == self._hand:  # INTERACT
            bell = self._interact(self._at.get(self._eye), events)
            monkey = bell and self._music and not self._light
            if monkey:
                events.append("monkey")
        self._steps += 1
        reward = self.monkey_reward if monkey else 0.0
        terminated = monkey and self.terminate_on_monkey
        truncated = self.max_steps is not None and self._steps >= self.max_steps
        obs = self._observe(bell, monkey)
        return obs, reward, terminated, truncated, {"events": frozenset(events)}

    @property
    def object_cells(self) -> dict[str, tuple[int, int]]:
        """(row, col) of every object, by its SEEN name."""
        return {SEEN[obj]: cell for obj, cell in self._where.items()}

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        glyph = {SWITCH: "S", BLUE: "B", RED: "R", BALL: "o", BELL: "b", MONKEY: "M"}
        lines = []
        for r in range(self.size):
            row = ""
            for c in range(self.size):
                cell = (r, c)
                mark = "".join(t for t, p in (("e", self._eye), ("h", self._hand),
                                              ("m", self._marker)) if p == cell)
                row += f"{glyph.get(self._at.get(cell), '.')}{mark:<3}"
            lines.append(row)
        light, music = ("on" if flag else "off" for flag in (self._light, self._music))
        lines.append(f"light={light} music={music}")
        return "\n".join(lines) + "\n"

    # -- internals -------------------------------------------------------------------------------

    def _randint(self, n: int) -> int:
        return min(int(self.np_random.random() * n), n - 1)

    def _interact(self, obj: int | None, events: list[str]) -> bool:
        """Apply the object action; returns whether the bell rang."""
        if obj == SWITCH:
            self._light = not self._light
            events.append("light_on" if self._light else "light_off")
        elif obj == BLUE and self._light and not self._music:
            self._music = True
            events.append("music_on")
        elif obj == RED and self._light and self._music:
            self._music = False
            events.append("music_off")
        elif obj == BALL and self._kick():
            events.append("bell")
            return True
        return False

    def _kick(self) -> bool:
        """Kick the ball towards the marker; returns whether it hit the bell.

        The ball lands on the marker's cell, or, if an object is there, on the last free cell of
        the straight line before it (it hits that object: the bell rings if it is the bell).
        """
        start = self._where[BALL]
        if self._marker == start:
            return False
        (r0, c0), (r1, c1) = start, self._marker
        length = max(abs(r1 - r0), abs(c1 - c0))
        target = self._at.get(self._marker)
        for k in range(length if target is None else length - 1, 0, -1):
            cell = (r0 + round(k * (r1 - r0) / length), c0 + round(k * (c1 - c0) / length))
            if cell not in self._at:
                del self._at[start]
                self._at[cell] = BALL
                self._where[BALL] = cell
                break
        return target == BELL

    def _seen(self, cell: tuple[int, int]) -> int:
        obj = self._at.get(cell, NOTHING)
        if obj in (BLUE, RED) and not self._light:
            return GRAY_BLOCK
        return obj

    def _observe(self, bell: bool, monkey: bool) -> int:
        return encode(PlayroomObs(self._seen(self._eye), self._seen(self._hand),
                                  self._seen(self._marker), self._light, self._music, bell,
                                  monkey))
