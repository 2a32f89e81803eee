"""The progress line of long commands (``aibo record``, ``aibo check``, ``aibo demo``...),
drawn by rich on stderr, and nothing at all when stderr is not a terminal (logs, CI)."""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["Progress"]


class Progress:
    """``label [bar] done/total unit  ETA  status`` on ``stream`` (default stderr), redrawn by
    rich at most 10 times a second; ``total`` None: no bar, no ETA. Silent when ``stream`` is
    not a terminal. A context manager; :meth:`close` ends the line."""

    def __init__(
        self, label: str, total: float | None, unit: str = "robot s", stream: Any = None
    ) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn
        from rich.progress import Progress as RichProgress

        self.stream = stream or sys.stderr
        self.live = bool(getattr(self.stream, "isatty", lambda: False)())
        self._rich = RichProgress(
            TextColumn(label),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn(unit),
            TimeRemainingColumn(),
            TextColumn("{task.fields[status]}"),
            console=Console(file=self.stream),
            disable=not self.live,
            refresh_per_second=10,
        )
        self._task = self._rich.add_task(label, total=total, status="")
        self._rich.start()

    def set_total(self, total: float | None) -> None:
        """The total, once known (the bar and the ETA appear)."""
        self._rich.update(self._task, total=total)

    def update(self, done: float, status: str = "") -> None:
        """``done`` of the total so far, and the status text after it."""
        self._rich.update(self._task, completed=done, status=status)

    def print(self, text: str) -> None:
        """A line above the progress line (written even off a terminal)."""
        if self.live:
            self._rich.console.print(text, markup=False, highlight=False)
        else:
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self) -> None:
        self._rich.stop()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
