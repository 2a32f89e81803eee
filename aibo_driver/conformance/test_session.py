"""The URBI session as the memory stick's kernel runs it: banner, ident, tags, replies."""

import re
import socket
import time

import pytest

from protocols.urbi import ErrorMessage, NumberMessage, SystemMessage, UrbiDecoder, parse_pong


def collect(sock, until, timeout=3.0):
    """Messages from ``sock`` until ``until(messages)`` is true (or the timeout)."""
    decoder, messages = UrbiDecoder(), []
    sock.settimeout(0.2)
    end = time.monotonic() + timeout
    while time.monotonic() < end and not until(messages):
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        if not data:
            break
        decoder.feed(data)
        messages.extend(decoder.messages())
    return messages


@pytest.mark.urbi_only
def test_banner_lines_are_tagged_start_then_an_ident_line(address):
    with socket.create_connection(address, timeout=3.0) as sock:
        messages = collect(sock, lambda ms: any(m.tag == "ident" for m in ms))
    tags = [m.tag for m in messages]
    assert "ident" in tags, f"no ident line in {messages!r}"
    banner = messages[: tags.index("ident") + 1]
    assert all(m.tag == "start" for m in banner[:-1]) and len(banner) >= 2
    assert all(isinstance(m, SystemMessage) for m in banner)
    assert any(re.search(r"URBI Kernel version 1\.\d", m.text) for m in banner)
    assert re.fullmatch(r"ID: U\d+", banner[-1].text), banner[-1]


@pytest.mark.urbi_only
def test_replies_carry_the_request_tag_and_a_millisecond_clock(address):
    with socket.create_connection(address, timeout=3.0) as sock:
        collect(sock, lambda ms: any(m.tag == "ident" for m in ms))
        sock.sendall(b"confA: headPan.val;\nconfB: ping;\nconfC: noSuchDevice.val;\n")
        wanted = {"confA", "confB", "confC"}
        messages = collect(sock, lambda ms: wanted <= {m.tag for m in ms})
    by_tag = {m.tag: m for m in messages if m.tag in wanted}
    assert set(by_tag) == wanted, messages
    assert isinstance(by_tag["confA"], NumberMessage)
    assert parse_pong(by_tag["confB"]) is not None
    assert isinstance(by_tag["confC"], ErrorMessage)
    times = [m.time_ms for m in messages]
    assert times == sorted(times)


def test_the_driver_keeps_the_kernel_id(robot):
    assert re.fullmatch(r"U\d+|Tekkotsu", robot.stats.kernel_id)  # URBI's id, or Tekkotsu
    assert robot.stats.connected
