"""Robot URLs: ``urbi://host[:port]`` and ``emulator://[?seed=&light=&speed=&lockstep=]``.

(``link://`` and ``replay://`` URLs, whose robots are not URBI connections, are parsed by their
own modules, :mod:`aibo_driver.link.client` and :mod:`aibo_driver.recording.replay`;
:func:`scheme_of` knows all four.)

Both may carry ``lockstep=1`` (an ``urbi://`` URL pointing at a stand-alone emulator started with
lockstep), with ``pipeline=1`` (lockstep only: the robot computes the next cycle while the brain
handles this one, so commands take effect one cycle later; ``emulator://`` then runs the emulator
in a child process, unless ``process=0``), and driver options ``expiry`` (command expiry, s),
``camera`` (``jpeg``, ``YCbCr`` or ``off``) with ``resolution`` (0, 1, 2) and ``fps`` (camera
frames per second; default: one per 32 ms work cycle, which an 802.11b link may not carry).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

from aibo_driver.errors import BadUrl
from protocols import ers7

__all__ = ["SCHEMES", "URBI_PORT", "URBI_SCHEMES", "RobotUrl", "parse_url", "scheme_of"]

URBI_PORT = 54000
#: Schemes whose robot is an URBI connection (parsed here into a :class:`RobotUrl`).
URBI_SCHEMES = ("urbi", "emulator")
#: Every scheme :func:`aibo_driver.connect` opens.
SCHEMES = (*URBI_SCHEMES, "link", "replay")
_EMULATOR_KEYS = {"seed", "light", "speed", "lockstep", "bandwidth", "small_write_delay", "process"}
_DRIVER_KEYS = {"expiry", "camera", "resolution", "fps"}
_URBI_KEYS = {"lockstep", "pipeline"}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off", ""}


@dataclass(frozen=True, slots=True)
class RobotUrl:
    """A parsed robot URL. ``emulator`` holds the keyword arguments for the embedded Emulator;
    ``process``: run it as a child process (``python -m emulator.cli``) instead of a thread."""

    text: str
    scheme: str
    host: str
    port: int
    lockstep: bool = False
    expiry: float = 0.5
    camera: str = "jpeg"  # "jpeg" | "YCbCr" | "off"
    resolution: int = 0
    fps: float | None = None  # None: one frame per work cycle
    emulator: dict[str, object] = field(default_factory=dict)
    pipeline: bool = False  # lockstep: prefetch the next cycle (commands act one cycle later)
    process: bool = False


def _flag(url: str, key: str, value: str) -> bool:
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


def scheme_of(text: str) -> str:
    """The scheme of any robot URL :func:`aibo_driver.connect` opens (lower case), or
    :class:`BadUrl`."""
    if not isinstance(text, str) or not text:
        raise BadUrl(str(text), "empty URL")
    scheme = urlsplit(text).scheme.lower()
    if scheme not in SCHEMES:
        raise BadUrl(text, f"unknown scheme {scheme!r}")
    return scheme


def parse_url(text: str) -> RobotUrl:
    """Parse an ``urbi://`` or ``emulator://`` URL or raise :class:`BadUrl` saying what is
    wrong."""
    scheme = scheme_of(text)
    if scheme not in URBI_SCHEMES:
        raise BadUrl(
            text, f"{scheme}:// is not an URBI robot; aibo_driver.connect() opens it directly"
        )
    parts = urlsplit(text)
    pairs = parse_qsl(parts.query, keep_blank_values=True)
    query: dict[str, str] = {}
    for key, value in pairs:
        if key in query:
            raise BadUrl(text, f"{key} given twice")
        query[key] = value
    allowed = _DRIVER_KEYS | _URBI_KEYS | (_EMULATOR_KEYS if scheme == "emulator" else set())
    unknown = sorted(set(query) - allowed)
    if unknown:
        raise BadUrl(text, f"unknown option(s) {', '.join(unknown)}; known: {sorted(allowed)}")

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
    if "pipeline" in query:
        opts["pipeline"] = _flag(text, "pipeline", query["pipeline"])
        if opts["pipeline"] and not lockstep:
            raise BadUrl(text, "pipeline=1 needs lockstep=1")

    if scheme == "urbi":
        if not parts.hostname:
            raise BadUrl(text, "no host")
        try:
            port = parts.port or URBI_PORT
        except ValueError:
            raise BadUrl(text, "bad port") from None
        if parts.path not in ("", "/"):
            raise BadUrl(text, f"unexpected path {parts.path!r}")
        return RobotUrl(text, scheme, parts.hostname, port, lockstep, **opts)

    if parts.netloc or parts.path not in ("", "/"):
        raise BadUrl(text, "emulator:// takes no host or path, only ?options")
    process = opts.get("pipeline", False)
    if "process" in query:
        process = _flag(text, "process", query["process"])
    emu: dict[str, object] = {"lockstep": lockstep}
    if "seed" in query:
        emu["seed"] = int(_number(text, "seed", query["seed"], int))
    if "light" in query:
        if query["light"] not in ("bright", "dim"):
            raise BadUrl(text, f"light={query['light']!r}; use bright or dim")
        emu["light"] = query["light"]
    if "speed" in query:
        speed = _number(text, "speed", query["speed"], float)
        if speed <= 0:
            raise BadUrl(text, "speed must be > 0")
        emu["speed"] = float(speed)
    if "bandwidth" in query:  # bits per second, a link impairment knob for fault tests
        emu["bandwidth"] = float(_number(text, "bandwidth", query["bandwidth"], float))
    if "small_write_delay" in query:
        delay = query["small_write_delay"]
        emu["small_write_delay"] = float(_number(text, "small_write_delay", delay, float))
    return RobotUrl(
        text, scheme, "127.0.0.1", 0, lockstep, emulator=emu, process=bool(process), **opts
    )
