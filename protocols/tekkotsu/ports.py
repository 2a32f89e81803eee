"""Tekkotsu's network servers and their default ports (``project/ms/config/tekkotsu.xml``).

Facts: ``aibo-remote-interfaces.md`` section 2.1. Every server serves one client at a time
and listens again after it leaves (section 2.8b).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from protocols.errors import UnknownName

__all__ = [
    "AIBO3D",
    "CONSOLE",
    "CONTROLLER_GUI",
    "DEPTHCAM",
    "ESTOP",
    "HEAD",
    "MICROPHONE",
    "MOTION_CONSOLE",
    "MOTION_STDERR",
    "OPENR_CONSOLE",
    "PORTS",
    "RAWCAM",
    "REGIONCAM",
    "SEGCAM",
    "SPEAKER",
    "STDERR",
    "STEWART",
    "WALK",
    "WATCHABLE_MEMORY",
    "WORLD_STATE",
    "WORLD_STATE_PIDS",
    "Port",
    "port",
]

CONSOLE = 10001
STDERR = 10002
MOTION_CONSOLE = 10003
MOTION_STDERR = 10004
RAWCAM = 10011
SEGCAM = 10012
REGIONCAM = 10013
DEPTHCAM = 10014
CONTROLLER_GUI = 10020
WORLD_STATE = 10031
WORLD_STATE_PIDS = 10032
WALK = 10050
AIBO3D = 10051
HEAD = 10052
ESTOP = 10053
STEWART = 10055
WATCHABLE_MEMORY = 10061
MICROPHONE = 10070
SPEAKER = 10071
OPENR_CONSOLE = 59000


@dataclass(frozen=True, slots=True)
class Port:
    """One server: its default port, transport(s) (the first is the default) and direction."""

    name: str
    number: int
    transports: tuple[Literal["tcp", "udp"], ...]
    direction: Literal["robot->pc", "pc->robot", "both"]
    description: str


PORTS: tuple[Port, ...] = (
    Port(
        "console", CONSOLE, ("tcp",), "both", "console sout; '!msg ...' lines become TextMsgEvents"
    ),
    Port("stderr", STDERR, ("tcp",), "robot->pc", "serr, blocking"),
    Port("motion_console", MOTION_CONSOLE, ("tcp",), "both", "motion process console"),
    Port("motion_stderr", MOTION_STDERR, ("tcp",), "robot->pc", "motion process stderr"),
    Port("rawcam", RAWCAM, ("udp", "tcp"), "robot->pc", "RawCamServer images"),
    Port("segcam", SEGCAM, ("udp",), "robot->pc", "segmented (RLE) images"),
    Port("regioncam", REGIONCAM, ("tcp",), "robot->pc", "region lists"),
    Port("depthcam", DEPTHCAM, ("tcp",), "robot->pc", "depth images (not on an Aibo)"),
    Port("controller_gui", CONTROLLER_GUI, ("tcp",), "both", "ControllerGUI text menu protocol"),
    Port("world_state", WORLD_STATE, ("tcp",), "robot->pc", "WorldStateSerializer packets"),
    Port("world_state_pids", WORLD_STATE_PIDS, ("tcp",), "robot->pc", "PID gains"),
    Port("walk", WALK, ("tcp",), "pc->robot", "WalkController 5-byte commands"),
    Port("aibo3d", AIBO3D, ("tcp",), "pc->robot", "historical joint writer (not in Tekkotsu 4)"),
    Port("head", HEAD, ("tcp",), "pc->robot", "HeadController 5-byte commands"),
    Port("estop", ESTOP, ("tcp",), "both", "EStopController text lines"),
    Port("stewart", STEWART, ("tcp",), "pc->robot", "Stewart platform"),
    Port("watchable_memory", WATCHABLE_MEMORY, ("tcp",), "both", "watchable-memory monitor"),
    Port("microphone", MICROPHONE, ("tcp",), "robot->pc", "MicrophoneServer PCM frames"),
    Port("speaker", SPEAKER, ("tcp",), "pc->robot", "SpeakerServer PCM frames"),
    Port("openr_console", OPENR_CONSOLE, ("tcp",), "robot->pc", "OPEN-R system console (cout)"),
)

_BY_NAME = {p.name: p for p in PORTS}


def port(name: str) -> Port:
    """The server called ``name`` (``"world_state"``, ``"rawcam"``...); raises
    :class:`~protocols.errors.UnknownName`."""
    try:
        return _BY_NAME[name]
    except (KeyError, TypeError):
        raise UnknownName(
            f"no Tekkotsu server named {name!r}; the servers are {list(_BY_NAME)}"
        ) from None
