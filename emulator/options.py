"""The emulator's options, declared once: world seed, light, clock, the kernel's job limits and
link impairments.

Each field of :class:`EmulatorOptions` carries its :class:`Option`: type, default, range and help.
``aibo emulator``'s flags (:func:`add_arguments`), the ``emulator://?...`` query the driver turns
into options, and the command line of an emulator run as a child process
(:meth:`EmulatorOptions.argv`) are all made from that table, so an option is added or changed in
one place. The flag of an option is its name with dashes (``small_write_delay`` ->
``--small-write-delay``); the URL query key is the name itself.

This module imports nothing heavy: a parent that only starts ``python -m emulator.cli`` loads it
without loading the emulator.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from protocols.errors import BadArgument, UnknownName, WrongType

__all__ = [
    "FIRMWARES",
    "JOB_STEPS",
    "MAX_DELAY",
    "MAX_JOBS",
    "MAX_JOBS_TOTAL",
    "MAX_LOSS",
    "MAX_SMALL_WRITE_DELAY",
    "OPTIONS",
    "BadOption",
    "EmulatorOptions",
    "Option",
    "add_arguments",
    "add_firmware_arguments",
]

# s; the longest small-write (Nagle-like) delay the impairments take. Here, not in impairments,
# so that reading the options table loads no asyncio.
MAX_SMALL_WRITE_DELAY = 10.0
MAX_DELAY = 10.0  # s; the longest latency and jitter of the link impairments
MAX_LOSS = 0.5  # the largest loss probability (a segment); more is no link
# The URBI kernel's fairness (emulator/URBI.md): live jobs per connection and in all, and job
# resumptions per connection per 32 ms work cycle. The driver runs about ten jobs; a client
# past these is a flood.
MAX_JOBS = 1000
MAX_JOBS_TOTAL = 10000
JOB_STEPS = 256


class BadOption(BadArgument):
    """An emulator option's value outside its type or range; :attr:`option` is its name."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(message)
        self.option = option


@dataclass(frozen=True, slots=True)
class Option:
    """One emulator option: its name, type, default, range and help.

    ``kind`` is ``int``, ``float``, ``str`` (with ``choices``) or ``bool`` (a switch, off by
    default). Numbers must be finite, at least ``low`` (above it if ``low_open``) and at most
    ``high``; ``optional`` numbers may also be None (their default). ``unless`` names a switch that
    makes this option meaningless when on (``speed`` under ``lockstep``): the command line takes
    one or the other, and a child's command line leaves this option out.
    """

    kind: type
    default: Any
    help: str
    name: str = ""  # filled in from the EmulatorOptions field
    choices: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    optional: bool = False
    unless: str | None = None
    metavar: str | None = None

    @property
    def flag(self) -> str:
        """The command-line flag: ``--`` and the name with dashes."""
        return "--" + self.name.replace("_", "-")

    @property
    def accepted(self) -> str:
        """What the option takes, in words (for error messages and ``--help``)."""
        if self.kind is bool:
            return "0 or 1"
        if self.choices:
            return " or ".join(self.choices)
        what = "an integer" if self.kind is int else "a number"
        bounds = []
        if self.low is not None:
            bounds.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            bounds.append(f"<= {self.high:g}")
        return " ".join([what, " and ".join(bounds)]).strip()

    def check(self, value: Any) -> Any:
        """``value`` if this option takes it (an int for a float option becomes a float).

        Raises :class:`BadOption` naming the option and what it takes if it does not.
        """
        if value is None and self.optional:
            return None
        if self.kind is bool:
            if not isinstance(value, bool):
                raise BadOption(self.name, f"{self.name}={value!r}: {self.name} is 0 or 1")
            return value
        if self.kind is str:
            if value not in self.choices:
                raise BadOption(self.name, f"{self.name}={value!r}; use {self.accepted}")
            return value
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if not numeric or (self.kind is int and not isinstance(value, int)):
            raise BadOption(self.name, f"{self.name}={value!r} is not {self.accepted}")
        ok = math.isfinite(value)
        if ok and self.low is not None:
            ok = value > self.low if self.low_open else value >= self.low
        if ok and self.high is not None:
            ok = value <= self.high
        if not ok:
            raise BadOption(self.name, f"{self.name} must be {self.accepted}, got {value!r}")
        return self.kind(value)

    def parse(self, text: str) -> Any:
        """The value of a number or choice option written as text (a flag's or a query's).

        Raises :class:`BadOption` if it is not one this option takes, and
        :class:`~protocols.errors.WrongType` for a switch (a switch is present or not: its text
        form belongs to whoever reads it, e.g. the URL parser's 0/1).
        """
        if self.kind is bool:
            raise WrongType(f"{self.name} is a switch; it has no text form here")
        if self.kind is str:
            return self.check(text)
        try:
            value = self.kind(text)
        except ValueError:
            raise BadOption(self.name, f"{self.name}={text!r} is not {self.accepted}") from None
        return self.check(value)

    def arg(self, value: Any) -> list[str]:
        """The command-line words that give this option ``value`` (none for the default)."""
        if value == self.default:
            return []
        if self.kind is bool:
            return [self.flag]
        return [self.flag, repr(float(value)) if self.kind is float else str(value)]


def _option(kind: type, default: Any, help: str, **spec: Any) -> Any:
    return field(default=default, metadata={"option": Option(kind, default, help, **spec)})


@dataclass(frozen=True, slots=True)
class EmulatorOptions:
    """The options of one emulator run (``Emulator(**options.kwargs())``); see :data:`OPTIONS`.

    Raises :class:`BadOption` on construction if a value is outside its option's range.
    """

    seed: int = _option(int, 0, "world seed (default 0)", low=0)
    light: str = _option(str, "bright", "room lighting (default bright)", choices=("bright", "dim"))
    speed: float = _option(
        float,
        1.0,
        "robot time per wall time (default 1.0 = real time)",
        low=0.0,
        low_open=True,
        unless="lockstep",
    )
    lockstep: bool = _option(bool, False, "robot time moves only on emulator.advance(ms)")
    bandwidth: float | None = _option(
        float,
        None,
        "radio cap in bits/s, shared by all connections (an 802.11b Aibo: about 2000000)",
        low=0.0,
        low_open=True,
        optional=True,
        metavar="BPS",
    )
    small_write_delay: float = _option(
        float,
        0.0,
        "extra delay in seconds on writes under 1024 bytes (Nagle-like, up to 0.2 on a real Aibo)",
        low=0.0,
        high=MAX_SMALL_WRITE_DELAY,
        metavar="S",
    )

    max_jobs: int = _option(
        int,
        MAX_JOBS,
        f"live URBI jobs (loop, every, at, ...) one connection may run (default {MAX_JOBS}); "
        "past it a statement that needs one is refused with an !!! line",
        low=1,
        metavar="N",
    )
    max_jobs_total: int = _option(
        int,
        MAX_JOBS_TOTAL,
        f"live URBI jobs of all connections together (default {MAX_JOBS_TOTAL})",
        low=1,
        metavar="N",
    )
    job_steps: int = _option(
        int,
        JOB_STEPS,
        f"job resumptions one connection gets per 32 ms work cycle (default {JOB_STEPS}); "
        "the rest wait their turn in the next cycle",
        low=1,
        metavar="N",
    )
    orphans: str = _option(
        str,
        "end",
        "a closed connection's jobs: end (default) or keep running, as on a kernel whose jobs "
        "outlive the socket that started them",
        choices=("end", "keep"),
    )
    latency: float = _option(
        float,
        0.0,
        "one-way link delay in seconds, each direction (a 200 ms Wi-Fi link: 0.1)",
        low=0.0,
        high=MAX_DELAY,
        metavar="S",
    )
    latency_to_client: float | None = _option(
        float,
        None,
        "one-way delay robot -> client in seconds (default: latency)",
        low=0.0,
        high=MAX_DELAY,
        optional=True,
        metavar="S",
    )
    latency_from_client: float | None = _option(
        float,
        None,
        "one-way delay client -> robot in seconds (default: latency)",
        low=0.0,
        high=MAX_DELAY,
        optional=True,
        metavar="S",
    )
    jitter: float = _option(
        float,
        0.0,
        "extra delay drawn uniformly from 0..S for each write, each direction (order kept, as "
        "TCP keeps it)",
        low=0.0,
        high=MAX_DELAY,
        metavar="S",
    )
    loss: float = _option(
        float,
        0.0,
        "probability a 1448-byte TCP segment is lost, each direction: TCP resends it, so it "
        "arrives one retransmission timeout (0.2 s + the round trip) late, and what follows "
        "waits behind it",
        low=0.0,
        high=MAX_LOSS,
        metavar="P",
    )

    def __post_init__(self) -> None:
        for opt in OPTIONS:
            object.__setattr__(self, opt.name, opt.check(getattr(self, opt.name)))

    @classmethod
    def from_text(cls, values: Mapping[str, str], **typed: Any) -> EmulatorOptions:
        """Options from ``{name: text}`` (e.g. a URL query) plus already typed ``typed`` ones.

        Raises :class:`~protocols.errors.UnknownName` for a name that is no option (naming the
        options there are) and :class:`BadOption` for a value an option does not take.
        """
        unknown = sorted(set(values) - set(_BY_NAME))
        if unknown:
            raise UnknownName(f"unknown option(s) {', '.join(unknown)}; known: {sorted(_BY_NAME)}")
        return cls(**{name: _BY_NAME[name].parse(text) for name, text in values.items()}, **typed)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> EmulatorOptions:
        """Options from arguments parsed by a parser :func:`add_arguments` configured."""
        return cls(**{opt.name: getattr(args, opt.name) for opt in OPTIONS})

    def kwargs(self) -> dict[str, Any]:
        """``{name: value}`` of every option: ``Emulator``'s keyword arguments."""
        return {opt.name: getattr(self, opt.name) for opt in OPTIONS}

    def argv(self) -> list[str]:
        """``emulator.cli`` arguments that give these options (none for the defaults)."""
        out: list[str] = []
        for opt in OPTIONS:
            if opt.unless is None or not getattr(self, opt.unless):
                out += opt.arg(getattr(self, opt.name))
        return out


#: Every option, in declaration order.
OPTIONS: tuple[Option, ...] = tuple(
    replace(f.metadata["option"], name=f.name) for f in fields(EmulatorOptions)
)
_BY_NAME = {opt.name: opt for opt in OPTIONS}


def _argparse_type(opt: Option) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return opt.parse(text)
        except BadOption as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    parse.__name__ = opt.kind.__name__
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add a flag per option to ``parser``; a bad value is argparse's usage error (exit 2)
    naming the flag and the option's range."""
    groups: dict[str, argparse._MutuallyExclusiveGroup] = {}
    for opt in OPTIONS:
        switch = opt.unless or (opt.name if any(o.unless == opt.name for o in OPTIONS) else None)
        target: Any = parser
        if switch is not None:
            if switch not in groups:
                groups[switch] = parser.add_mutually_exclusive_group()
            target = groups[switch]
        if opt.kind is bool:
            target.add_argument(opt.flag, action="store_true", help=opt.help)
            continue
        kwargs: dict[str, Any] = {"type": _argparse_type(opt), "default": opt.default}
        if opt.choices:
            kwargs["choices"] = opt.choices
        if opt.metavar:
            kwargs["metavar"] = opt.metavar
        target.add_argument(opt.flag, help=f"{opt.help}; {opt.accepted}", **kwargs)


#: What ``aibo emulator --firmware`` serves: URBI on 54000, Tekkotsu's servers, or both at once
#: (one World). These flags are the command line's only: ``EmulatorOptions`` (and so the
#: ``emulator://`` URL and its child's command line) stay URBI's.
FIRMWARES = ("urbi", "tekkotsu", "both")
#: The largest --port-offset that keeps Tekkotsu's highest port (10071) a port number.
MAX_PORT_OFFSET = 65535 - 10071


def _port_offset(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"port offset {text!r} is not an integer") from None
    if not -10010 <= value <= MAX_PORT_OFFSET:
        raise argparse.ArgumentTypeError(f"port offset must be -10010..{MAX_PORT_OFFSET}")
    return value


def add_firmware_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--firmware`` and the Tekkotsu servers' flags to ``parser``."""
    parser.add_argument(
        "--firmware",
        choices=FIRMWARES,
        default="urbi",
        help="what the robot runs: urbi (TCP 54000, the default), tekkotsu (its servers on "
        "10011-10071) or both on one World",
    )
    parser.add_argument(
        "--port-offset",
        type=_port_offset,
        default=0,
        metavar="N",
        help="shift every Tekkotsu port by N (several emulators on one machine; default 0)",
    )
    parser.add_argument(
        "--tekkotsu-layout",
        choices=("4.0", "2005"),
        default="4.0",
        help="WorldState layout on 10031: 4.0 (default) or 2005 (the one Pyro reads)",
    )
    parser.add_argument(
        "--tekkotsu-autostart",
        action="store_true",
        help="start every Tekkotsu server at boot (otherwise they wait for !select on 10020)",
    )
