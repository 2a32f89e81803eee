"""A pytest plugin (``-p tests.chaos.record --faults-json PATH``) that writes each test's outcome,
duration and measured figures to a JSON file, from which ``tests/chaos/report.py`` makes
``docs/FAULTS.md``. ``make chaos`` loads it; ``make test`` does not, and the ``figures``
fixture of ``tests/chaos/conftest.py`` then just keeps the figures in memory."""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path

import pytest

#: {node id: {figure name: value}}, filled by the ``figures`` fixture.
FIGURES = pytest.StashKey[dict]()
#: {node id: {"outcome": ..., "duration": s}}; the last report of a test wins (reruns).
OUTCOMES = pytest.StashKey[dict]()
START = pytest.StashKey[float]()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--faults-json", default=None, help="write the fault suite's figures here")


_config: pytest.Config | None = None


def pytest_configure(config: pytest.Config) -> None:
    global _config
    _config = config
    config.stash[OUTCOMES] = {}
    config.stash.setdefault(FIGURES, {})
    config.stash[START] = time.time()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    outcomes = _config.stash[OUTCOMES] if _config is not None else {}
    if report.when == "setup":  # a rerun starts afresh, counting the tries before it
        before = outcomes.get(report.nodeid, {})
        reruns = before.get("reruns", 0) + (before.get("outcome") == "rerun")
        outcomes[report.nodeid] = {"outcome": "passed", "duration": 0.0, "reruns": reruns}
    entry = outcomes.setdefault(report.nodeid, {"outcome": "passed", "duration": 0.0})
    entry["duration"] += report.duration
    if report.outcome != "passed" and entry["outcome"] == "passed":
        entry["outcome"] = report.outcome  # failed, skipped, or rerun (a try that failed)
        if report.failed or report.outcome == "rerun":
            lines = str(report.longrepr).strip().splitlines()
            said = [line[1:].strip() for line in lines if line.startswith("E ")]
            entry["error"] = (said or lines[-1:] or ["?"])[0][:200]


def pytest_sessionfinish(session: pytest.Session) -> None:
    path = session.config.getoption("--faults-json")
    if not path:
        return
    config = session.config
    figures = config.stash[FIGURES]
    tests = {
        nodeid: {**entry, "figures": figures.get(nodeid, {})}
        for nodeid, entry in config.stash[OUTCOMES].items()
    }
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(
        json.dumps(
            {
                "started": config.stash[START],
                "finished": time.time(),
                "python": platform.python_version(),
                "machine": f"{platform.system()} {platform.machine()}",
                "tests": tests,
            },
            indent=1,
        )
    )
