"""The real ``aibo serve`` command in a subprocess, on ephemeral loopback ports, for tests."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
AIBO = "import sys; from aibo_cli import main; sys.exit(main())"


@contextmanager
def aibo_serve(robot_url: str) -> Iterator[tuple[subprocess.Popen, str]]:
    """``aibo serve ROBOT_URL --bind tcp://127.0.0.1:0``: yields the process and the Link URL it
    printed; terminates it after (unless the test already stopped it)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", AIBO, "serve", robot_url, "--bind", "tcp://127.0.0.1:0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"serving {robot_url} on link://127.0.0.1:"), (
            f"aibo serve said {line!r}")
        yield proc, line.split(" on ", 1)[1].split()[0]
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
