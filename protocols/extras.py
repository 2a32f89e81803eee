"""The optional extras of the ``aibo-imrl`` distribution, and the error a missing one raises.

The core install runs the driver on every backend, perception, recording, the emulator and the
brain's experiments. Each extra (pyproject.toml) brings one feature's package: ``audio``
(sounddevice), ``gym`` (gymnasium), ``plots`` (matplotlib), ``check`` (pytest), ``cluster``
(ray: ``aibo experiment --cluster``). A module that
needs one imports it in a ``try`` and raises :class:`MissingExtra` when it is not there, so the
user reads which ``pip install`` fixes it instead of a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

from protocols.errors import PersistentError

__all__ = ["DISTRIBUTION", "MissingExtra"]

#: The name ``pip install`` knows the project by.
DISTRIBUTION = "aibo-imrl"


class MissingExtra(PersistentError, ImportError):
    """A feature's optional package is not installed; the message names the extra to install.

    ``extra`` is the extra's name (``"gym"``), ``package`` the missing import (``"gymnasium"``,
    also ``ImportError.name``) and ``feature`` what needs it (a module or a command).
    """

    def __init__(self, extra: str, package: str, feature: str) -> None:
        self.extra = extra
        self.package = package
        self.feature = feature
        super().__init__(
            f"{feature} needs {package}, which is not installed; it comes with the [{extra}] "
            f"extra: pip install '{DISTRIBUTION}[{extra}]'"
        )
        self.name = package

    def __reduce__(self):  # rebuild from the three fields when pickled (e.g. across processes)
        return (type(self), (self.extra, self.package, self.feature))
