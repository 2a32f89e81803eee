"""Recording every stream of a robot to MCAP: :class:`Recorder` and the format names, from
:mod:`aibo_driver.recording.messages` (where the whole recorder lives until it moves back here)."""

from aibo_driver.recording.messages import *  # noqa: F403
from aibo_driver.recording.messages import __all__  # noqa: F401
