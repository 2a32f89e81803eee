"""The syntax tree of client -> server URBI 1.0 script, as :mod:`protocols.urbi.grammar` builds it.

Immutable nodes without stream offsets (so that :class:`~protocols.urbi.script.ScriptParser` can
cache a repeated statement's tree); only :class:`Statement` carries where it started.
The emulator's kernel walks these trees.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Assign",
    "At",
    "BinOp",
    "Binary",
    "Block",
    "Call",
    "DeviceSwitch",
    "Echo",
    "Every",
    "Expr",
    "ExprStatement",
    "For",
    "Foreach",
    "If",
    "Keyword",
    "ListLit",
    "Loop",
    "LoopN",
    "Name",
    "Node",
    "Number",
    "Parallel",
    "Statement",
    "Stop",
    "Strict",
    "String",
    "Tagged",
    "Timeout",
    "Unary",
    "Unsupported",
    "Whenever",
    "While",
]


@dataclass(frozen=True, slots=True)
class Number:
    value: float  # durations with a unit suffix (1s, 500ms) are already in milliseconds


@dataclass(frozen=True, slots=True)
class String:
    value: str


@dataclass(frozen=True, slots=True)
class Name:
    """A (dotted) identifier: ``headPan.val`` is ``("headPan", "val")``."""

    path: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Call:
    path: tuple[str, ...]
    args: tuple[Expr, ...]


@dataclass(frozen=True, slots=True)
class Unary:
    op: str  # "-" or "!"
    operand: Expr


@dataclass(frozen=True, slots=True)
class BinOp:
    op: str
    left: Expr
    right: Expr


@dataclass(frozen=True, slots=True)
class ListLit:
    items: tuple[Expr, ...]


@dataclass(frozen=True, slots=True)
class Binary:
    """``BIN <size> <params...>`` with its payload; params are words or numbers as written."""

    size: int
    params: tuple[str | float, ...]
    data: bytes


Expr = Number | String | Name | Call | Unary | BinOp | ListLit | Binary


@dataclass(frozen=True, slots=True)
class ExprStatement:
    """An expression whose value is sent back (``headPan.val;``)."""

    expr: Expr


@dataclass(frozen=True, slots=True)
class Assign:
    """``target = value mod:expr ...`` (modifiers such as ``time:`` and ``speed:``)."""

    target: tuple[str, ...]
    value: Expr
    modifiers: tuple[tuple[str, Expr], ...] = ()


@dataclass(frozen=True, slots=True)
class DeviceSwitch:
    """``motor on`` / ``legs off`` / ``motors switch``."""

    target: tuple[str, ...]
    action: str


@dataclass(frozen=True, slots=True)
class Tagged:
    tag: str
    body: Node


@dataclass(frozen=True, slots=True)
class Block:
    """``{ a; b, c }``: each item with the separator after it (``;`` waits, ``,`` does not)."""

    items: tuple[tuple[Node, str], ...]


@dataclass(frozen=True, slots=True)
class Strict:
    """``a | b``: b starts exactly when a ends."""

    items: tuple[Node, ...]


@dataclass(frozen=True, slots=True)
class Parallel:
    """``a & b``: start together, done when all are done."""

    items: tuple[Node, ...]


@dataclass(frozen=True, slots=True)
class Loop:
    body: Node


@dataclass(frozen=True, slots=True)
class LoopN:
    count: Expr
    body: Node


@dataclass(frozen=True, slots=True)
class Every:
    period: Expr  # ms
    body: Node


@dataclass(frozen=True, slots=True)
class Timeout:
    duration: Expr  # ms
    body: Node


@dataclass(frozen=True, slots=True)
class If:
    cond: Expr
    then: Node
    orelse: Node | None


@dataclass(frozen=True, slots=True)
class While:
    cond: Expr
    body: Node


@dataclass(frozen=True, slots=True)
class For:
    """``for (init; cond; step) body``; ``init`` and ``step`` are statements (``i = 0``,
    ``i++``), either may be left out."""

    init: Node | None
    cond: Expr
    step: Node | None
    body: Node


@dataclass(frozen=True, slots=True)
class Foreach:
    """``foreach x in [list] body``: ``body`` once per item, with ``x`` set to it."""

    var: tuple[str, ...]
    items: Expr
    body: Node


@dataclass(frozen=True, slots=True)
class At:
    """``at (cond [~ hold]) then [onleave leave]``: ``then`` each time ``cond`` becomes true,
    ``leave`` each time it becomes false; ``~ hold`` (ms): true only once it has held that long."""

    cond: Expr
    hold: Expr | None
    then: Node
    onleave: Node | None


@dataclass(frozen=True, slots=True)
class Whenever:
    """``whenever (cond [~ hold]) body [else orelse]``: ``body`` again and again while ``cond``
    is true, ``orelse`` (if any) again and again while it is false."""

    cond: Expr
    hold: Expr | None
    body: Node
    orelse: Node | None = None


@dataclass(frozen=True, slots=True)
class Stop:
    tag: str


@dataclass(frozen=True, slots=True)
class Echo:
    expr: Expr


@dataclass(frozen=True, slots=True)
class Keyword:
    """A stand-alone operator word: ``noop``, ``ping``, ``motoron``, ``devices``..."""

    word: str


@dataclass(frozen=True, slots=True)
class Unsupported:
    """A statement that starts with a URBI keyword this parser does not model (``stopif``...)."""

    word: str


Node = (
    ExprStatement | Assign | DeviceSwitch | Tagged | Block | Strict | Parallel | Loop | LoopN
    | Every | Timeout | If | While | For | Foreach | At | Whenever
    | Stop | Echo | Keyword | Unsupported
)


@dataclass(frozen=True, slots=True)
class Statement:
    """One top-level statement; ``offset`` is the stream offset of its first byte."""

    body: Node
    terminator: str  # ";" or ","
    offset: int
