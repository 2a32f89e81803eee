"""The lexer and the recursive-descent grammar of one client URBI 1.0 statement.

:class:`~protocols.urbi.script.ScriptParser` finds where a statement ends in the byte stream;
this module turns its text into tokens (:func:`tokenize`) and the tokens into a syntax tree
(:func:`parse_tokens`, the nodes of :mod:`protocols.urbi.syntax`). Faults raise
:class:`ScriptError` at the absolute stream offset of the offending token.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

from protocols.errors import ProtocolError
from protocols.urbi.messages import MAX_TAG_LENGTH
from protocols.urbi.syntax import (
    Assign,
    At,
    Binary,
    BinOp,
    Block,
    Call,
    DeviceSwitch,
    Echo,
    Every,
    Expr,
    ExprStatement,
    For,
    Foreach,
    If,
    Keyword,
    ListLit,
    Loop,
    LoopN,
    Name,
    Node,
    Number,
    Parallel,
    Stop,
    Strict,
    String,
    Tagged,
    Timeout,
    Unary,
    Unsupported,
    Whenever,
    While,
)

__all__ = [
    "MAX_DEPTH",
    "NUMBER",
    "ScriptError",
    "Token",
    "binary_size",
    "number_value",
    "parse_tokens",
    "tokenize",
]

MAX_DEPTH = 64  # nested brackets; keeps the recursive-descent parser far from Python's stack limit


class ScriptError(ProtocolError):
    """A client statement the parser rejects; ``offset`` is where in the stream the fault is."""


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
        "var", "function", "class", "new", "event", "onleave",
        "group", "alias", "def", "return", "stopif", "freezeif", "emit", "unblock", "block",
        "unfreeze", "freeze", "killall", "disconnect", "info", "undef", "delete", "load", "exec",
    )
)
_SWITCH_WORDS = frozenset(("on", "off", "switch"))
_STEPS = frozenset(("++", "--", "+=", "-="))  # the step forms of a ``for`` head
_TIME_UNITS = {"ms": 1.0, "s": 1000.0, "m": 60000.0, "h": 3600000.0}

# ----------------------------------------------------------------------------- lexer

# A numeric literal and its time unit (the parse cache finds them in a statement's text too).
NUMBER = r"(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)(?P<unit>ms|s|m|h)?(?![A-Za-z0-9_])"
_TOKEN = re.compile(
    r"""
    (?P<ws>[ \t\r\n\f\v]+|//[^\n]*|\#[^\n]*|/\*.*?\*/)
  | """
    + NUMBER
    + r"""
  | (?P<id>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<str>"(?:[^"\\\n]|\\.)*")
  | (?P<op>&&|\|\||==|!=|<=|>=|->|\+\+|--|\+=|-=|[-+*/%^<>=!~'{}()\[\];,:.|&])
    """,
    re.VERBOSE | re.DOTALL,
)
_ESCAPES = {"n": "\n", "t": "\t", "\\": "\\", '"': '"', "r": "\r"}


@dataclass(frozen=True, slots=True)
class Token:
    kind: str  # "num", "id", "str", "op", "end"
    text: str
    value: float | str | None
    pos: int  # absolute stream offset


def _unescape(body: str) -> str:
    return re.sub(r"\\(.)", lambda m: _ESCAPES.get(m.group(1), m.group(1)), body, flags=re.DOTALL)


def number_value(num: str, unit: str | None) -> float:
    """The value of a numeric literal (:data:`NUMBER`'s groups): durations in milliseconds."""
    return float(num) * (_TIME_UNITS[unit] if unit else 1.0)


def tokenize(text: str, base: int) -> list[Token]:
    toks: list[Token] = []
    i, n = 0, len(text)
    while i < n:
        m = _TOKEN.match(text, i)
        if m is None:
            raise ScriptError(f"unexpected character {text[i]!r}", base + i)
        kind = m.lastgroup if m.lastgroup != "unit" else "num"
        if kind == "num":
            value = number_value(m.group("num"), m.group("unit"))
            toks.append(Token("num", m.group(0), value, base + i))
        elif kind == "str":
            toks.append(Token("str", m.group(0), _unescape(m.group(0)[1:-1]), base + i))
        elif kind != "ws":
            toks.append(Token(kind, m.group(0), None, base + i))
        i = m.end()
    toks.append(Token("end", "", None, base + n))
    return toks


def binary_size(toks: list[Token]) -> int | None:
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

    def __init__(self, toks: list[Token], payload: bytes | None) -> None:
        self.toks = toks
        self.i = 0
        self.depth = 0
        self.payload = payload

    # token helpers
    def peek(self, k: int = 0) -> Token:
        return self.toks[min(self.i + k, len(self.toks) - 1)]

    def next(self) -> Token:
        tok = self.toks[self.i]
        self.i = min(self.i + 1, len(self.toks) - 1)
        return tok

    def at(self, text: str, k: int = 0) -> bool:
        tok = self.peek(k)
        return tok.kind in ("op", "id") and tok.text == text

    def at_shift(self, k: int) -> bool:
        """``<<`` at ``k``: two adjacent ``<`` (the lexer has no ``<<``, so that every statement
        without it lexes as before)."""
        first, second = self.peek(k), self.peek(k + 1)
        return self.at("<", k) and self.at("<", k + 1) and second.pos == first.pos + 1

    def expect(self, text: str) -> Token:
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
        while self.peek().kind == "id" and (self.at(":", 1) or self.at_shift(1)):
            shift = not self.at(":", 1)  # ``tag << stmt`` is another spelling of ``tag: stmt``
            tok = self.next()
            self.next()
            if shift:
                self.next()
            if len(tok.text) > MAX_TAG_LENGTH:
                raise ScriptError(f"tag longer than {MAX_TAG_LENGTH} characters", tok.pos)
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
        if word == "for":
            self.next()
            self.expect("(")
            init = None if self.at(";") else self.clause()
            self.expect(";")
            cond = self.expr()
            self.expect(";")
            step = None if self.at(")") else self.clause()
            self.expect(")")
            return For(init, cond, step, self.tagged())
        if word == "foreach":
            self.next()
            at = self.peek()
            var = self.atom()
            if not isinstance(var, Name):
                raise ScriptError("foreach needs a variable name", at.pos)
            self.expect("in")
            items = self.expr()
            return Foreach(var.path, items, self.tagged())
        if word in ("at", "whenever"):
            self.next()
            self.expect("(")
            cond = self.expr()
            hold = None
            if self.at("~"):  # the soft test: ``chinSensor ~ 2s``
                self.next()
                hold = self.expr()
            self.expect(")")
            body = self.tagged()
            if word == "whenever":
                if not self.at("else"):
                    return Whenever(cond, hold, body)
                self.next()
                return Whenever(cond, hold, body, self.tagged())
            leave = None
            if self.at("onleave"):
                self.next()
                leave = self.tagged()
            return At(cond, hold, body, leave)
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

    def clause(self) -> Node:
        """A ``for`` head's init or step: a statement, or ``x++`` / ``x--`` / ``x += e`` /
        ``x -= e`` (taken only here, so that every other statement parses as before)."""
        start = self.i
        if self.peek().kind == "id" and self.peek().text not in ("BIN", "bin"):
            target = self.atom()
            nxt = self.peek()
            if isinstance(target, Name) and nxt.kind == "op" and nxt.text in _STEPS:
                self.next()
                step = Number(1.0) if nxt.text in ("++", "--") else self.expr()
                return Assign(target.path, BinOp(nxt.text[0], target, step))
            self.i = start  # not a step: read it again as a statement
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

    def binary(self, tok: Token) -> Binary:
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


def parse_tokens(toks: list[Token], payload: bytes | None) -> tuple[Node, str]:
    """The syntax tree of one statement's tokens (:func:`tokenize`, ending with its terminator)
    and its terminator (``;`` or ``,``); ``payload`` is the statement's BIN bytes, if any.

    Raises :class:`ScriptError` if the tokens do not form a statement.
    """
    return _Grammar(toks, payload).top()
