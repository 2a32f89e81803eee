"""Sans-I/O parser of client -> server URBI 1.0 script (what a client sends to the robot).

Bytes go in with :meth:`ScriptParser.feed` in pieces of any size; complete top-level statements
come out of :meth:`ScriptParser.next_statement` as typed syntax trees. A statement ends at a ``;``
or ``,`` outside strings, comments and brackets (``,`` means "run in the background"). A
statement whose tokens hold ``BIN <n> ...`` is followed by exactly ``n`` raw bytes straight after
its terminator (``speaker.val = BIN 4096 raw 2 16000 16 1;<4096 bytes>``), as the kernel's
grammar rule ``binary`` reads them.

Bad input raises :class:`ScriptError` (a :class:`~protocols.errors.ProtocolError` carrying the
absolute stream offset) once per bad statement; the parser then carries on. After an error inside
a statement the statement is dropped; after an overlong statement, too deep nesting or a stray
closing bracket it skips to the next ``;``, ``,`` or newline. Memory is bounded: a pending
statement never exceeds ``max_statement`` bytes (the kernel's 32 KiB receive queue) and a
``BIN`` payload never exceeds ``max_binary`` (a larger one is skipped without being stored).

Example::

    >>> p = ScriptParser()
    >>> p.feed(b"pos: headPan.val;")
    >>> p.next_statement().body
    Tagged(tag='pos', body=ExprStatement(expr=Name(path=('headPan', 'val'))))
"""

from __future__ import annotations

import itertools
import re
from collections import deque
from dataclasses import dataclass

from protocols.errors import ProtocolError

__all__ = [
    "MAX_BINARY",
    "MAX_DEPTH",
    "MAX_STATEMENT",
    "Assign",
    "BinOp",
    "Binary",
    "Block",
    "Call",
    "DeviceSwitch",
    "Echo",
    "Every",
    "ExprStatement",
    "If",
    "Keyword",
    "ListLit",
    "Loop",
    "LoopN",
    "Name",
    "Number",
    "Parallel",
    "ScriptError",
    "ScriptParser",
    "Statement",
    "Stop",
    "Strict",
    "String",
    "Tagged",
    "Timeout",
    "Unary",
    "Unsupported",
    "While",
    "drain",
    "parse_script",
]

MAX_STATEMENT = 32768  # bytes; the URBI-for-Aibo receive queue holds at most 32 KiB
MAX_BINARY = 1_048_576  # bytes; the largest BIN payload kept (the kernel's send-queue size)
MAX_DEPTH = 64  # nested brackets; keeps the recursive-descent parser far from Python's stack limit


class ScriptError(ProtocolError):
    """A client statement the parser rejects; ``offset`` is where in the stream the fault is."""


# ----------------------------------------------------------------------------- syntax tree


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
    """A statement that starts with a URBI keyword this parser does not model (``at``...)."""

    word: str


Node = (
    ExprStatement | Assign | DeviceSwitch | Tagged | Block | Strict | Parallel | Loop | LoopN
    | Every | Timeout | If | While | Stop | Echo | Keyword | Unsupported
)


@dataclass(frozen=True, slots=True)
class Statement:
    """One top-level statement; ``offset`` is the stream offset of its first byte."""

    body: Node
    terminator: str  # ";" or ","
    offset: int


# Kernel 1.0 lexer words (reference §1.2).
_STANDALONE = frozenset(
    (
        "noop", "ping", "motoron", "motoroff", "defcheckon", "defcheckoff", "devices",
        "connections", "vars", "uservars", "undefall", "reset", "commands", "debugon", "debugoff",
        "quit", "stopall", "reboot", "shutdown",
    )
)
# Statements that start with these words are recognised but not modelled (see emulator/ERRORS.md).
_UNSUPPORTED = frozenset(
    (
        "var", "function", "class", "new", "event", "at", "whenever", "onleave", "for", "foreach",
        "group", "alias", "def", "return", "stopif", "freezeif", "emit", "unblock", "block",
        "unfreeze", "freeze", "killall", "disconnect", "info", "undef", "delete", "load", "exec",
    )
)
_SWITCH_WORDS = frozenset(("on", "off", "switch"))
_TIME_UNITS = {"ms": 1.0, "s": 1000.0, "m": 60000.0, "h": 3600000.0}

# ----------------------------------------------------------------------------- lexer

_TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\n\f\v]+|//[^\n]*|\#[^\n]*|/\*.*?\*/)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)(?P<unit>ms|s|m|h)?(?![A-Za-z0-9_])
  | (?P<id>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<str>"(?:[^"\\\n]|\\.)*")
  | (?P<op>&&|\|\||==|!=|<=|>=|->|\+\+|--|\+=|-=|[-+*/%^<>=!~'{}()\[\];,:.|&])
    """,
    re.VERBOSE | re.DOTALL,
)
_ESCAPES = {"n": "\n", "t": "\t", "\\": "\\", '"': '"', "r": "\r"}


@dataclass(frozen=True, slots=True)
class _Tok:
    kind: str  # "num", "id", "str", "op", "end"
    text: str
    value: float | str | None
    pos: int  # absolute stream offset


def _unescape(body: str) -> str:
    return re.sub(r"\\(.)", lambda m: _ESCAPES.get(m.group(1), m.group(1)), body, flags=re.DOTALL)


def _tokenize(text: str, base: int) -> list[_Tok]:
    toks: list[_Tok] = []
    i, n = 0, len(text)
    while i < n:
        m = _TOKEN.match(text, i)
        if m is None:
            raise ScriptError(f"unexpected character {text[i]!r}", base + i)
        kind = m.lastgroup if m.lastgroup != "unit" else "num"
        if kind == "num":
            unit = m.group("unit")
            value = float(m.group("num")) * (_TIME_UNITS[unit] if unit else 1.0)
            toks.append(_Tok("num", m.group(0), value, base + i))
        elif kind == "str":
            toks.append(_Tok("str", m.group(0), _unescape(m.group(0)[1:-1]), base + i))
        elif kind != "ws":
            toks.append(_Tok(kind, m.group(0), None, base + i))
        i = m.end()
    toks.append(_Tok("end", "", None, base + n))
    return toks


def _binary_size(toks: list[_Tok]) -> int | None:
    """The payload size announced by ``BIN <n>`` in a statement, if any."""
    for a, b in itertools.pairwise(toks):
        if a.kind == "id" and a.text in ("BIN", "bin") and b.kind == "num":
            if not b.text.isdigit():
                raise ScriptError("BIN size must be a whole number of bytes", b.pos)
            return int(b.text)
    return None


# ----------------------------------------------------------------------------- grammar


class _Grammar:
    """Recursive descent over one statement's tokens. Depth is bounded by the splitter."""

    def __init__(self, toks: list[_Tok], payload: bytes | None) -> None:
        self.toks = toks
        self.i = 0
        self.depth = 0
        self.payload = payload

    # token helpers
    def peek(self, k: int = 0) -> _Tok:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def next(self) -> _Tok:
        tok = self.toks[self.i]
        self.i = min(self.i + 1, len(self.toks) - 1)
        return tok

    def at(self, text: str, k: int = 0) -> bool:
        tok = self.peek(k)
        return tok.kind in ("op", "id") and tok.text == text

    def expect(self, text: str) -> _Tok:
        tok = self.next()
        if tok.text != text or tok.kind not in ("op", "id"):
            raise ScriptError(f"expected {text!r}, got {tok.text or 'end of statement'!r}", tok.pos)
        return tok

    def fail(self, what: str) -> ScriptError:
        tok = self.peek()
        return ScriptError(f"{what}, got {tok.text or 'end of statement'!r}", tok.pos)

    # statements
    def top(self) -> tuple[Node, str]:
        body = self.pipe()
        term = self.next()
        if term.text not in (";", ",") or self.peek().kind != "end":
            raise ScriptError(f"unexpected {term.text!r}", term.pos)
        return body, term.text

    def seq(self) -> Block:
        items: list[tuple[Node, str]] = []
        while not self.at("}"):
            node = self.pipe()
            sep = ";"
            if self.at(";") or self.at(","):
                sep = self.next().text
            elif not self.at("}"):
                raise self.fail("expected ';', ',' or '}'")
            items.append((node, sep))
        return Block(tuple(items))

    def pipe(self) -> Node:
        items = [self.par()]
        while self.at("|"):
            self.next()
            items.append(self.par())
        return items[0] if len(items) == 1 else Strict(tuple(items))

    def par(self) -> Node:
        items = [self.tagged()]
        while self.at("&"):
            self.next()
            items.append(self.tagged())
        return items[0] if len(items) == 1 else Parallel(tuple(items))

    def tagged(self) -> Node:
        tags: list[str] = []
        while self.peek().kind == "id" and self.at(":", 1):
            tok = self.next()
            self.next()
            if len(tok.text) > 64:  # URBI_MAX_TAG_LENGTH
                raise ScriptError("tag longer than 64 characters", tok.pos)
            tags.append(tok.text)
        self.enter()
        node = self.simple()
        self.depth -= 1
        for tag in reversed(tags):
            node = Tagged(tag, node)
        return node

    def enter(self) -> None:
        """Bound the recursion (``loop loop ...``, ``if (1) if (1) ...`` nest without brackets)."""
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ScriptError(f"statement nested deeper than {MAX_DEPTH}", self.peek().pos)

    def skip_balanced(self) -> None:
        """Skip to the next separator at this nesting level (for statements we do not model)."""
        depth = 0
        while True:
            tok = self.peek()
            if tok.kind == "end":
                return
            if tok.kind == "op":
                if depth == 0 and tok.text in (";", ",", "|", "&", "}"):
                    return
                if tok.text in ("(", "{", "["):
                    depth += 1
                elif tok.text in (")", "}", "]"):
                    depth -= 1
            self.next()

    def paren_expr(self) -> Expr:
        self.expect("(")
        value = self.expr()
        self.expect(")")
        return value

    def simple(self) -> Node:
        tok = self.peek()
        if self.at("{"):
            self.next()
            block = self.seq()
            self.expect("}")
            return block
        if tok.kind != "id":
            return self.expr_statement()
        word = tok.text
        if word == "loop":
            self.next()
            return Loop(self.tagged())
        if word in ("loopn", "every", "timeout", "while"):
            self.next()
            head = self.paren_expr()
            body = self.tagged()
            kinds = {"loopn": LoopN, "every": Every, "timeout": Timeout, "while": While}
            return kinds[word](head, body)
        if word == "if":
            self.next()
            cond = self.paren_expr()
            then = self.tagged()
            orelse = None
            if self.at("else"):
                self.next()
                orelse = self.tagged()
            return If(cond, then, orelse)
        if word == "stop":
            self.next()
            name = self.next()
            if name.kind != "id":
                raise ScriptError("stop needs a tag name", name.pos)
            return Stop(name.text)
        if word == "echo":
            self.next()
            return Echo(self.expr())
        if word in _STANDALONE and not self.at("(", 1) and not self.at(".", 1):
            self.next()
            return Keyword(word)
        if word in _UNSUPPORTED:
            self.skip_balanced()
            return Unsupported(word)
        return self.expr_statement()

    def expr_statement(self) -> Node:
        start = self.peek()
        value = self.expr()
        if self.at("=") and isinstance(value, Name):
            self.next()
            rhs = self.expr()
            mods: list[tuple[str, Expr]] = []
            while self.peek().kind == "id" and self.at(":", 1):
                name = self.next().text
                self.next()
                mods.append((name, self.expr()))
            return Assign(value.path, rhs, tuple(mods))
        if self.at("="):
            raise ScriptError("only a name can be assigned", start.pos)
        nxt = self.peek()
        if isinstance(value, Name) and nxt.kind == "id" and nxt.text in _SWITCH_WORDS:
            return DeviceSwitch(value.path, self.next().text)
        return ExprStatement(value)

    # expressions, lowest precedence first
    _LEVELS: tuple[tuple[str, ...], ...] = (
        ("||",),
        ("&&",),
        ("==", "!=", "<", ">", "<=", ">="),
        ("+", "-"),
        ("*", "/", "%"),
        ("^",),
    )

    def expr(self, level: int = 0) -> Expr:
        if level == len(self._LEVELS):
            return self.unary()
        left = self.expr(level + 1)
        ops = self._LEVELS[level]
        while self.peek().kind == "op" and self.peek().text in ops:
            op = self.next().text
            left = BinOp(op, left, self.expr(level + 1))
        return left

    def unary(self) -> Expr:
        ops: list[str] = []
        while self.at("-") or self.at("!") or self.at("+"):
            ops.append(self.next().text)
        value = self.primary()
        for op in reversed(ops):
            if op == "-" and isinstance(value, Number):
                value = Number(-value.value)
            elif op != "+":
                value = Unary(op, value)
        return value

    def primary(self) -> Expr:
        self.enter()
        value = self.atom()
        self.depth -= 1
        return value

    def atom(self) -> Expr:
        tok = self.next()
        if tok.kind == "num":
            return Number(float(tok.value))  # type: ignore[arg-type]
        if tok.kind == "str":
            return String(str(tok.value))
        if tok.kind == "op" and tok.text == "(":
            value = self.expr()
            self.expect(")")
            return value
        if tok.kind == "op" and tok.text == "[":
            items: list[Expr] = []
            while not self.at("]"):
                items.append(self.expr())
                if not self.at("]"):
                    self.expect(",")
            self.next()
            return ListLit(tuple(items))
        if tok.kind == "id" and tok.text in ("BIN", "bin"):
            return self.binary(tok)
        if tok.kind == "id":
            if tok.text in ("true", "false"):
                return Number(1.0 if tok.text == "true" else 0.0)
            path = [tok.text]
            while self.at(".") and self.peek(1).kind == "id":
                self.next()
                path.append(self.next().text)
            if self.at("("):
                self.next()
                args: list[Expr] = []
                while not self.at(")"):
                    args.append(self.expr())
                    if not self.at(")"):
                        self.expect(",")
                self.next()
                return Call(tuple(path), tuple(args))
            return Name(tuple(path))
        raise ScriptError(f"unexpected {tok.text or 'end of statement'!r}", tok.pos)

    def binary(self, tok: _Tok) -> Binary:
        size_tok = self.next()
        if size_tok.kind != "num" or not size_tok.text.isdigit():
            raise ScriptError("BIN needs a size in bytes", size_tok.pos)
        if self.payload is None:
            raise ScriptError("only one BIN value per statement", tok.pos)
        params: list[str | float] = []
        while self.peek().kind in ("id", "num") and not self.at(":", 1):
            p = self.next()
            params.append(p.text if p.kind == "id" else float(p.value))  # type: ignore[arg-type]
        data, self.payload = self.payload, None
        return Binary(int(size_tok.text), tuple(params), data)


# ----------------------------------------------------------------------------- splitter

# States of the byte scanner.
_CODE, _STRING, _LINE_COMMENT, _BLOCK_COMMENT, _SKIP, _PAYLOAD, _DISCARD = range(7)
_CODE_SPECIAL = re.compile(rb'[";,{}()\[\]/#]')
_STRING_SPECIAL = re.compile(rb'["\\\n]')
_RESYNC = re.compile(rb"[;,\n]")
# A whole statement without strings, comments, brackets or nested parentheses, up to its ';' or
# ',' (``drvR17: emulator.advance(32);``): what the byte scanner would find one special byte at a
# time, found in one match (clients send a few such statements every work cycle).
_PLAIN = rb'[^";,{}()\[\]/#]*'
_SIMPLE_STATEMENT = re.compile(_PLAIN + rb"(?:\(" + _PLAIN + rb"\)" + _PLAIN + rb")*[;,]")
_OPENERS = {ord("{"): ord("}"), ord("("): ord(")"), ord("["): ord("]")}
_CLOSERS = frozenset(_OPENERS.values())
_TERMINATORS = frozenset(b";,")
# ``tag: rest``: one leading tag (the lexer's identifier, blanks around it; ':' never starts a
# longer operator). Clients put a fresh tag on each request (``drvR17: emulator.advance(32);``),
# so the parse cache keys such statements by ``rest``.
_TAG_PREFIX = re.compile(r"[ \t\r\n\f\v]*([A-Za-z_][A-Za-z0-9_]*)[ \t\r\n\f\v]*:(.*)", re.DOTALL)
_MAX_TAG = 64  # URBI_MAX_TAG_LENGTH
PARSE_CACHE_SIZE = 256  # statements; a client repeats a handful of them every work cycle


class ScriptParser:
    """Incremental URBI script parser; see the module docstring."""

    def __init__(self, *, max_statement: int = MAX_STATEMENT, max_binary: int = MAX_BINARY) -> None:
        self.max_statement = max_statement
        self.max_binary = max_binary
        self._buf = bytearray()
        self._base = 0  # stream offset of _buf[0]
        self._pos = 0  # index in _buf where scanning resumes
        self._state = _CODE
        self._stack: list[int] = []
        # Nothing but plain code read of this statement yet (at depth 0): _SIMPLE_STATEMENT may
        # match the rest. Each miss moves on (more bytes, or a special byte that ends this).
        self._plain = True
        self._pending: tuple[list[_Tok], int, str, int] | None = None  # tokens waiting for payload
        self._remaining = 0  # payload bytes still to collect or discard
        self._out: deque[Statement | ScriptError] = deque()
        # Parsed statements by text (or by the text after a leading tag): syntax trees are
        # immutable and hold no stream offsets, so a repeated statement is parsed once.
        self._cache: dict[str | tuple[str], tuple[Node, str]] = {}

    @property
    def buffered(self) -> int:
        """Bytes held (unparsed input plus any partial statement or payload)."""
        return len(self._buf)

    def feed(self, data: bytes) -> None:
        """Add received bytes; any split of the stream gives the same statements."""
        self._buf += data

    def next_statement(self) -> Statement | None:
        """The next complete statement, None if more bytes are needed; raises ScriptError."""
        while not self._out and self._scan():
            pass
        if not self._out:
            return None
        item = self._out.popleft()
        if isinstance(item, ScriptError):
            raise item
        return item

    # -- scanning -------------------------------------------------------------------------

    def _scan(self) -> bool:
        """Advance the scanner by one step; False when it needs more bytes."""
        buf = self._buf
        state = self._state
        if state in (_PAYLOAD, _DISCARD):
            return self._take_payload()
        if state == _SKIP:
            m = _RESYNC.search(buf, self._pos)
            if m is None:
                self._drop_to(len(buf))
                return False
            self._drop_to(m.end())
            self._state = _CODE
            return True
        # Everything is searched below the cap, so a statement fails at the same byte however
        # the stream was split.
        limit = self.max_statement
        end = min(len(buf), limit)
        if state == _CODE:
            if self._plain:
                m = _SIMPLE_STATEMENT.match(buf, self._pos, end)
                if m is not None:
                    self._complete(m.end() - 1)
                    return True
            m = _CODE_SPECIAL.search(buf, self._pos, end)
            if m is None:
                return self._wait_or_fail(end)
            i = m.start()
            c = buf[i]
            if c not in _TERMINATORS or self._stack:
                self._plain = False  # this statement is not a plain one: no more matches for it
            if c == 0x22:  # "
                self._state = _STRING
            elif c == 0x23:  # #
                self._state = _LINE_COMMENT
            elif c == 0x2F:  # '/': a comment opener needs the next byte
                if i + 1 >= end:
                    return self._wait_or_fail(i)
                if buf[i + 1] in (0x2F, 0x2A):
                    self._state = _LINE_COMMENT if buf[i + 1] == 0x2F else _BLOCK_COMMENT
                    i += 1
            elif c in _OPENERS:
                if len(self._stack) >= MAX_DEPTH:
                    return self._fail(f"nesting deeper than {MAX_DEPTH}", i)
                self._stack.append(_OPENERS[c])
            elif c in _CLOSERS:
                if not self._stack or self._stack[-1] != c:
                    return self._fail(f"unbalanced {chr(c)!r}", i)
                self._stack.pop()
            elif not self._stack:  # ';' or ',' at depth 0 ends the statement
                self._complete(i)
                return True
            self._pos = i + 1
            return True
        if state == _STRING:
            m = _STRING_SPECIAL.search(buf, self._pos, end)
            if m is None:
                return self._wait_or_fail(end)
            i = m.start()
            if buf[i] == 0x0A:  # strings are one line: a stray quote must not eat the script
                return self._fail("newline inside a string", i)
            if buf[i] == 0x5C:  # a backslash escapes the next byte
                if i + 1 >= end:
                    return self._wait_or_fail(i)
                self._pos = i + 2
            else:
                self._state = _CODE
                self._pos = i + 1
            return True
        if state == _LINE_COMMENT:
            i = buf.find(b"\n", self._pos, end)
            if i < 0:
                return self._wait_or_fail(end)
            self._state = _CODE
            self._pos = i + 1
            return True
        i = buf.find(b"*/", self._pos, end)  # _BLOCK_COMMENT
        if i < 0:
            return self._wait_or_fail(max(self._pos, end - 1))  # a trailing '*' may close it
        self._state = _CODE
        self._pos = i + 2
        return True

    def _wait_or_fail(self, resume: int) -> bool:
        """No terminator below the cap yet: wait for bytes, or fail once the cap is reached."""
        if len(self._buf) < self.max_statement:
            self._pos = resume
            return False
        return self._fail(f"statement longer than {self.max_statement} bytes", self.max_statement)

    def _fail(self, reason: str, index: int) -> bool:
        self._out.append(ScriptError(reason, self._base + index))
        self._stack.clear()
        self._state = _SKIP
        self._pos = index
        return True

    def _drop_to(self, index: int) -> None:
        """Forget bytes before ``index`` (they belong to a finished or skipped statement)."""
        self._plain = True
        del self._buf[:index]  # O(1) at the front of a bytearray
        self._base += index
        self._pos = max(self._pos - index, 0)

    def _complete(self, term: int) -> None:
        raw = bytes(self._buf[: term + 1])
        offset = self._base
        self._drop_to(term + 1)
        self._state = _CODE
        text = raw.decode("latin-1")
        if self._from_cache(text, offset):
            return
        try:
            toks = _tokenize(text, offset)
            size = _binary_size(toks)
        except ScriptError as err:
            self._out.append(err)
            return
        if len(toks) == 2:  # an empty statement: just the terminator
            return
        if size is None:
            self._parse(toks, None, text[-1], offset, text)
            return
        self._remaining = size
        if size > self.max_binary:
            self._out.append(
                ScriptError(f"BIN payload of {size} bytes exceeds {self.max_binary}", offset)
            )
            self._state = _DISCARD
        else:
            self._pending = (toks, size, text[-1], offset)
            self._state = _PAYLOAD

    def _take_payload(self) -> bool:
        if self._state == _DISCARD:
            n = min(self._remaining, len(self._buf))
            self._drop_to(n)
            self._remaining -= n
            if self._remaining:
                return False
            self._state = _CODE
            return True
        assert self._pending is not None
        toks, size, term, offset = self._pending
        if len(self._buf) < size:
            return False
        payload = bytes(self._buf[:size])
        self._drop_to(size)
        self._pending = None
        self._remaining = 0
        self._state = _CODE
        self._parse(toks, payload, term, offset)
        return True

    def _parse(
        self, toks: list[_Tok], payload: bytes | None, term: str, offset: int, text: str = ""
    ) -> None:
        try:
            body, term = _Grammar(toks, payload).top()
        except ScriptError as err:
            self._out.append(err)
            return
        self._out.append(Statement(body, term, offset))
        if text:  # no BIN payload: the text alone decides the tree
            self._remember(text, body, term)

    # -- the parse cache ------------------------------------------------------------------

    def _from_cache(self, text: str, offset: int) -> bool:
        """Emit the statement ``text`` from the cache; False if it has to be parsed."""
        cache = self._cache
        key: str | tuple[str] = text
        hit = cache.get(key)
        tag = None
        if hit is None:
            m = _TAG_PREFIX.fullmatch(text)
            if m is None or len(m.group(1)) > _MAX_TAG:
                return False
            tag, key = m.group(1), (m.group(2),)
            hit = cache.get(key)
            if hit is None:
                return False
        cache[key] = cache.pop(key)  # most recently used last
        body, term = hit
        self._out.append(Statement(body if tag is None else Tagged(tag, body), term, offset))
        return True

    def _remember(self, text: str, body: Node, term: str) -> None:
        """Cache a parsed statement: ``tag: rest`` parses to ``Tagged(tag, <rest's tree>)``
        whatever the tag (the grammar only checks its length), so it is kept by ``rest``."""
        m = _TAG_PREFIX.fullmatch(text)
        if m is not None and type(body) is Tagged and body.tag == m.group(1):
            key: str | tuple[str] = (m.group(2),)
            value = (body.body, term)
        else:
            key, value = text, (body, term)
        cache = self._cache
        if len(cache) >= PARSE_CACHE_SIZE:
            del cache[next(iter(cache))]  # the least recently used
        cache[key] = value


def drain(parser: ScriptParser) -> list[Statement | ScriptError]:
    """Every complete statement the parser holds, and the errors among them, in stream order."""
    out: list[Statement | ScriptError] = []
    while True:
        try:
            stmt = parser.next_statement()
        except ScriptError as err:
            out.append(err)
            continue
        if stmt is None:
            return out
        out.append(stmt)


def parse_script(data: bytes) -> list[Statement | ScriptError]:
    """Parse a complete script in one go: statements and errors in stream order."""
    parser = ScriptParser()
    parser.feed(data)
    return drain(parser)
