"""The project's one error hierarchy, at its root: every package's errors derive from these.

Every error the project raises on purpose is an :class:`AiboError`. The two branches tell a
caller what to do:

* :class:`RetryableError`: the same call may succeed later without changing anything (the link
  dropped and is being restored, a reply timed out, the command stream is over its rate limit).
* :class:`PersistentError`: retrying will not help until someone changes something (a bad URL or
  argument, a feature the robot does not have, a latched e-stop, bytes that break the protocol).

The argument errors below also derive from the built-in exception they refine (``ValueError``,
``KeyError``, ``TypeError``, ``RuntimeError``), so code written against the built-ins still
catches them. Each message says what to check, because "invalid value" alone sends users hunting.
The hierarchy lives here, in the lowest layer, so that ``protocols``, ``emulator``, ``aibo_driver``
and ``brain`` share it without importing each other.
"""

from __future__ import annotations

__all__ = [
    "AiboError",
    "BadArgument",
    "PersistentError",
    "ProtocolError",
    "RetryableError",
    "UnknownName",
    "WrongState",
    "WrongType",
]


class AiboError(Exception):
    """Base of every error the project raises on purpose."""


class RetryableError(AiboError):
    """A transient failure: retrying the same call later may succeed."""


class PersistentError(AiboError):
    """A failure that retrying will not fix until the cause is changed."""


class BadArgument(PersistentError, ValueError):
    """A value a public function does not take (out of range, malformed); the message names the
    argument and what it accepts."""


class UnknownName(PersistentError, KeyError):
    """A name that is not in its table (a joint, LED, device, event, option, setting); the
    message names the table or the names there are."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class WrongType(PersistentError, TypeError):
    """An argument of a type the function does not take."""


class WrongState(PersistentError, RuntimeError):
    """A call its object cannot serve in its present state (closed, not started, already done);
    the message says which call would fix it."""


class ProtocolError(PersistentError):
    """Bytes on the wire that do not follow the protocol.

    `offset` is the absolute byte offset in the stream (counted from the first byte ever fed
    to the decoder) where the problem starts, or None when it is not tied to a position.
    `reason` says what was wrong, without the position.
    """

    def __init__(self, reason: str, offset: int | None = None) -> None:
        self.reason = reason
        self.offset = offset
        where = f" at byte {offset}" if offset is not None else ""
        super().__init__(f"{reason}{where}")

    def __reduce__(self):  # keep both attributes when pickled (e.g. across processes)
        return (type(self), (self.reason, self.offset))
