"""aibo_driver: one Robot API for a Sony Aibo ERS-7, over URBI, in SI units and robot time.

    >>> import aibo_driver
    >>> with aibo_driver.connect("emulator://?lockstep=1") as robot:   # doctest: +SKIP
    ...     robot.motors_on()
    ...     robot.head(pan=0.3)
    ...     robot.advance(0.5)
    ...     robot.sensors().joints["headPan"]

The Robot offers streams (``sensors()``, ``camera()``,
``audio()``), commands (``set_joints``, ``head``, ``walk``/``stop``, ``set_led``,
``play_sound``, ``motors_on``/``motors_off``), safety (limits, command expiry, latched e-stop,
rate limit, reconnect that never resumes motion), the robot clock and lockstep ``advance()``.
"""

from .api import RobotAPI
from .clock import RobotClock
from .errors import (
    AiboError,
    BadUrl,
    CommandRejected,
    CorruptFrame,
    EStopActive,
    InvalidCommand,
    LinkLost,
    PersistentError,
    ProtocolVersionError,
    RetryableError,
    RobotBusy,
    Timeout,
    Unsupported,
)
from .robot import Robot, connect
from .types import AudioChunk, CameraFrame, LinkStats, SensorFrame

__all__ = [
    "AiboError",
    "AudioChunk",
    "BadUrl",
    "CameraFrame",
    "CommandRejected",
    "CorruptFrame",
    "EStopActive",
    "InvalidCommand",
    "LinkLost",
    "LinkStats",
    "PersistentError",
    "ProtocolVersionError",
    "RetryableError",
    "Robot",
    "RobotAPI",
    "RobotBusy",
    "RobotClock",
    "SensorFrame",
    "Timeout",
    "Unsupported",
    "connect",
]
