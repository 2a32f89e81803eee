"""The play room as a pure, seeded simulation stepped in robot time (no sockets, threads or clocks).

:class:`World` (``simulation``) composes the robot and the room: the robot's joints, gait and
postures (``body``) and its sensors (``sensing``); the room's constants (``config``), its pose
maths and ray casts (``geometry``), the planar physics of the robot and the ball (``room``). It
renders the camera (``camera``) and the microphones (``audio``), and runs the experimenter's
script (``experimenter``).
"""

from emulator.world.config import RoomConfig
from emulator.world.simulation import World

__all__ = ["RoomConfig", "World"]
