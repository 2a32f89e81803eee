"""Helpers shared by the Tekkotsu codec tests: feed chunks, drain, compare."""

from __future__ import annotations

import itertools

from protocols.errors import ProtocolError


def drain(decoder, events: list) -> None:
    """Append every message and error the decoder can give now; errors as tuples."""
    errors_allowed = decoder.buffered + 1  # each error must consume at least one byte
    while True:
        try:
            message = decoder.next_message()
        except ProtocolError as exc:
            assert type(exc) is ProtocolError and isinstance(exc.offset, int) and exc.reason
            events.append(("error", exc.offset, exc.reason))
            errors_allowed -= 1
            assert errors_allowed >= 0, "decoder raised without consuming input"
            continue
        if message is None:
            return
        events.append(message)


def decode_chunks(factory, chunks) -> tuple[list, int]:
    """Feed chunks one by one to a new decoder, draining after each: (events, still buffered)."""
    decoder = factory()
    events: list = []
    for chunk in chunks:
        decoder.feed(chunk)
        drain(decoder, events)
        assert decoder.buffered <= decoder.max_message
    return events, decoder.buffered


def split(data: bytes, cuts) -> list[bytes]:
    points = sorted({0, len(data), *(c % (len(data) + 1) for c in cuts)})
    return [data[a:b] for a, b in itertools.pairwise(points)]


def comparable(events: list) -> list[str]:
    """Events where NaN equals NaN (repr) and an error is its offset and reason."""
    return [repr(e) for e in events]


def every_split_agrees(factory, wire: bytes, expected: list) -> None:
    """Whole, byte by byte, and cut at each single offset: always the same messages."""
    want = comparable(expected)
    assert comparable(decode_chunks(factory, [wire])[0]) == want
    assert (
        comparable(decode_chunks(factory, [wire[i : i + 1] for i in range(len(wire))])[0]) == want
    )
    for cut in range(1, len(wire)):
        assert comparable(decode_chunks(factory, [wire[:cut], wire[cut:]])[0]) == want
