"""The fault suite's fixtures: ``figures``, the measured numbers a test reports for
``docs/FAULTS.md`` (written by the ``tests.chaos.record`` plugin under ``make chaos``)."""

from __future__ import annotations

import pytest

from tests.chaos.record import FIGURES


@pytest.fixture
def figures(request: pytest.FixtureRequest) -> dict:
    """A dict the test fills with what it measured, ``{"name (unit)": number or text}``; kept
    even when the test fails, so that the table shows how far it got."""
    got: dict = {}
    yield got
    request.config.stash.setdefault(FIGURES, {})[request.node.nodeid] = got
