"""The play room as a pure, seeded simulation stepped in robot time (no sockets, threads or clocks).

:class:`World` (``simulation``) composes the robot's body and the room (``room``: geometry, the
ball, the speaker box, ray casts), renders the camera (``camera``) and the microphones
(``audio``), and runs the experimenter's script (``experimenter``).
"""

from emulator.world.room import RoomConfig
from emulator.world.simulation import World

__all__ = ["RoomConfig", "World"]
