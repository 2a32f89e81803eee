"""Client command builder: URBI 1.x statements as bytes ready to send to the robot.

Values are in wire units (degrees, milliseconds, as `ers7.ini` defines each device); the SI
conversion lives in protocols/ers7.py. Every name that goes on the wire is checked here, so a
bad identifier raises CommandError instead of reaching the kernel's parser.
"""

from __future__ import annotations

import math
import re
from decimal import Decimal

from protocols.errors import BadArgument
from protocols.urbi.decoder import NUMBER_RE
from protocols.urbi.messages import (
    MAX_TAG_LENGTH,
    SAMPLE_SIGNED,
    SAMPLE_UNSIGNED,
    Message,
    SystemMessage,
)

IDENTIFIER_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_CONTROL_RE = re.compile(r"[\x00-\x08\x0a-\x1f]")  # control characters but tab
TERMINATORS = (";", ",", "|", "&")  # sequence, background, strict sequence, together
# Words of the kernel 1.0 lexer (utoken.l): a tag or device with one of these names would not
# parse as a name.
_KERNEL_WORDS = """
    if else var function class new event while timeout stopif freezeif every at whenever onleave
    for foreach in loop loopn group alias echo wait waituntil emit def return BIN bin noop true
    false copy only list stop unblock block unfreeze freeze killall disconnect info undef
    mix add normal cancel discard queue on off switch motoron motoroff defcheckon defcheckoff
    ping devices connections vars uservars undefall reset commands debugon debugoff quit stopall
    reboot shutdown
"""
KEYWORDS = frozenset(_KERNEL_WORDS.split())
_PONG = "pong time="


class CommandError(BadArgument):
    """A command that cannot be built (bad identifier, tag, value or terminator); a
    :class:`~protocols.errors.BadArgument`, so also a ``ValueError``."""


def check_identifier(name: str, what: str = "identifier") -> str:
    """Return `name` if it is a plain URBI identifier that is not a keyword.

    Raises :class:`CommandError` if it is not.
    """
    if not isinstance(name, str) or not IDENTIFIER_RE.fullmatch(name):
        raise CommandError(f"{what} must match [A-Za-z_][A-Za-z0-9_]*: {name!r}")
    if name in KEYWORDS:
        raise CommandError(f"{what} is an URBI keyword: {name!r}")
    return name


def check_tag(tag: str) -> str:
    """Return `tag` if it is a valid command tag (an identifier of at most 64 characters).

    Raises :class:`CommandError` if it is not.
    """
    check_identifier(tag, "tag")
    if len(tag) > MAX_TAG_LENGTH:
        raise CommandError(f"tag longer than {MAX_TAG_LENGTH} characters: {tag!r}")
    return tag


def format_number(value: float) -> str:
    """A finite number in a form the kernel's lexer reads: shortest exact digits, no exponent.

    Raises :class:`CommandError` for a bool, a non-number or a non-finite float.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CommandError(f"not a number: {value!r}")
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        raise CommandError(f"URBI cannot read a non-finite number: {value!r}")
    text = format(Decimal(repr(value)), "f")  # repr is the shortest exact form; no exponent
    if text.endswith(".0"):
        text = text[:-2]
    return "0" if text == "-0" else text


def format_string(text: str) -> str:
    """A double-quoted string literal; backslash, quote and newline escaped.

    Raises :class:`CommandError` for a non-str, non-ASCII text or a control character.
    """
    if not isinstance(text, str) or not text.isascii():
        raise CommandError(f"URBI strings must be ASCII str: {text!r}")
    if any(ord(c) < 0x20 and c != "\n" for c in text):
        raise CommandError(f"control character in a string: {text!r}")
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'


def format_value(value: float | str) -> str:
    """A number or a string as an URBI literal.

    Raises :class:`CommandError` as :func:`format_number` and :func:`format_string` do.
    """
    return format_string(value) if isinstance(value, str) else format_number(value)


def statement(text: str, tag: str | None = None, terminator: str = ";") -> bytes:
    """`tag: text;\\n` (or `text;\\n`): one statement of free URBI text.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    if terminator not in TERMINATORS:
        raise CommandError(f"terminator must be one of {TERMINATORS}: {terminator!r}")
    code = _code(text, "statement")
    if code.endswith(TERMINATORS):
        raise CommandError(f"statement already ends with a terminator: {text!r}")
    head = f"{check_tag(tag)}: " if tag is not None else ""
    return f"{head}{code}{terminator}\n".encode("ascii")


def assign(
    device: str,
    value: float | str,
    *,
    time_ms: float | None = None,
    speed: float | None = None,
    tag: str | None = None,
    terminator: str = ";",
) -> bytes:
    """`device.val = value[ time:T | speed:S];`: set a device, optionally moving over time.

    time_ms reaches the target in that many milliseconds; speed goes to the kernel's `speed:`
    modifier unchanged. Use at most one of them.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    text = f"{_device(device)} = {format_value(value)}"
    if time_ms is not None and speed is not None:
        raise CommandError("give time_ms or speed, not both")
    if time_ms is not None:
        text += f" time:{format_number(_non_negative(time_ms, 'time_ms'))}"
    if speed is not None:
        text += f" speed:{format_number(_positive(speed, 'speed'))}"
    return statement(text, tag, terminator)


def read(device: str, tag: str) -> bytes:
    """`tag: device.val;`: ask for a value; the reply carries `tag`.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    return statement(_device(device), check_tag(tag))


def motor(on: bool, *, tag: str | None = None) -> bytes:
    """`motor on;` / `motor off;` (the kernel 1.0 rev 153 no longer accepts `motoron`).

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    if not isinstance(on, bool):
        raise CommandError(f"motor() takes a bool: {on!r}")
    return statement("motor on" if on else "motor off", tag)


def loop(tag: str, body: str) -> bytes:
    """`tag: loop {body},`: a background loop, stopped with `stop(tag)`.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    return statement(f"loop {{{_code(body, 'loop body')}}}", check_tag(tag), ",")


def every(tag: str, period_ms: float, body: str) -> bytes:
    """`tag: every (period) {body},`: run `body` every period_ms milliseconds, in background.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    period = format_number(_positive(period_ms, "period_ms"))
    return statement(f"every ({period}) {{{_code(body, 'every body')}}}", check_tag(tag), ",")


def stop(tag: str) -> bytes:
    """`stop tag;`: stop every command carrying `tag` (loops included).

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    return statement(f"stop {check_tag(tag)}")


def ping(tag: str) -> bytes:
    """`tag: ping;`: the server answers `*** pong time=<server time>` (see parse_pong).

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    return statement("ping", check_tag(tag))


def call(func: str, *args: float | str, tag: str | None = None, terminator: str = ";") -> bytes:
    """`func(arg, ...);` for a function or method such as `robot.walk`.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    if not isinstance(func, str):
        raise CommandError(f"function name must be a str: {func!r}")
    for part in func.split("."):
        check_identifier(part, "function name part")
    return statement(f"{func}({','.join(format_value(a) for a in args)})", tag, terminator)


def upload(
    device: str,
    data: bytes,
    *,
    fmt: str = "raw",
    channels: int = 1,
    rate: int = 16000,
    bits: int = 16,
    sample_format: int = SAMPLE_SIGNED,
    tag: str | None = None,
) -> bytes:
    """`device.val = BIN <n> raw <channels> <rate> <bits> <sample_format>;` + the n data bytes.

    fmt="wav" sends `BIN <n> wav;` and `data` must be a whole RIFF/WAVE file. The data follow
    the `;` directly: the kernel reads exactly n bytes after it.

    Raises :class:`CommandError` for an argument it cannot put on the wire.
    """
    if isinstance(data, int | str):  # bytes() would make zeros of an int, and wants an encoding
        raise CommandError(f"upload data must be bytes: {type(data).__name__}")
    try:
        data = bytes(data)
    except (TypeError, ValueError) as err:
        raise CommandError(f"upload data must be bytes: {err}") from None
    if not data:
        raise CommandError("upload needs at least one data byte")
    if fmt == "raw":
        for name, number in (("channels", channels), ("rate", rate), ("bits", bits)):
            if isinstance(number, bool) or not isinstance(number, int) or number <= 0:
                raise CommandError(f"{name} must be a positive int: {number!r}")
        if sample_format not in (SAMPLE_SIGNED, SAMPLE_UNSIGNED):
            raise CommandError(f"sample_format must be 1 (signed) or 2: {sample_format!r}")
        params = f"raw {channels} {rate} {bits} {sample_format}"
    elif fmt == "wav":
        if len(data) < 44 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
            raise CommandError("wav data must start with a RIFF/WAVE header")
        params = "wav"
    else:
        raise CommandError(f"fmt must be 'raw' or 'wav': {fmt!r}")
    head = f"{check_tag(tag)}: " if tag is not None else ""
    return f"{head}{_device(device)} = BIN {len(data)} {params};".encode("ascii") + data


def parse_pong(message: Message) -> float | None:
    """The server time of a `*** pong time=<t>` reply to ping(), or None for other messages."""
    if not isinstance(message, SystemMessage) or not message.text.startswith(_PONG):
        return None
    raw = message.text[len(_PONG) :].strip().encode("latin-1")
    return float(raw) if NUMBER_RE.fullmatch(raw) else None


def _device(device: str) -> str:
    """`headPan` -> `headPan.val`; `headPan.load` stays as it is."""
    if not isinstance(device, str):
        raise CommandError(f"device must be a str: {device!r}")
    parts = device.split(".")
    if len(parts) > 2:
        raise CommandError(f"device must be `name` or `name.attribute`: {device!r}")
    for part in parts:
        check_identifier(part, "device name part")
    return device if len(parts) == 2 else f"{device}.val"


def _code(text: str, what: str) -> str:
    if not isinstance(text, str) or not text.strip():
        raise CommandError(f"{what} must be a non-empty str: {text!r}")
    if not text.isascii() or _CONTROL_RE.search(text):
        raise CommandError(f"{what} must be one line of ASCII: {text!r}")
    return text.strip()


def _non_negative(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
        raise CommandError(f"{name} must be a number >= 0: {value!r}")
    return value


def _positive(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise CommandError(f"{name} must be a number > 0: {value!r}")
    return value
