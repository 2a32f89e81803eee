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
``connect()`` also opens ``link://HOST:PORT`` (a robot shared by ``aibo serve``) and
``replay://FILE.mcap`` (a recording) behind the same API. Every error is an
:class:`AiboError`, either a :class:`RetryableError` or a :class:`PersistentError`.
"""

from aibo_driver.api import RobotAPI
from aibo_driver.base import StreamingRobot
from aibo_driver.clock import RobotClock
from aibo_driver.errors import (
    AiboError,
    BadArgument,
    BadRecording,
    BadUrl,
    CommandRejected,
    CorruptFrame,
    EStopActive,
    InvalidCommand,
    LeaseHeld,
    LinkLost,
    LinkRefused,
    LinkServerLost,
    LinkStale,
    LinkVersionError,
    MissingExtra,
    PersistentError,
    ProtocolError,
    ProtocolVersionError,
    RetryableError,
    RobotBusy,
    Timeout,
    UnknownName,
    Unsupported,
    WrongState,
    WrongType,
)
from aibo_driver.robot import Robot, connect
from aibo_driver.types import AudioChunk, CameraFrame, LinkStats, SensorFrame

__all__ = [
    "AiboError",
    "AudioChunk",
    "BadArgument",
    "BadRecording",
    "BadUrl",
    "CameraFrame",
    "CommandRejected",
    "CorruptFrame",
    "EStopActive",
    "InvalidCommand",
    "LeaseHeld",
    "LinkLost",
    "LinkRefused",
    "LinkServerLost",
    "LinkStale",
    "LinkStats",
    "LinkVersionError",
    "MissingExtra",
    "PersistentError",
    "ProtocolError",
    "ProtocolVersionError",
    "RetryableError",
    "Robot",
    "RobotAPI",
    "RobotBusy",
    "RobotClock",
    "SensorFrame",
    "StreamingRobot",
    "Timeout",
    "UnknownName",
    "Unsupported",
    "WrongState",
    "WrongType",
    "connect",
]
