"""The conformance suite (its tests, fixtures and fault injector) and a helper its tests share."""

from __future__ import annotations

import time
from collections.abc import Callable

__all__ = ["wait_for"]


def wait_for(predicate: Callable[[], object], timeout: float, interval: float = 0.02) -> bool:
    """Poll ``predicate`` every ``interval`` s until it is true or ``timeout`` s have passed
    (wall clock), then look once more: whether it came true. For the suite's tests and the
    project's own, which wait on a robot's link state the same way."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())
