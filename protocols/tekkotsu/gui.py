"""The ControllerGUI text protocol (port 10020): menu commands and the robot's replies.

Facts: ``aibo-remote-interfaces.md`` section 2.6. Every line ends with ``\\n``; text is Latin-1.

PC -> robot (:class:`GuiCommand`): ``!refresh``, ``!reset``, ``!next``, ``!prev``,
``!select ["item name"]``, ``!cancel``, ``!msg <text>``, ``!root <text>``, ``!hello``,
``!hilight [n ...]``, ``!input <text>``, ``!set section.key=value``,
``!post <gen> <src> <type> [dur]``, ``!dump_stack``. A behaviour is started or stopped by
name with ``!select "World State Serializer"``.

Robot -> PC, one message of several lines each:

* :class:`Refresh`: ``refresh``, title, item count, then per item: sub-item count,
  hilighted 0/1, name, description line count, the description lines;
* :class:`Push`, :class:`Pop`, :class:`Goodbye`: the one word;
* :class:`Load`: ``load``, GUI class, name, port (asks the GUI to open a viewer);
* :class:`Close`: ``close``, name;
* :class:`StackDump`: ``stack_dump``, count, the names;
* :class:`Hello`: ``hello``, count (the answer to ``!hello``).

Numbers are plain decimals (no sign, no leading zero), so each message re-encodes to its bytes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocols.errors import WrongType
from protocols.tekkotsu.framing import LineCursor, LineDecoder
from protocols.tekkotsu.loadsave import EncodeError, check_uint, text_bytes

__all__ = [
    "GUI_VERBS",
    "Close",
    "Goodbye",
    "GuiCommand",
    "GuiCommandDecoder",
    "GuiDecoder",
    "Hello",
    "Load",
    "MenuItem",
    "Pop",
    "Push",
    "Refresh",
    "StackDump",
    "encode_gui",
    "parse_set",
    "select",
    "set_value",
]

GUI_VERBS = (
    "refresh", "reset", "next", "prev", "select", "cancel", "msg", "root", "hello",
    "hilight", "input", "set", "post", "dump_stack",
)  # fmt: skip
_DEFAULT_MAX_LINE = 4096
_DEFAULT_MAX_MESSAGE = 1 << 20
_NUMBER_RE = re.compile(rb"0|[1-9][0-9]{0,9}")  # up to 2**32 - 1, checked after


def _line(text: str, what: str) -> bytes:
    raw = text_bytes(text, what)
    if b"\n" in raw:
        raise EncodeError(f"{what} cannot contain a newline: {text[:40]!r}")
    return raw


def _number(value: int, what: str) -> bytes:
    return b"%d" % check_uint(value, what)


@dataclass(frozen=True, slots=True)
class GuiCommand:
    """``!<verb>`` or ``!<verb> <argument>`` (``argument`` None: no space after the verb).

    Raises :class:`EncodeError` for an unknown verb or an argument with a newline.
    """

    verb: str
    argument: str | None = None

    def __post_init__(self) -> None:
        if self.verb not in GUI_VERBS:
            raise EncodeError(f"ControllerGUI verb must be one of {GUI_VERBS}: {self.verb!r}")
        if self.argument is not None:
            _line(self.argument, "argument")


def select(name: str | None = None) -> GuiCommand:
    """``!select "name"`` (``!select`` alone selects the hilighted item).

    Raises :class:`EncodeError` for a name with a quote or a newline."""
    if name is None:
        return GuiCommand("select")
    if '"' in _line(name, "name").decode("latin-1"):
        raise EncodeError(f"a menu item name cannot contain a double quote: {name!r}")
    return GuiCommand("select", f'"{name}"')


def set_value(key: str, value: str) -> GuiCommand:
    """``!set section.key=value`` (e.g. ``set_value("vision.rawcam.y_skip", "1")``).

    Raises :class:`EncodeError` for a key without a section, with ``=`` or a space in it."""
    if not isinstance(key, str) or "." not in key or "=" in key or " " in key:
        raise EncodeError(f"a setting key is section.key, without '=' or spaces: {key!r}")
    if not isinstance(value, str):
        raise WrongType(f"a setting value is a str, got {type(value).__name__}")
    return GuiCommand("set", f"{key}={value}")


def parse_set(command: GuiCommand) -> tuple[str, str]:
    """(key, value) of a ``!set``; raises :class:`EncodeError` if it is not a valid one."""
    argument = command.argument or ""
    key, sep, value = argument.partition("=")
    if command.verb != "set" or not sep or "." not in key or " " in key:
        raise EncodeError(f"not a '!set section.key=value': {argument[:60]!r}")
    return key, value


@dataclass(frozen=True, slots=True)
class MenuItem:
    """One item of a refreshed menu: ``submenus`` is its sub-item count."""

    name: str
    submenus: int = 0
    hilighted: bool = False
    description: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _line(self.name, "item name")
        check_uint(self.submenus, "submenus")
        if not isinstance(self.hilighted, bool):
            raise WrongType("hilighted must be a bool")
        object.__setattr__(self, "description", tuple(self.description))
        for line in self.description:
            _line(line, "description line")


@dataclass(frozen=True, slots=True)
class Refresh:
    """A menu: its title and items."""

    title: str
    items: tuple[MenuItem, ...] = ()

    def __post_init__(self) -> None:
        _line(self.title, "title")
        object.__setattr__(self, "items", tuple(self.items))
        if not all(isinstance(item, MenuItem) for item in self.items):
            raise WrongType("items must be MenuItem objects")


@dataclass(frozen=True, slots=True)
class Push:
    """A sub-menu was entered."""


@dataclass(frozen=True, slots=True)
class Pop:
    """A sub-menu was left."""


@dataclass(frozen=True, slots=True)
class Goodbye:
    """The controller closes the connection."""


@dataclass(frozen=True, slots=True)
class Load:
    """Asks the GUI to open viewer ``gui_class`` called ``name`` on ``port``."""

    gui_class: str
    name: str
    port: int

    def __post_init__(self) -> None:
        _line(self.gui_class, "GUI class")
        _line(self.name, "name")
        check_uint(self.port, "port", 16)


@dataclass(frozen=True, slots=True)
class Close:
    """Asks the GUI to close the viewer called ``name``."""

    name: str

    def __post_init__(self) -> None:
        _line(self.name, "name")


@dataclass(frozen=True, slots=True)
class StackDump:
    """The controller's menu stack, by name (the answer to ``!dump_stack``)."""

    names: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        for name in self.names:
            _line(name, "name")


@dataclass(frozen=True, slots=True)
class Hello:
    """The answer to ``!hello``."""

    count: int

    def __post_init__(self) -> None:
        check_uint(self.count, "count")


GuiMessage = Refresh | Push | Pop | Goodbye | Load | Close | StackDump | Hello


def encode_gui(message: GuiCommand | GuiMessage) -> bytes:
    """The lines of a ControllerGUI command or reply. Raises :class:`~protocols.errors.WrongType`
    for anything else."""
    if isinstance(message, GuiCommand):
        line = b"!" + message.verb.encode("ascii")
        if message.argument is not None:
            line += b" " + _line(message.argument, "argument")
        return line + b"\n"
    if isinstance(message, Refresh):
        lines = [b"refresh", _line(message.title, "title"), _number(len(message.items), "items")]
        for item in message.items:
            lines += [
                _number(item.submenus, "submenus"),
                b"1" if item.hilighted else b"0",
                _line(item.name, "item name"),
                _number(len(item.description), "description"),
                *(_line(d, "description line") for d in item.description),
            ]
    elif isinstance(message, Push | Pop | Goodbye):
        lines = [{Push: b"push", Pop: b"pop", Goodbye: b"goodbye"}[type(message)]]
    elif isinstance(message, Load):
        lines = [b"load", _line(message.gui_class, "GUI class"), _line(message.name, "name"),
                 _number(message.port, "port")]  # fmt: skip
    elif isinstance(message, Close):
        lines = [b"close", _line(message.name, "name")]
    elif isinstance(message, StackDump):
        lines = [b"stack_dump", _number(len(message.names), "names")]
        lines += [_line(name, "name") for name in message.names]
    elif isinstance(message, Hello):
        lines = [b"hello", _number(message.count, "count")]
    else:
        raise WrongType(f"not a ControllerGUI message: {type(message).__name__}")
    return b"\n".join(lines) + b"\n"


def _read_number(cursor: LineCursor, what: str, limit: int = 0xFFFF_FFFF) -> int:
    at = cursor.pos
    line = cursor.line()
    if not _NUMBER_RE.fullmatch(line) or int(line) > limit:
        raise cursor.bad(f"{what} is not a number: {line[:32]!r}", at)
    return int(line)


def _text(cursor: LineCursor) -> str:
    return cursor.line().decode("latin-1")


class GuiDecoder(LineDecoder):
    """Incremental decoder of what the ControllerGUI server sends (a client's side): yields
    :class:`Refresh`, :class:`Push`, :class:`Pop`, :class:`Goodbye`, :class:`Load`,
    :class:`Close`, :class:`StackDump`, :class:`Hello`. A message that breaks the protocol is a
    ProtocolError; its lines read so far are skipped and decoding goes on from the next line."""

    def __init__(
        self, *, max_line: int = _DEFAULT_MAX_LINE, max_message: int = _DEFAULT_MAX_MESSAGE
    ) -> None:
        super().__init__(max_line=max_line, max_message=max_message)

    def _parse(self, cursor: LineCursor) -> GuiMessage:
        at = cursor.pos
        word = cursor.line()
        if word == b"refresh":
            title = _text(cursor)
            items = []
            for _ in range(_read_number(cursor, "item count")):
                submenus = _read_number(cursor, "sub-item count")
                flag_at = cursor.pos
                flag = cursor.line()
                if flag not in (b"0", b"1"):
                    raise cursor.bad(f"hilighted must be 0 or 1: {flag[:32]!r}", flag_at)
                name = _text(cursor)
                description = tuple(
                    _text(cursor) for _ in range(_read_number(cursor, "description line count"))
                )
                items.append(MenuItem(name, submenus, flag == b"1", description))
            return Refresh(title, tuple(items))
        if word == b"push":
            return Push()
        if word == b"pop":
            return Pop()
        if word == b"goodbye":
            return Goodbye()
        if word == b"load":
            gui_class, name = _text(cursor), _text(cursor)
            return Load(gui_class, name, _read_number(cursor, "port", 0xFFFF))
        if word == b"close":
            return Close(_text(cursor))
        if word == b"stack_dump":
            count = _read_number(cursor, "stack depth")
            return StackDump(tuple(_text(cursor) for _ in range(count)))
        if word == b"hello":
            return Hello(_read_number(cursor, "count"))
        raise cursor.bad(f"unknown ControllerGUI reply {word[:32]!r}", at)


_COMMAND_RE = re.compile(rb"!([a-z_]+)(?: (.*))?", re.S)
_VERBS = frozenset(v.encode("ascii") for v in GUI_VERBS)


class GuiCommandDecoder(LineDecoder):
    """Incremental decoder of what a client sends the ControllerGUI server (the robot's side):
    yields :class:`GuiCommand`; a line that is not one is a ProtocolError and skipped."""

    def __init__(self, *, max_line: int = _DEFAULT_MAX_LINE) -> None:
        super().__init__(max_line=max_line, max_message=max_line + 1)

    def _parse(self, cursor: LineCursor) -> GuiCommand:
        at = cursor.pos
        line = cursor.line()
        match = _COMMAND_RE.fullmatch(line)
        if match is None or match.group(1) not in _VERBS:
            raise cursor.bad(f"not a ControllerGUI command: {line[:32]!r}", at)
        verb, argument = match.groups()
        return GuiCommand(
            verb.decode("ascii"), None if argument is None else argument.decode("latin-1")
        )
