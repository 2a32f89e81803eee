"""Settings shared by the whole test tree (the conformance suite's --robot lives with the suite)."""

import pytest


def pytest_collection_modifyitems(config, items):
    # A test that asserts wall-clock rates (frames per second, expiry within a margin) against a
    # real-time server measures the machine as much as the code when other work shares the two
    # cores; it gets two more tries, its assertions unchanged.
    for item in items:
        if item.get_closest_marker("realtime"):
            item.add_marker(pytest.mark.flaky(reruns=2, reruns_delay=1))
