"""``emulator://``: an embedded emulator on loopback, reached over URBI like a real robot.

This is the only module of the driver that starts the emulator. The Robot cannot tell the
difference: it connects to ``127.0.0.1:<ephemeral port>`` with the URBI backend. Two ways:

* in this process (the default): an :class:`emulator.Emulator` thread, reachable as
  ``robot.emulator`` so that fault tests can kill and restart it;
* in a child process (``?process=1``, implied by ``?pipeline=1``): ``python -m emulator.cli``,
  so that the emulator's cycles run on another core, outside this process's GIL. The child
  reports its port on stdout and ends when its stdin closes, which :meth:`close` does, and the
  operating system does too if this process dies.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import selectors
import subprocess
import sys
import time
from pathlib import Path

from aibo_driver.errors import BadUrl, LinkLost
from aibo_driver.urbi.backend import UrbiBackend
from aibo_driver.url import RobotUrl
from emulator.options import BadOption, EmulatorOptions
from protocols.errors import UnknownName

__all__ = ["EmulatorBackend", "EmulatorProcess", "emulator_options"]

log = logging.getLogger(__name__)
START_TIMEOUT = 60.0  # s for the child to import numpy and OpenCV and listen (a busy machine)
STOP_TIMEOUT = 5.0  # s the child may take to stop after its stdin closed, before it is killed


def emulator_options(url: RobotUrl) -> EmulatorOptions:
    """The emulator options an ``emulator://`` URL's query gives (:mod:`emulator.options`).

    Raises :class:`~aibo_driver.errors.BadUrl` naming the option and what it takes for an unknown
    option or a bad value.
    """
    try:
        return EmulatorOptions.from_text(url.emulator, lockstep=url.lockstep)
    except (UnknownName, BadOption) as err:
        raise BadUrl(url.text, str(err)) from None


class EmulatorBackend(UrbiBackend):
    """Starts an emulator with the URL's options on an ephemeral loopback port; stops it on close.

    Raises :class:`~aibo_driver.errors.BadUrl` for bad emulator options in the URL.
    """

    def __init__(self, url: RobotUrl) -> None:
        options = emulator_options(url)
        super().__init__(url)
        self.emulator = None
        self.process: EmulatorProcess | None = None
        if url.process:
            self.process = EmulatorProcess(options, url.text)
            self._port = self.process.port
        else:
            from emulator import Emulator  # only emulator:// users load the emulator

            self.emulator = Emulator(port=0, **options.kwargs())
            self.emulator.start()
        self.rate = 1.0 if url.lockstep else options.speed
        log.info(
            "%s emulator on 127.0.0.1:%d (%s)",
            "child-process" if self.process else "embedded",
            self.address[1],
            options,
        )

    @property
    def address(self) -> tuple[str, int]:
        if self.emulator is None:
            return "127.0.0.1", self._port
        return "127.0.0.1", self.emulator.port  # re-read: a restarted emulator may move

    def close(self) -> None:
        if self.emulator is not None:
            self.emulator.stop()
        if self.process is not None:
            self.process.stop()


class EmulatorProcess:
    """``python -m emulator.cli`` as a child process on a free loopback port.

    :attr:`port` is known once the constructor returns; :meth:`stop` closes the child's stdin
    (it stops by itself), then kills it if it has not ended within ``STOP_TIMEOUT`` s.

    Raises :class:`~aibo_driver.errors.LinkLost` (not reconnecting) if the emulator package is
    not installed, or the child exits or names no port within ``start_timeout`` s.
    """

    def __init__(
        self,
        options: EmulatorOptions,
        url: str = "emulator://",
        start_timeout: float = START_TIMEOUT,
    ) -> None:
        self.url = url
        spec = importlib.util.find_spec("emulator")  # locate the package without importing it
        if spec is None or spec.origin is None:
            raise LinkLost(url, "the emulator package is not installed", reconnecting=False)
        root = str(Path(spec.origin).parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        cmd = [sys.executable, "-m", "emulator.cli", "--print-port", "--exit-on-eof", "--quiet"]
        self.command = [*cmd, "--port", "0", *options.argv()]
        self.popen = subprocess.Popen(
            self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
        )
        try:
            self.port = self._read_port(start_timeout)
        except BaseException:
            self.stop()
            raise
        log.info("emulator child process %d on port %d", self.popen.pid, self.port)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read_port(self, timeout: float) -> int:
        """The ``port N`` line the child prints once it listens."""
        assert self.popen.stdout is not None
        fd = self.popen.stdout.fileno()
        deadline = time.monotonic() + timeout
        data = b""
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while b"\n" not in data:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise LinkLost(
                        self.url, f"no port from the emulator in {timeout:g} s", reconnecting=False
                    )
                if sel.select(left):
                    chunk = os.read(fd, 256)
                    if not chunk:
                        code = self.popen.wait(STOP_TIMEOUT)
                        why = f"the emulator exited ({code})"
                        raise LinkLost(self.url, why, reconnecting=False)
                    data += chunk
        line = data.split(b"\n", 1)[0].decode("ascii", "replace").split()
        if len(line) != 2 or line[0] != "port" or not line[1].isdigit():
            raise LinkLost(self.url, f"unexpected start-up line {line!r}", reconnecting=False)
        return int(line[1])

    def stop(self) -> None:
        """End the child (idempotent) and reap it."""
        popen = self.popen
        if popen.stdin is not None and not popen.stdin.closed:
            with contextlib.suppress(OSError):
                popen.stdin.close()
        try:
            popen.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            log.warning("emulator child %d did not stop; killing it", popen.pid)
            popen.kill()
            popen.wait()
        if popen.stdout is not None:
            popen.stdout.close()
