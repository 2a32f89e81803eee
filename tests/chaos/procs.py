"""Processes the fault suite freezes and kills: an emulator child (``emulator.cli``, as
``emulator://?process=1`` starts it) that can come back on the same port, and a brain in a
process of its own (``tests/chaos/walker.py``). Each is the test's own child; the context
managers kill and reap it whatever happens, continuing it first if it was stopped."""

from __future__ import annotations

import contextlib
import os
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from aibo_driver.urbi.embedded import EmulatorProcess
from emulator.options import EmulatorOptions

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT = 60.0  # s: a child imports numpy and OpenCV on a busy machine


class _OnPort:
    """Options whose argv ends with ``--port PORT``: after EmulatorProcess's own ``--port 0``,
    the last one wins, so a restarted emulator comes back where the robot was."""

    def __init__(self, options: EmulatorOptions, port: int) -> None:
        self.options, self.port = options, port

    def argv(self) -> list[str]:
        return [*self.options.argv(), "--port", str(self.port)]

    def __str__(self) -> str:
        return f"{self.options} on port {self.port}"


def emulator_child(options: EmulatorOptions, port: int = 0) -> EmulatorProcess:
    """A real-time emulator in a child process on ``port`` (0: a free one); ``.stop()`` it.
    Raises :class:`~aibo_driver.errors.LinkLost` as :class:`EmulatorProcess` does."""
    return EmulatorProcess(_OnPort(options, port) if port else options)  # type: ignore[arg-type]


def kill(popen: subprocess.Popen) -> None:
    """SIGKILL a child of ours (stopped or not) and reap it."""
    if popen.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(popen.pid, signal.SIGKILL)
        popen.wait(timeout=10)


@contextlib.contextmanager
def walker(url: str, *args: str) -> Iterator[subprocess.Popen]:
    """``python -m tests.chaos.walker URL ARGS``: yields the process once it has sent its first
    walk; kills it after. Raises AssertionError if it exits or says nothing in time."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.chaos.walker", url, *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        line = _read_line(proc, START_TIMEOUT)
        assert line == "walking", f"the walker said {line!r}: {_stderr(proc)}"
        yield proc
    finally:
        kill(proc)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _read_line(proc: subprocess.Popen, timeout: float) -> str:
    assert proc.stdout is not None
    fd = proc.stdout.fileno()
    data = b""
    deadline = time.monotonic() + timeout
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while b"\n" not in data and time.monotonic() < deadline:
            if sel.select(max(0.0, deadline - time.monotonic())):
                chunk = os.read(fd, 256)
                if not chunk:
                    break
                data += chunk
    return data.split(b"\n", 1)[0].decode("ascii", "replace").strip()


def _stderr(proc: subprocess.Popen) -> str:
    kill(proc)
    assert proc.stderr is not None
    return proc.stderr.read().decode("utf-8", "replace")[-2000:]
