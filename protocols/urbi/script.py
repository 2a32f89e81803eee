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

This module is the statement scanner (where statements end, BIN payloads, the parse cache); the
lexer and grammar are :mod:`protocols.urbi.grammar`, the tree's nodes :mod:`protocols.urbi.syntax`,
which the kernel imports from there.
"""

from __future__ import annotations

import re
from collections import deque
from typing import Any

from protocols.urbi.grammar import (
    MAX_DEPTH,
    NUMBER,
    ScriptError,
    Token,
    binary_size,
    number_value,
    parse_tokens,
    tokenize,
)
from protocols.urbi.messages import MAX_TAG_LENGTH
from protocols.urbi.syntax import (
    Node,
    Number,
    Statement,
    Tagged,
)

__all__ = [
    "MAX_BINARY",
    "MAX_STATEMENT",
    "ScriptError",
    "ScriptParser",
    "drain",
    "parse_script",
]

MAX_STATEMENT = 32768  # bytes; the URBI-for-Aibo receive queue holds at most 32 KiB
MAX_BINARY = 1_048_576  # bytes; the largest BIN payload kept (the kernel's send-queue size)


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
PARSE_CACHE_SIZE = 256  # statements; a client repeats a handful of them every work cycle
_Entry = tuple[Node, str]  # a cached tree (without its leading tag) and its terminator
# Statements that differ only in their numbers (``robot.walkspeed = 2340;``, ``emulator.frame(
# 1312);``) share a template: the text with each numeric literal replaced by _MARK (a character
# the lexer rejects, so texts that hold one are never templated). A literal is only taken where
# the lexer can start one whatever the literal: not after a word character or '.' (it would
# extend an identifier or a number); see _template.
_LITERAL = re.compile(r"(?<![A-Za-z0-9_.])" + NUMBER)
_MARK = "\x00"
# What a template's tree holds in place of literal k: _SENTINEL + k * _SENTINEL_STEP (negated
# by a unary minus), exact floats no literal-free node (0 or 1: true, false, ++) can equal.
_SENTINEL = 2.0**1000
_SENTINEL_STEP = 2.0**948  # the spacing of floats at 2**1000: each k its own float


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
        self._pending: tuple[list[Token], int, str, int] | None = None  # tokens waiting for payload
        self._remaining = 0  # payload bytes still to collect or discard
        self._out: deque[Statement | ScriptError] = deque()
        # Parsed statements by text (or by the text after a leading tag): syntax trees are
        # immutable and hold no stream offsets, so a repeated statement is parsed once.
        self._cache: dict[str | tuple[str], _Entry] = {}
        # Templates (keyed as _cache is, by template text) -> (tree with sentinels, terminator).
        self._templates: dict[str | tuple[str], _Entry] = {}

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
            toks = tokenize(text, offset)
            size = binary_size(toks)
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
        self, toks: list[Token], payload: bytes | None, term: str, offset: int, text: str = ""
    ) -> None:
        try:
            body, term = parse_tokens(toks, payload)
        except ScriptError as err:
            self._out.append(err)
            return
        self._out.append(Statement(body, term, offset))
        if text:  # no BIN payload: the text alone decides the tree
            _store(self._cache, text, body, term)
            self._template(toks, text, offset)

    # -- the parse cache ------------------------------------------------------------------

    def _from_cache(self, text: str, offset: int) -> bool:
        """Emit the statement ``text`` from the cache; False if it has to be parsed."""
        found = _lookup(self._cache, text)
        if found is None:
            return self._from_templates(text, offset)
        (body, term), tag = found
        self._out.append(Statement(body if tag is None else Tagged(tag, body), term, offset))
        return True

    def _from_templates(self, text: str, offset: int) -> bool:
        """Emit ``text`` from the template of a statement that differed only in its numbers."""
        if not self._templates or _MARK in text:
            return False
        pieces = _LITERAL.split(text)  # text, then (number, unit, text) per literal
        if len(pieces) == 1:
            return False
        found = _lookup(self._templates, _MARK.join(pieces[::3]))  # a tag holds no literal
        if found is None:
            return False
        (body, term), tag = found
        body = _fill(body, list(map(number_value, pieces[1::3], pieces[2::3])))
        self._out.append(Statement(body if tag is None else Tagged(tag, body), term, offset))
        return True

    def _template(self, toks: list[Token], text: str, offset: int) -> None:
        """Keep the template of a statement just parsed (``toks``), if it has one: its tree
        with each literal's value a sentinel, so that a statement that differs only in its
        numbers gets its tree from it (:func:`_fill`).

        A template is made only when its literals are exactly the statement's number tokens.
        Then another text with the same template lexes to the same tokens but for the numbers
        at the literals: the text between them is the same, so are the tokens there (none ends
        at a literal but a blank, an operator, a string or a block comment, whatever literal
        follows: the character before it is no word character or '.'), and the lexer reads
        the same number at a literal that _LITERAL read. The grammar reads a number token only
        for its kind and, in a Number node, its value (possibly negated); statements with
        ``BIN`` sizes never come here. So the tree is the template's with the sentinels
        replaced, and a text the grammar rejects never has a template.
        """
        if _MARK in text:  # (the lexer rejected it)
            return
        literals = list(_LITERAL.finditer(text))
        numbers = [t for t in toks if t.kind == "num"]
        if not literals or [(m.start() + offset, m.group()) for m in literals] != [
            (t.pos, t.text) for t in numbers
        ]:
            return
        sentinels = iter(_SENTINEL + k * _SENTINEL_STEP for k in range(len(numbers)))
        marked = [
            t if t.kind != "num" else Token("num", t.text, next(sentinels), t.pos) for t in toks
        ]
        body, term = parse_tokens(marked, None)  # parses as toks did
        _store(self._templates, _MARK.join(_LITERAL.split(text)[::3]), body, term)


def _lookup(
    table: dict[str | tuple[str], _Entry], text: str
) -> tuple[_Entry, str | None] | None:
    """``text``'s entry in ``table`` (the parse cache or the templates), kept by the text or by
    the text after a leading tag (:func:`_store`), and that tag or None; marked most recently
    used. None if there is none."""
    key: str | tuple[str] = text
    tag = None
    hit = table.get(key)
    if hit is None:
        m = _TAG_PREFIX.fullmatch(text)
        if m is None or len(m.group(1)) > MAX_TAG_LENGTH:
            return None
        tag, key = m.group(1), (m.group(2),)
        hit = table.get(key)
        if hit is None:
            return None
    table[key] = table.pop(key)  # most recently used last
    return hit, tag


def _store(table: dict[str | tuple[str], _Entry], text: str, body: Node, term: str) -> None:
    """Keep a parsed statement's tree in ``table``, evicting the least recently used past
    PARSE_CACHE_SIZE: ``tag: rest`` parses to ``Tagged(tag, <rest's tree>)`` whatever the tag
    (the grammar only checks its length), so it is kept by ``rest``."""
    m = _TAG_PREFIX.fullmatch(text)
    key: str | tuple[str] = text
    if m is not None and type(body) is Tagged and body.tag == m.group(1):
        key, body = (m.group(2),), body.body
    if len(table) >= PARSE_CACHE_SIZE:
        del table[next(iter(table))]
    table[key] = (body, term)


def _fill(node: Any, values: list[float]) -> Any:
    """A template's tree (or part) with literal k's value ``values[k]`` for its sentinel."""
    kind = type(node)
    if kind is Number:
        value = node.value
        if abs(value) >= _SENTINEL:
            k = int((abs(value) - _SENTINEL) / _SENTINEL_STEP)
            return Number(values[k] if value > 0 else -values[k])
        return node
    if kind is tuple:
        return tuple([_fill(item, values) for item in node])
    names = getattr(kind, "__dataclass_fields__", None)  # a syntax node's fields, in order
    if names is None:  # a word, a path's names, a separator, None
        return node
    return kind(*[_fill(getattr(node, name), values) for name in names])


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
