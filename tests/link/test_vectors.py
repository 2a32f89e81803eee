"""The vectors of protocols/LINK.md, loaded from the markdown itself so doc and code agree."""

from __future__ import annotations

import ast
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import protocols.link as link
from protocols.errors import ProtocolError
from protocols.link import Envelope, MessageType, Stream, VersionMismatch, pack, unpack

SPEC = Path(__file__).resolve().parents[2] / "protocols" / "LINK.md"
_BLOCK_RE = re.compile(r"^```link-vector\n(.*?)^```$", re.M | re.S)
_NAMES = {
    name: getattr(link, name) for name in link.__all__ if isinstance(getattr(link, name), type)
}
_ENUMS = {"MessageType": MessageType, "Stream": Stream}


def _value(node: ast.AST):
    """A literal, allowing nan, enum members, constructors of protocols.link and bytes + bytes."""
    if isinstance(node, ast.Name) and node.id in ("nan", "inf"):
        return float(node.id)
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
        return getattr(_ENUMS[node.value.id], node.attr)
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_value(node.operand)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        return _value(node.left) + _value(node.right)
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
        kwargs = {kw.arg: _value(kw.value) for kw in node.keywords}
        if node.func.id == "ProtocolError":
            return ("error", "ProtocolError", kwargs)
        if node.func.id == "VersionMismatch":
            return ("error", "VersionMismatch", kwargs)
        return _NAMES[node.func.id](*[_value(a) for a in node.args], **kwargs)
    if isinstance(node, ast.Tuple):
        return tuple(_value(e) for e in node.elts)
    if isinstance(node, ast.List):
        return [_value(e) for e in node.elts]
    if isinstance(node, ast.Dict):
        return {_value(k): _value(v) for k, v in zip(node.keys, node.values, strict=True)}
    return ast.literal_eval(node)


def _parse(text: str):
    return _value(ast.parse(text, mode="eval").body)


@dataclass
class Vector:
    name: str = ""
    wire: bytes = b""
    envelope: Envelope | None = None
    body: object = None
    error: tuple | None = None
    encode: str = "no"
    lines: list[str] = field(default_factory=list)


def load_vectors() -> list[Vector]:
    vectors = []
    for block in _BLOCK_RE.findall(SPEC.read_text(encoding="utf-8")):
        vector = Vector()
        for line in block.splitlines():
            key, _, text = line.partition(": ")
            if key == "hex":
                vector.wire += bytes.fromhex(text.replace(" ", ""))
            elif key == "wire":
                vector.wire += _parse(text)
            elif key in ("envelope", "body", "error"):
                setattr(vector, key, _parse(text))
            elif key in ("name", "encode"):
                setattr(vector, key, text)
            else:
                raise AssertionError(f"unknown key {key!r} in {block!r}")
        assert vector.encode in ("exact", "no"), vector.name
        assert (vector.error is None) == (vector.body is not None), vector.name
        vectors.append(vector)
    return vectors


VECTORS = load_vectors()
GOOD = [v for v in VECTORS if v.error is None]
BAD = [v for v in VECTORS if v.error is not None]


def same(a, b) -> bool:
    """Equality where NaN equals NaN (robot_time, observation values)."""
    return repr(a) == repr(b)


def test_the_spec_covers_every_message_and_stream():
    kinds = {v.envelope.type for v in GOOD}
    assert kinds == set(MessageType)
    assert {v.envelope.stream for v in GOOD} == set(Stream)
    assert {v.error[1] for v in BAD} == {"ProtocolError", "VersionMismatch"}
    assert len(BAD) >= 15


@pytest.mark.parametrize("vector", GOOD, ids=lambda v: v.name)
def test_vector_decodes(vector):
    envelope, body = unpack(vector.wire)
    assert same(envelope, vector.envelope)
    assert same(body, vector.body)


@pytest.mark.parametrize("vector", [v for v in GOOD if v.encode == "exact"], ids=lambda v: v.name)
def test_vector_encodes_exactly(vector):
    e = vector.envelope
    frame = pack(vector.body, seq=e.seq, ref=e.ref, robot_time=e.robot_time, send_time=e.send_time)
    assert frame == vector.wire


@pytest.mark.parametrize("vector", BAD, ids=lambda v: v.name)
def test_malformed_vector_gives_its_typed_error(vector):
    _, kind, expected = vector.error
    with pytest.raises(ProtocolError) as info:
        unpack(vector.wire)
    assert type(info.value).__name__ == kind
    assert info.value.offset == expected["offset"]
    assert info.value.reason  # says what is wrong
    if kind == "VersionMismatch":
        assert isinstance(info.value, VersionMismatch)
        assert info.value.peer_major == expected["peer_major"]
        assert "2.x" in str(info.value) and "1.x" in str(info.value)


@pytest.mark.parametrize("vector", GOOD, ids=lambda v: v.name)
def test_every_truncation_and_byte_flip_is_decoded_or_typed(vector):
    wire = vector.wire
    for cut in range(len(wire)):
        with pytest.raises(ProtocolError):
            unpack(wire[:cut])
    for i in range(len(wire)):
        damaged = bytearray(wire)
        damaged[i] ^= 0xFF
        try:
            unpack(bytes(damaged))
        except ProtocolError as err:
            assert err.offset is None or 0 <= err.offset <= len(wire)


def test_nan_robot_time_survives_a_round_trip():
    envelope, _ = unpack(pack(link.Heartbeat("a", "b")))
    assert math.isnan(envelope.robot_time)
