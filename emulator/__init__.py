"""A socket-level Sony Aibo ERS-7 emulator in the paper's 4 ft x 4 ft play room.

``Emulator`` serves URBI 1.0 (URBI for Aibo rev 153) on TCP, backed by the seeded ``World``::

    from emulator import Emulator

    with Emulator(seed=0, lockstep=True) as emu:
        ...                      # connect to emu.address with any URBI client
        emu.advance(320)         # ten 32 ms work cycles of robot time
"""

from emulator.clock import CYCLE_MS, LockstepClock, RealTimeClock
from emulator.urbi.server import DEFAULT_PORT, Emulator
from emulator.world.simulation import World

__all__ = ["CYCLE_MS", "DEFAULT_PORT", "Emulator", "LockstepClock", "RealTimeClock", "World"]
