"""Server-side encoder: the exact bytes URBI for Aibo 1.0 rev 153 sends (see protocols/URBI.md).

`encode()` refuses (EncodeError) any message it could not write so that `UrbiDecoder` reads
back the same message, e.g. a newline inside a system text or a tag with a space.
"""

from __future__ import annotations

import re

from protocols.errors import BadArgument
from protocols.urbi.decoder import PayloadError, is_bin_header, parse_payload
from protocols.urbi.messages import (
    IMAGE_FORMATS,
    SOUND_FORMATS,
    BinaryMessage,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    UnknownMessage,
)

_TAG_RE = re.compile(r"[A-Za-z0-9_.]{1,64}")
# Tags found valid -> their bytes: a server sends the same few tags (its loops') all the time.
_TAGS: dict[str, bytes] = {}
_TAGS_MAX = 1024
_PARAM_RE = re.compile(r"[^\s]+")
_MAX_TIME_MS = 10**20 - 1  # the decoder reads at most 20 digits
_ONLY_FLOATS = {float}
_ESCAPES = str.maketrans({"\\": "\\\\", '"': '\\"', "\n": "\\n"})


class EncodeError(BadArgument):
    """A message that cannot be put on the wire as it is; a
    :class:`~protocols.errors.BadArgument`, so also a ``ValueError``."""


def format_number(value: float) -> bytes:
    """A number as the kernel prints it: C `%f` (6 decimals; `nan`, `inf`, `-inf`).

    Raises :class:`EncodeError` if ``value`` is not an int or float (or an int too big for one).
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise EncodeError(f"not a number: {value!r}")
    try:
        return b"%f" % value  # Python's %f is C's for finite values; nan/inf print as C prints them
    except (OverflowError, TypeError):  # an int beyond float range
        raise EncodeError(f"number out of the float range: {value!r}") from None


def quote_string(text: str) -> bytes:
    """`"text"` with backslash, double quote and newline escaped.

    Raises :class:`EncodeError` if ``text`` is not a str of Latin-1 characters.
    """
    if not isinstance(text, str):
        raise EncodeError(f"string value must be a str: {text!r}")
    return b'"' + _latin1(text.translate(_ESCAPES), "string") + b'"'


def encode(message: Message, *, legacy_bin_spacing: bool = False) -> bytes:
    """The bytes of one server message, prefix included.

    legacy_bin_spacing=True writes the Dec-2005 kernel's BIN header, which has a space
    after every word (`BIN 5 jpeg 2 2 \\n`).

    Raises :class:`EncodeError` (a :class:`~protocols.errors.BadArgument`) if the message cannot
    be written so that it reads back as itself (a field of the wrong type or out of range, a
    newline in a line's text).
    """
    if not isinstance(message, Message):
        raise EncodeError(f"not an URBI message: {message!r}")
    prefix = _prefix(message)
    if isinstance(message, NumberMessage):
        return prefix + format_number(message.value) + b"\n"
    if isinstance(message, StringMessage):
        return prefix + quote_string(message.value) + b"\n"
    if isinstance(message, ListMessage):
        return prefix + _list(message.items) + b"\n"
    if isinstance(message, SystemMessage):
        text = _line_text(message.text, "system text")
        # A banner rule (only stars) follows the marker directly, as the kernel prints it.
        marker = b"***" if text and not text.strip(b"*") else b"*** "
        return prefix + marker + text + b"\n"
    if isinstance(message, ErrorMessage):
        return prefix + b"!!! " + _line_text(message.text, "error text") + b"\n"
    if isinstance(message, UnknownMessage):
        return prefix + _unknown_text(message.text) + b"\n"
    if isinstance(message, ImageMessage):
        if message.format not in IMAGE_FORMATS:
            raise EncodeError(f"image format must be one of {IMAGE_FORMATS}: {message.format!r}")
        words = [message.format, _uint(message.width), _uint(message.height)]
    elif isinstance(message, SoundMessage):
        if message.format not in SOUND_FORMATS:
            raise EncodeError(f"sound format must be one of {SOUND_FORMATS}: {message.format!r}")
        numbers = (message.channels, message.rate, message.bits, message.sample_format)
        words = [message.format, *(_uint(n) for n in numbers)]
    elif isinstance(message, BinaryMessage):
        if not isinstance(message.params, tuple | list):
            raise EncodeError(f"BIN parameters must be a tuple of words: {message.params!r}")
        words = [_param(p) for p in message.params]
    else:
        raise EncodeError(f"not an URBI message: {message!r}")
    if not isinstance(message.data, bytes | bytearray | memoryview):
        raise EncodeError(f"binary data must be bytes: {type(message.data).__name__}")
    return prefix + _bin_header(len(message.data), words, legacy_bin_spacing) + message.data


def _prefix(message: Message) -> bytes:
    time_ms, tag = message.time_ms, message.tag
    if isinstance(time_ms, bool) or not isinstance(time_ms, int):
        raise EncodeError(f"time_ms must be an int: {time_ms!r}")
    if not 0 <= time_ms <= _MAX_TIME_MS:
        raise EncodeError(f"time_ms out of range: {time_ms}")
    if tag is None:
        return b"[%08d] " % time_ms
    raw = _TAGS.get(tag) if type(tag) is str else None
    if raw is None:
        if not isinstance(tag, str) or not _TAG_RE.fullmatch(tag):
            raise EncodeError(f"tag must be 1-64 of [A-Za-z0-9_.]: {tag!r}")
        raw = tag.encode("ascii")
        if len(_TAGS) >= _TAGS_MAX:  # one-off tags (a request number in each) fill it up
            _TAGS.clear()
        _TAGS[tag] = raw
    return b"[%08d:%s] " % (time_ms, raw)


def _latin1(text: str, what: str) -> bytes:
    if not isinstance(text, str):
        raise EncodeError(f"{what} must be a str: {text!r}")
    try:
        return text.encode("latin-1")
    except UnicodeEncodeError as exc:
        raise EncodeError(f"{what} has a character above U+00FF: {text!r}") from exc


def _line_text(text: str, what: str) -> bytes:
    raw = _latin1(text, what)
    if b"\n" in raw:
        raise EncodeError(f"{what} cannot contain a newline: {text!r}")
    return raw


def _unknown_text(text: str) -> bytes:
    raw = _line_text(text, "unknown text")
    if raw.startswith(b" ") or is_bin_header(raw):
        raise EncodeError(f"unknown text would not read back as unknown: {text!r}")
    try:
        known = not isinstance(parse_payload(raw, 0, None), UnknownMessage)
    except PayloadError:
        known = True
    if known:
        raise EncodeError(f"unknown text would read back as another kind: {text!r}")
    return raw


def _list(items: tuple) -> bytes:
    if not isinstance(items, tuple):
        raise EncodeError(f"list items must be a tuple: {items!r}")
    if items and set(map(type, items)) == _ONLY_FLOATS:
        # A sensor loop's list of floats: one %-format, the same bytes as the loop below.
        return b"[" + (b"%f," * len(items) % items)[:-1] + b"]"
    parts = []
    for item in items:
        if isinstance(item, str):
            parts.append(quote_string(item))
        elif isinstance(item, tuple):
            parts.append(_list(item))
        elif isinstance(item, int | float) and not isinstance(item, bool):
            parts.append(format_number(item))
        else:
            raise EncodeError(f"list item must be a number, str or tuple: {item!r}")
    return b"[" + b",".join(parts) + b"]"


def _uint(value: int) -> str:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 10**9:
        raise EncodeError(f"BIN parameter must be an int in 0..999999999: {value!r}")
    return str(value)


def _param(word: str) -> str:
    if not isinstance(word, str) or not _PARAM_RE.fullmatch(word):
        raise EncodeError(f"BIN parameter must be a non-empty word without spaces: {word!r}")
    return word


def _bin_header(size: int, words: list[str], legacy: bool) -> bytes:
    head = ["BIN", str(size), *words]
    text = " ".join(head) + " \n" if legacy else " ".join(head) + "\n"
    return _latin1(text, "BIN header")
