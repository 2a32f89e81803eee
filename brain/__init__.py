"""IMRL brain: tabular options learned intra-option, the IMRL agent, and parameter hill-climbing.

Environment-agnostic core (hashable states, named salient events, discrete primitive actions):
:class:`IMRLAgent` with :class:`IMRLParams` (paper Fig. 2), :class:`SkillKB` and :class:`Option`
(the options and their learning rules, Fig. 1), :class:`OptionModel` (R^o, discounted P^o), and
:class:`HillClimber` (tuning one option parameter, Fig. 8). :class:`BadDocument`: a saved
document that cannot be loaded (the other errors are the generic ones of :mod:`protocols.errors`).
``brain.playroom2004`` holds the 2004 playroom as a Gymnasium environment. Choices the papers
leave open: ``brain/core/DECISIONS.md``.
"""

from brain.core.errors import BadDocument
from brain.core.hillclimb import HillClimber
from brain.core.imrl import IMRLAgent, IMRLParams, OptionCreated, SalientEvent
from brain.core.models import TERMINAL, OptionModel
from brain.core.options import Option, SkillKB

__all__ = [
    "TERMINAL",
    "BadDocument",
    "HillClimber",
    "IMRLAgent",
    "IMRLParams",
    "Option",
    "OptionCreated",
    "OptionModel",
    "SalientEvent",
    "SkillKB",
]
