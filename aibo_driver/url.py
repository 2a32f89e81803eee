"""Robot URLs, every scheme :func:`aibo_driver.connect` opens, parsed here and nowhere else.

* ``urbi://host[:port]`` and ``emulator://[?seed=&light=&speed=&lockstep=...]``: URBI robots,
  :func:`parse_url` -> :class:`RobotUrl`;
* ``tekkotsu://host[:port][?layout=4.0|2005]``: a robot running Tekkotsu (CMU), ``port`` being
  its ControllerGUI port (default 10020; every other server is shifted by the same offset, as
  the emulator's ``--port-offset`` does), and ``emulator://?firmware=tekkotsu``, an embedded
  emulator serving Tekkotsu: :func:`parse_url` -> :class:`RobotUrl` with ``firmware="tekkotsu"``;
* ``link://HOST[:PORT][?keys=DIR&client=NAME&name=LABEL]``: a robot shared by ``aibo serve``,
  :func:`parse_link_url` -> :class:`LinkUrl`;
* ``replay://PATH[?speed=1|max|X]``: a recording (a file, or a directory or glob of segments),
  :func:`parse_replay_url` -> :class:`ReplayUrl`.

The URBI schemes may carry ``lockstep=1`` (an ``urbi://`` URL pointing at a stand-alone emulator
started with lockstep), with ``pipeline=1`` (lockstep only: the robot computes the next cycle
while the brain handles this one, so commands take effect one cycle later; ``emulator://`` then
runs the emulator in a child process, unless ``process=0``), and driver options ``expiry``
(command expiry, s), ``stale`` (real time only: seconds without data from the robot after which
commands raise :class:`~aibo_driver.errors.LinkStale`, 0 for never; default 0.3), ``frames=fetch``
(lockstep only: the emulator takes each cycle's frame without sending it, and the driver fetches
the frames an observation's ball reads, byte for byte the ones a stream sends), ``camera``
(``jpeg``, ``YCbCr`` or ``off``) with ``resolution`` (0, 1, 2) and ``fps`` (camera frames per
second; default: one per 32 ms work cycle, which an 802.11b link may not carry). The other
``emulator://`` query keys are the emulator's options; they are kept as text in
:attr:`RobotUrl.emulator` and checked by the module that starts the emulator
(:mod:`aibo_driver.urbi.embedded`), since the driver imports the emulator nowhere else.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import SplitResult, parse_qsl, unquote, urlsplit

from aibo_driver.errors import BadUrl
from aibo_driver.safety import DEFAULT_STALE
from protocols import ers7

__all__ = [
    "CLIENT_KEY",
    "FIRMWARES",
    "LINK_PORT",
    "ROBOT_SCHEMES",
    "SCHEMES",
    "TEKKOTSU_PORT",
    "URBI_PORT",
    "URBI_SCHEMES",
    "LinkUrl",
    "ReplayUrl",
    "RobotUrl",
    "parse_link_url",
    "parse_replay_url",
    "parse_url",
    "scheme_of",
]

URBI_PORT = 54000
TEKKOTSU_PORT = 10020  # the ControllerGUI's (protocols.tekkotsu.ports.CONTROLLER_GUI)
LINK_PORT = 5555  # aibo serve's default
#: Schemes whose robot is an URBI connection (parsed here into a :class:`RobotUrl`).
URBI_SCHEMES = ("urbi", "emulator")
#: Schemes a :class:`RobotUrl` describes: the URBI ones and a Tekkotsu robot.
ROBOT_SCHEMES = (*URBI_SCHEMES, "tekkotsu")
#: Every scheme :func:`aibo_driver.connect` opens.
SCHEMES = (*ROBOT_SCHEMES, "link", "replay")
FIRMWARES = ("urbi", "tekkotsu")
_DRIVER_KEYS = {"expiry", "stale", "camera", "resolution", "fps"}
_URBI_KEYS = {"lockstep", "pipeline", "frames"}
_TEKKOTSU_KEYS = {"lockstep", "layout"}  # layout: the WorldState layout ("4.0" or "2005")
_LINK_KEYS = {"keys", "client", "name"}
_LINK_HELP = "use link://HOST[:PORT][?keys=DIR&client=NAME&name=LABEL] (default port 5555)"
_REPLAY_HELP = (
    "use replay://PATH.mcap, replay://DIR (its segments) or replay://GLOB, "
    "[?speed=1|max|X] with 0 < X <= 1000"
)
_REPLAY_MAX_SPEED = 1000.0
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off", ""}
CLIENT_KEY = "client"  # DIR/client.key_secret, made by `aibo keys DIR`


@dataclass(frozen=True, slots=True)
class RobotUrl:
    """A parsed ``urbi://``, ``tekkotsu://`` or ``emulator://`` URL. ``emulator`` holds the
    emulator's options as the query gave them (text; checked when the emulator starts);
    ``process``: run it as a child process (``python -m emulator.cli``) instead of a thread.
    ``firmware`` is what the robot speaks (``"urbi"`` or ``"tekkotsu"``); ``layout`` the
    WorldState layout a Tekkotsu robot sends (``"4.0"``, or ``"2005"`` as Pyro reads it)."""

    text: str
    scheme: str
    host: str
    port: int
    lockstep: bool = False
    expiry: float = 0.5
    stale: float | None = DEFAULT_STALE  # s of silence before commands raise; None: never
    camera: str = "jpeg"  # "jpeg" | "YCbCr" | "off"
    resolution: int = 0
    fps: float | None = None  # None: one frame per work cycle
    emulator: dict[str, str] = field(default_factory=dict)
    pipeline: bool = False  # lockstep: prefetch the next cycle (commands act one cycle later)
    frames: str = "stream"  # "stream" | "fetch" (lockstep: frames stay on the robot until read)
    process: bool = False
    firmware: str = "urbi"
    layout: str = "4.0"


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed ``link://`` URL."""

    text: str
    host: str
    port: int
    keys: Path | None = None
    client: str = CLIENT_KEY
    name: str = ""

    @property
    def endpoint(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp://{host}:{self.port}"


@dataclass(frozen=True, slots=True)
class ReplayUrl:
    """A parsed ``replay://`` URL: the recording's path and the speed (None: as fast as the
    caller advances, i.e. lockstep)."""

    text: str
    path: str
    speed: float | None = 1.0


def _flag(url: str, key: str, value: str) -> bool:
    """A query switch: ``1``/``true``/``yes``/``on`` or ``0``/``false``/``no``/``off``/empty.

    Raises :class:`BadUrl` naming ``key`` for anything else.
    """
    low = value.lower()
    if low in _TRUE:
        return True
    if low in _FALSE:
        return False
    raise BadUrl(url, f"{key}={value!r} is not 0 or 1")


def _number(url: str, key: str, value: str, kind: type) -> float | int:
    try:
        out = kind(value)
    except ValueError:
        raise BadUrl(url, f"{key}={value!r} is not a number") from None
    if out != out or out < 0:  # NaN or negative
        raise BadUrl(url, f"{key}={value!r} must be >= 0")
    return out


def _query(url: str, parts: SplitResult, known: set[str] | None, hint: str = "") -> dict[str, str]:
    """The query of ``url`` as ``{key: text}``; a key given twice, or one not in ``known``
    (None: any), is a :class:`BadUrl`."""
    tail = f"; {hint}" if hint else ""
    query: dict[str, str] = {}
    for key, value in parse_qsl(parts.query, keep_blank_values=True):
        if key in query:
            raise BadUrl(url, f"{key} given twice{tail}")
        query[key] = value
    unknown = sorted(set(query) - known) if known is not None else []
    if unknown:
        known_list = sorted(known or ())
        raise BadUrl(url, f"unknown option(s) {', '.join(unknown)}; known: {known_list}{tail}")
    return query


def _host_port(url: str, parts: SplitResult, default: int, hint: str = "") -> tuple[str, int]:
    """``(host, port)`` of a ``scheme://HOST[:PORT]`` URL with no path."""
    tail = f"; {hint}" if hint else ""
    if not parts.hostname:
        raise BadUrl(url, f"no host{tail}")
    try:
        port = parts.port or default
    except ValueError:
        raise BadUrl(url, f"bad port{tail}") from None
    if parts.path not in ("", "/"):
        raise BadUrl(url, f"unexpected path {parts.path!r}{tail}")
    return parts.hostname, port


def scheme_of(text: str) -> str:
    """The scheme of any robot URL :func:`aibo_driver.connect` opens (lower case).

    Raises :class:`BadUrl` for an empty URL or an unknown scheme.
    """
    if not isinstance(text, str) or not text:
        raise BadUrl(str(text), "empty URL")
    scheme = urlsplit(text).scheme.lower()
    if scheme not in SCHEMES:
        raise BadUrl(text, f"unknown scheme {scheme!r}")
    return scheme


def parse_url(text: str) -> RobotUrl:
    """Parse an ``urbi://``, ``tekkotsu://`` or ``emulator://`` URL.

    Raises :class:`BadUrl` saying what is wrong (a ``link://`` or ``replay://`` URL included:
    :func:`aibo_driver.connect` opens those with :func:`parse_link_url` and
    :func:`parse_replay_url`). The emulator's own options are checked when it starts.
    """
    scheme = scheme_of(text)
    if scheme not in ROBOT_SCHEMES:
        raise BadUrl(
            text, f"{scheme}:// is not a robot URL; aibo_driver.connect() opens it directly"
        )
    parts = urlsplit(text)
    driver_keys = _DRIVER_KEYS | _URBI_KEYS
    if scheme == "tekkotsu":
        query = _query(text, parts, _DRIVER_KEYS | _TEKKOTSU_KEYS)
    else:
        query = _query(text, parts, driver_keys if scheme == "urbi" else None)
    firmware = query.get("firmware", "urbi") if scheme == "emulator" else scheme
    if firmware not in FIRMWARES:
        raise BadUrl(text, f"firmware={firmware!r}; use one of {list(FIRMWARES)}")

    opts: dict[str, object] = {}
    if "expiry" in query:
        expiry = _number(text, "expiry", query["expiry"], float)
        if not 0.05 <= expiry <= 10.0:
            raise BadUrl(text, "expiry must be between 0.05 and 10 seconds")
        opts["expiry"] = float(expiry)
    if "camera" in query:
        cam = query["camera"]
        if cam not in ("jpeg", "YCbCr", "off"):
            raise BadUrl(text, f"camera={cam!r}; use jpeg, YCbCr or off")
        opts["camera"] = cam
    if "resolution" in query:
        res = _number(text, "resolution", query["resolution"], int)
        if res not in ers7.CAMERA.resolutions:
            raise BadUrl(text, f"resolution={res}; use one of {sorted(ers7.CAMERA.resolutions)}")
        opts["resolution"] = int(res)
    if "fps" in query:
        fps = _number(text, "fps", query["fps"], float)
        if not 0.1 <= fps <= 31.25:
            raise BadUrl(text, "fps must be between 0.1 and 31.25 (one frame per 32 ms cycle)")
        opts["fps"] = float(fps)
    lockstep = _flag(text, "lockstep", query["lockstep"]) if "lockstep" in query else False
    if lockstep:  # robot time stands still between advances: silence is normal
        opts["stale"] = None
    if "stale" in query:
        stale = _number(text, "stale", query["stale"], float)
        if stale and lockstep:
            raise BadUrl(text, "stale= needs a real-time robot; lockstep=1 never goes stale")
        if stale and not 0.05 <= stale <= 60.0:
            raise BadUrl(text, "stale must be 0 (never) or between 0.05 and 60 seconds")
        opts["stale"] = float(stale) if stale else None
    if "pipeline" in query:
        opts["pipeline"] = _flag(text, "pipeline", query["pipeline"])
        if opts["pipeline"] and not lockstep:
            raise BadUrl(text, "pipeline=1 needs lockstep=1")
    if "frames" in query:
        frames = query["frames"]
        if frames not in ("stream", "fetch"):
            raise BadUrl(text, f"frames={frames!r}; use stream or fetch")
        if frames == "fetch" and not lockstep:
            raise BadUrl(text, "frames=fetch needs lockstep=1 (an emulator's emulator.frame)")
        if frames == "fetch" and opts.get("camera") == "off":
            raise BadUrl(text, "frames=fetch needs a camera (camera=off sends no frames)")
        opts["frames"] = frames

    if firmware == "tekkotsu":
        _tekkotsu_opts(text, query, opts)
    if scheme == "urbi":
        host, port = _host_port(text, parts, URBI_PORT)
        return RobotUrl(text, scheme, host, port, lockstep, **opts)
    if scheme == "tekkotsu":
        host, port = _host_port(text, parts, TEKKOTSU_PORT)
        return RobotUrl(text, scheme, host, port, lockstep, firmware=firmware, **opts)

    if parts.netloc or parts.path not in ("", "/"):
        raise BadUrl(text, "emulator:// takes no host or path, only ?options")
    process = opts.get("pipeline", False)
    if "process" in query:
        process = _flag(text, "process", query["process"])
    if process and firmware == "tekkotsu":
        raise BadUrl(text, "process=1 (and pipeline=1) need firmware=urbi")
    skip = driver_keys | {"process", "firmware"} | ({"layout"} if firmware == "tekkotsu" else set())
    emu = {k: v for k, v in query.items() if k not in skip}
    return RobotUrl(
        text,
        scheme,
        "127.0.0.1",
        0,
        lockstep,
        emulator=emu,
        process=bool(process),
        firmware=firmware,
        **opts,
    )


def _tekkotsu_opts(url: str, query: dict[str, str], opts: dict[str, object]) -> None:
    """Check the options of a Tekkotsu robot URL into ``opts``: its WorldState ``layout``.

    Raises :class:`BadUrl` for pipeline=1 (URBI only) or a layout that is not 4.0 or 2005.
    """
    if opts.get("pipeline"):
        raise BadUrl(url, "pipeline=1 needs an URBI robot")
    if opts.get("frames", "stream") != "stream":
        raise BadUrl(url, "frames=fetch needs an URBI robot")
    layout = query.get("layout", "4.0")
    if layout not in ("4.0", "2005"):
        raise BadUrl(url, f"layout={layout!r}; use 4.0 (Tekkotsu >= 4) or 2005 (as Pyro reads)")
    opts["layout"] = layout


def parse_link_url(text: str) -> LinkUrl:
    """Parse a ``link://`` URL.

    Raises :class:`BadUrl` saying what is wrong.
    """
    parts = urlsplit(text) if isinstance(text, str) else None
    if parts is None or parts.scheme.lower() != "link":
        raise BadUrl(str(text), f"not a link:// URL; {_LINK_HELP}")
    host, port = _host_port(text, parts, LINK_PORT, _LINK_HELP)
    query = _query(text, parts, _LINK_KEYS, _LINK_HELP)
    keys = Path(query["keys"]).expanduser() if query.get("keys") else None
    client = query.get("client") or CLIENT_KEY
    return LinkUrl(text, host, port, keys, client, query.get("name", ""))


def parse_replay_url(text: str) -> ReplayUrl:
    """Parse a ``replay://PATH[?speed=1|max|X]`` URL (``max``: as fast as the caller advances).

    Raises :class:`BadUrl` saying what is wrong.
    """
    parts = urlsplit(text) if isinstance(text, str) else None
    if parts is None or parts.scheme.lower() != "replay":
        raise BadUrl(str(text), "not a replay:// URL")
    path = os.path.expanduser(unquote(parts.netloc + parts.path))
    if not path:
        raise BadUrl(text, f"no file; {_REPLAY_HELP}")
    query = _query(text, parts, {"speed"}, "replay:// knows speed")
    speed_text = query.get("speed", "1")
    if speed_text.lower() == "max":
        return ReplayUrl(text, path, None)
    try:
        speed = float(speed_text)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and 0 < speed <= _REPLAY_MAX_SPEED):
        raise BadUrl(text, f"speed={speed_text!r}; {_REPLAY_HELP}")
    return ReplayUrl(text, path, speed)
