"""The Python examples of docs/TEKKOTSU.md run as written, against the embedded emulator."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

GUIDE = Path(__file__).resolve().parents[3] / "docs" / "TEKKOTSU.md"
_BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)

pytestmark = pytest.mark.timeout(60)


def _blocks() -> list[str]:
    return _BLOCK.findall(GUIDE.read_text())


def test_the_guide_has_python_examples():
    assert len(_blocks()) >= 2


@pytest.mark.parametrize("index", range(len(_blocks())))
def test_a_guide_example_runs(index):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_blocks()[index], f"{GUIDE.name} block {index}", "exec"), {})
    assert out.getvalue().strip()  # each example prints what it shows
