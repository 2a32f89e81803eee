"""Options shared by the whole test tree (registered here so `pytest tests --robot URL` works)."""

import pytest


def pytest_addoption(parser):
    parser.addoption(
        "--robot",
        default="emulator://",
        help="robot URL for tests/conformance: urbi://HOST[:PORT] for a real ERS-7, "
        "emulator://[?...] for an embedded emulator (default), or link://HOST:PORT for a "
        "robot shared by `aibo serve`",
    )


def pytest_collection_modifyitems(config, items):
    # A test that asserts wall-clock rates (frames per second, expiry within a margin) against a
    # real-time server measures the machine as much as the code when other work shares the two
    # cores; it gets two more tries, its assertions unchanged.
    for item in items:
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
