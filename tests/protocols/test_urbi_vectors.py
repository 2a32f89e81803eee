"""The vectors of protocols/URBI.md, loaded from the markdown itself so doc and code agree."""

from __future__ import annotations

import ast
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocols.errors import ProtocolError
from protocols.urbi import Message, UrbiDecoder, commands, encode
from protocols.urbi.messages import MESSAGE_TYPES

SPEC = Path(__file__).resolve().parents[2] / "protocols" / "URBI.md"
_BLOCK_RE = re.compile(r"^```(urbi-vector|urbi-command)\n(.*?)^```$", re.M | re.S)
_MESSAGES = {cls.__name__: cls for cls in MESSAGE_TYPES}
_BUILDERS = "statement assign read motor loop every stop ping call upload".split()  # noqa: SIM905
_COMMANDS = {name: getattr(commands, name) for name in _BUILDERS}


# -- decoding helpers shared by the URBI test modules ------------------------------------------


def drain(decoder: UrbiDecoder, events: list) -> None:
    """Append every message and error the decoder can produce now; errors as tuples."""
    errors_allowed = decoder.buffered + 1  # each error must consume at least one byte
    while True:
        try:
            message = decoder.next_message()
        except ProtocolError as exc:
            assert isinstance(exc.offset, int) and exc.reason
            events.append(("error", exc.offset, exc.reason))
            errors_allowed -= 1
            assert errors_allowed >= 0, "decoder raised without consuming input"
            continue
        if message is None:
            return
        events.append(message)


def decode_chunks(chunks, **options) -> tuple[list, int]:
    """Feed chunks one by one, draining after each; return (events, bytes still buffered)."""
    decoder = UrbiDecoder(**options)
    events: list = []
    for chunk in chunks:
        decoder.feed(chunk)
        drain(decoder, events)
    return events, decoder.buffered


def comparable(events: list) -> list[str]:
    """Events in a form where NaN equals NaN and an error is its offset."""
    return [f"error@{e[1]}" if isinstance(e, tuple) else repr(e) for e in events]


def split(data: bytes, cuts) -> list[bytes]:
    points = sorted({0, len(data), *(c % (len(data) + 1) for c in cuts)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


# -- loading the spec ---------------------------------------------------------------------------


def _value(node: ast.AST):
    """A literal, allowing nan/inf, unary minus, bytes + bytes and bytes * int."""
    if isinstance(node, ast.Name) and node.id in ("nan", "inf"):
        return float(node.id)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_value(node.operand)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _value(node.left) + _value(node.right)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Mult):
        return _value(node.left) * _value(node.right)
    if isinstance(node, ast.Tuple):
        return tuple(_value(element) for element in node.elts)
    return ast.literal_eval(node)


def _call(text: str, namespace: dict):
    node = ast.parse(text, mode="eval").body
    assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name), text
    args = [_value(arg) for arg in node.args]
    kwargs = {kw.arg: _value(kw.value) for kw in node.keywords}
    if node.func.id == "ProtocolError":
        return ("error", kwargs["offset"])
    return namespace[node.func.id](*args, **kwargs)


@dataclass
class Vector:
    name: str
    wire: bytes = b""
    decode: list = field(default_factory=list)
    options: dict = field(default_factory=dict)
    buffered: int = 0
    encode: str = "no"


@dataclass
class CommandVector:
    call: str
    wire: bytes | None = None
    raises: str | None = None


def load_vectors() -> tuple[list[Vector], list[CommandVector]]:
    vectors, command_vectors = [], []
    for kind, body in _BLOCK_RE.findall(SPEC.read_text(encoding="utf-8")):
        fields = [line.split(": ", 1) for line in body.splitlines() if line.strip()]
        if kind == "urbi-vector":
            vector = Vector(name="")
            for key, text in fields:
                if key == "wire":
                    vector.wire += _value(ast.parse(text, mode="eval").body)
                elif key == "decode":
                    vector.decode.append(_call(text, _MESSAGES))
                elif key == "options":
                    vector.options = json.loads(text)
                elif key == "buffered":
                    vector.buffered = int(text)
                elif key in ("name", "encode"):
                    setattr(vector, key, text)
                else:
                    raise AssertionError(f"unknown key {key!r} in {body!r}")
            assert vector.encode in ("exact", "legacy", "no"), vector.name
            vectors.append(vector)
        else:
            values = dict(fields)
            wire = values.get("wire")
            command_vectors.append(
                CommandVector(
                    call=values["call"],
                    wire=None if wire is None else _value(ast.parse(wire, mode="eval").body),
                    raises=values.get("raises"),
                )
            )
    return vectors, command_vectors


VECTORS, COMMAND_VECTORS = load_vectors()
PLAIN = [v for v in VECTORS if not v.options]
ALL_WIRE = b"".join(v.wire for v in PLAIN)


def test_spec_has_vectors_of_every_message_kind():
    kinds = {type(m) for v in VECTORS for m in v.decode if isinstance(m, Message)}
    assert kinds == set(MESSAGE_TYPES)
    assert any(isinstance(m, tuple) for v in VECTORS for m in v.decode)  # errors too
    assert len(COMMAND_VECTORS) >= 20
    used = {ast.parse(c.call, mode="eval").body.func.id for c in COMMAND_VECTORS}
    assert used == set(_BUILDERS)


@pytest.mark.parametrize("vector", VECTORS, ids=lambda v: v.name)
def test_vector_decodes_whole(vector):
    events, buffered = decode_chunks([vector.wire], **vector.options)
    assert comparable(events) == comparable(vector.decode)
    assert buffered == vector.buffered


@pytest.mark.parametrize("vector", VECTORS, ids=lambda v: v.name)
def test_vector_decodes_byte_by_byte(vector):
    chunks = [vector.wire[i : i + 1] for i in range(len(vector.wire))]
    events, buffered = decode_chunks(chunks, **vector.options)
    assert comparable(events) == comparable(vector.decode)
    assert buffered == vector.buffered


@pytest.mark.parametrize("vector", [v for v in VECTORS if v.encode != "no"], ids=lambda v: v.name)
def test_vector_encodes_exactly(vector):
    legacy = vector.encode == "legacy"
    assert b"".join(encode(m, legacy_bin_spacing=legacy) for m in vector.decode) == vector.wire


@pytest.mark.parametrize("vector", COMMAND_VECTORS, ids=lambda c: c.call[:60])
def test_command_vector(vector):
    if vector.raises is not None:
        with pytest.raises(getattr(commands, vector.raises)):
            _call(vector.call, _COMMANDS)
    else:
        assert _call(vector.call, _COMMANDS) == vector.wire


def _expected_plain_stream() -> list:
    expected = []
    offset = 0
    for vector in PLAIN:
        if vector.buffered:
            continue
        expected += [("error", e[1] + offset) if isinstance(e, tuple) else e for e in vector.decode]
        offset += len(vector.wire)
    return expected


def test_concatenated_vectors_decode_to_the_concatenated_messages():
    # Vectors that leave bytes waiting would swallow the next one; keep them out.
    stream = b"".join(v.wire for v in PLAIN if not v.buffered)
    events, buffered = decode_chunks([stream])
    assert comparable(events) == comparable(_expected_plain_stream())
    assert buffered == 0


def test_concatenated_vectors_byte_by_byte_equal_whole():
    whole, whole_buffered = decode_chunks([ALL_WIRE])
    chunks = [ALL_WIRE[i : i + 1] for i in range(len(ALL_WIRE))]
    events, buffered = decode_chunks(chunks)
    assert comparable(events) == comparable(whole)
    assert buffered == whole_buffered


@settings(max_examples=150, deadline=None)
@given(st.lists(st.integers(min_value=0), max_size=40))
def test_any_split_of_the_vectors_decodes_the_same(cuts):
    whole, whole_buffered = decode_chunks([ALL_WIRE])
    events, buffered = decode_chunks(split(ALL_WIRE, cuts))
    # The same events, errors included with their reasons and offsets.
    assert [e if isinstance(e, tuple) else repr(e) for e in events] == [
        e if isinstance(e, tuple) else repr(e) for e in whole
    ]
    assert buffered == whole_buffered
