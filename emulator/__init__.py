"""A socket-level Sony Aibo ERS-7 emulator in the paper's 4 ft x 4 ft play room.

``Emulator`` serves URBI 1.0 (URBI for Aibo rev 153) on TCP, backed by the seeded ``World``::

    from emulator import Emulator

    with Emulator(seed=0, lockstep=True) as emu:
        ...                      # connect to emu.address with any URBI client
        emu.advance(320)         # ten 32 ms work cycles of robot time

The names below are imported on first use, so that ``emulator.options`` (what a parent needs to
start ``python -m emulator.cli`` as a child) loads without the simulation, numpy and OpenCV.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from emulator.clock import CYCLE_MS, LockstepClock, RealTimeClock
    from emulator.urbi.server import DEFAULT_PORT, Emulator
    from emulator.world.simulation import World

__all__ = ["CYCLE_MS", "DEFAULT_PORT", "Emulator", "LockstepClock", "RealTimeClock", "World"]

_HOMES = {
    "CYCLE_MS": "emulator.clock",
    "LockstepClock": "emulator.clock",
    "RealTimeClock": "emulator.clock",
    "DEFAULT_PORT": "emulator.urbi.server",
    "Emulator": "emulator.urbi.server",
    "World": "emulator.world.simulation",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'emulator' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value
