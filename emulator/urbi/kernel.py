"""The URBI 1.0 interpreter of the emulator, sans-I/O: what URBI for Aibo 1.0 rev 153 does with a
connection's bytes, over one World shared by all connections.

Statements run as soon as they arrive, at the current robot time; statements that take time
(``time:`` moves, ``wait``, ``loop``, ``every``, ``robot.walk``) run as *jobs*, generators resumed
by the 32 ms work cycle (:meth:`Kernel.cycle`). A ``;`` statement holds back the connection's next
statement until it is done, a ``,`` statement does not, as on the robot.

The kernel owns no sockets, event loop or threads: bytes come in through :meth:`Kernel.receive`, go
out through each session's :class:`Outbox`, and whoever runs the kernel (``emulator.urbi.server``)
calls :meth:`Kernel.cycle` and serves :attr:`Kernel.advances`. Every byte sent is written by
``protocols.urbi.encode``. What it does not implement is listed in ``emulator/ERRORS.md`` with the
``!!!`` line it answers. Expressions are evaluated by :mod:`emulator.urbi.evaluator`; the session
and job records are :mod:`emulator.urbi.jobs`' (:class:`Session` and :class:`Outbox` are
importable from here too).
"""

from __future__ import annotations

import logging
import math
import random
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from emulator.clock import CYCLE_MS, valid_advance
from emulator.options import JOB_STEPS, MAX_JOBS, MAX_JOBS_TOTAL
from emulator.urbi.devices import CallResult, DeviceError, Devices, Value
from emulator.urbi.evaluator import Evaluator, format_value, number, truthy
from emulator.urbi.jobs import NEXT_CYCLE, AdvanceWait, Barrier, Job, JobGen, Outbox, Session
from emulator.urbi.repeats import Repeats
from protocols.urbi import (
    EncodeError,
    ErrorMessage,
    ImageMessage,
    ListMessage,
    Message,
    NumberMessage,
    SoundMessage,
    StringMessage,
    SystemMessage,
    encode,
)
from protocols.urbi.script import ScriptError
from protocols.urbi.syntax import (
    Assign,
    At,
    Binary,
    Block,
    Call,
    DeviceSwitch,
    Echo,
    Every,
    ExprStatement,
    For,
    Foreach,
    If,
    Keyword,
    Loop,
    LoopN,
    Node,
    Parallel,
    Stop,
    Strict,
    Tagged,
    Timeout,
    Unsupported,
    Whenever,
    While,
)

__all__ = ["Kernel", "Outbox", "Session", "valid_advance"]

log = logging.getLogger(__name__)

NOTAG = "notag"
# A statement that does not parse has no tag; kernel 1.0 answers under this one (emulator/URBI.md)
PARSE_ERROR_TAG = "error"
# URBI.BIN rev 153 strings (reference §1.1); a rule of stars opens and closes the banner.
BANNER = (
    "*" * 59,
    "URBI Language specif 1.0 - Copyright (C) 2006  Gostai SAS",
    "URBI Kernel version 1.0 rev. 153 ",
    "  URBI Engine 1.0 for Aibo ERS2xx/ERS7 Robots",
    "  (C) 2004-2006 Gostai SAS",
    "*" * 59,
)
# The device calls that run a job (emulator.urbi.devices: CallResult.wait_ms > 0).
_BLOCKING_CALLS = frozenset({"robot.walk", "robot.turn", "robot.sit", "robot.stand"})
MOTORON_TEXT = 'This command is no longer valid. Please use "motor {}" instead'


class Kernel(Repeats):
    """The URBI interpreter and work cycle over one World, shared by all connections (the
    generators of the statements that repeat are :class:`~emulator.urbi.repeats.Repeats`')."""

    def __init__(
        self,
        world: Any,
        *,
        seed: int = 0,
        lockstep: bool = False,
        battery_monitor: bool = True,
        max_jobs: int = MAX_JOBS,
        max_jobs_total: int = MAX_JOBS_TOTAL,
        job_steps: int = JOB_STEPS,
        keep_orphans: bool = False,
    ) -> None:
        self.world = world
        self.devices = Devices(world)
        self.lockstep = lockstep
        self.battery_monitor = battery_monitor
        # Fairness (emulator/URBI.md): live jobs per connection and in all, and the job steps
        # one connection may take per work cycle; ``keep_orphans``: a closed connection's jobs
        # run on (only its output is gone), as on a kernel whose jobs outlive their socket.
        self.max_jobs, self.max_jobs_total, self.job_steps = max_jobs, max_jobs_total, job_steps
        self.keep_orphans = keep_orphans
        self.live_jobs = 0
        self._serial = 0
        self.cycle_no = 0
        self.sessions: list[Session] = []
        self.advances: deque[tuple[float, Callable[[], None]]] = deque()
        self.on_advance: Callable[[], None] | None = None  # the server's "requests waiting" hook
        self._jobs: list[Job] = []
        self._ids = random.Random(f"urbi-ident-{seed}")
        self._eval = Evaluator(self.devices).eval
        self._numbers = 0

    @property
    def time_ms(self) -> int:
        return int(self.world.time_ms)

    # -- connections ------------------------------------------------------------------

    def connect(self, link: Outbox) -> Session:
        """A new client: banner (tag ``start``), ID (tag ``ident``), then CLIENT.INI's effects."""
        self._numbers += 1
        session = Session(self._numbers, f"U{self._ids.randrange(10**8, 10**9)}", link)
        self.sessions.append(session)
        for line in BANNER:
            self.send(session, SystemMessage(self.time_ms, "start", line))
        self.send(session, SystemMessage(self.time_ms, "ident", f"ID: {session.ident}"))
        if self.battery_monitor:
            self.world.set_led("modeB", 1.0)  # CLIENT.INI: modeB.val = 1
            self._check_battery(session)
        return session

    def disconnect(self, session: Session) -> None:
        session.closed = True
        session.pending.clear()
        session.link.close()
        if session in self.sessions:
            self.sessions.remove(session)
        if not self.keep_orphans:
            self._kill([j for j in self._jobs if j.session is session and not j.done])

    def receive(self, session: Session, data: bytes) -> None:
        """Bytes from the client: parse them and run whatever can run now."""
        session.parser.feed(data)
        while not session.closed:
            try:
                stmt = session.parser.next_statement()
            except ScriptError as err:
                session.pending.append(err)  # reported in stream order
                continue
            if stmt is None:
                break
            advance = _top_level_advance(stmt.body) if self.lockstep else None
            if advance is None:
                session.pending.append(stmt)
            else:
                self._advance_out_of_band(session, *advance)
        self._pump(session)

    def _advance_out_of_band(self, session: Session, tags: tuple[str, ...], arg: Any) -> None:
        """A top-level ``emulator.advance(ms);`` starts at once, even behind a blocked statement
        (``headPan.val = 0 time:500; emulator.advance(1000);`` must not wait for itself). The
        statements after it wait until its cycles have run; its reply follows their output."""
        marker = Barrier()
        session.pending.append(marker)
        try:
            ms = number(self._eval(arg))
        except DeviceError as err:
            ms = math.nan
            reason = str(err)
        else:
            reason = "emulator.advance needs a number of ms >= 0"
        if not valid_advance(ms):
            marker.done = True
            marker.error = ErrorMessage(self.time_ms, self._tag(tags), reason)
            return

        def done() -> None:
            marker.done = True
            self._send_advanced(session, tags)
            self._pump(session)

        self.request_advance(ms, done)

    def _pump(self, session: Session) -> None:
        """Start queued statements until one of them blocks (a ``;`` statement that waits)."""
        pending = session.pending
        while session.foreground is None and pending and not session.closed:
            item = pending[0]
            if type(item) is Barrier:
                if not item.done:
                    return
                pending.popleft()
                if item.error is not None:
                    self.send(session, item.error)
                continue
            pending.popleft()
            if isinstance(item, ScriptError):
                error = ErrorMessage(self.time_ms, PARSE_ERROR_TAG, f"Parse error: {item}")
                self.send(session, error)
                continue
            refusal = self._job_limit(session)
            if refusal is not None and _may_start_jobs(item.body):
                # Refused whole, before anything of it runs: nothing else changes.
                self._error(session, _statement_tags(item.body), refusal)
                continue
            gen = self._guarded_start(item.body, session, ())
            if gen is None:
                continue
            job = self._spawn(gen, session, (), admitted=True)  # checked above
            if item.terminator == ";" and not job.done:
                session.foreground = job
                job.on_done.append(lambda _job, s=session: self._foreground_done(s))

    def _foreground_done(self, session: Session) -> None:
        session.foreground = None
        self._pump(session)

    # -- output -----------------------------------------------------------------------

    def send(self, session: Session, message: Message) -> None:
        if session.closed:
            return
        try:
            data = encode(message)
        except EncodeError as exc:  # e.g. an echo of a string holding a newline
            data = encode(ErrorMessage(message.time_ms, message.tag, f"cannot send reply: {exc}"))
        session.link.send(data)

    def _tag(self, tags: tuple[str, ...]) -> str:
        return tags[-1] if tags else NOTAG

    def _error(self, session: Session, tags: tuple[str, ...], text: str) -> None:
        self.send(session, ErrorMessage(self.time_ms, self._tag(tags), text))

    def _info(self, session: Session, tags: tuple[str, ...], text: str) -> None:
        """A ``***`` line under the statement's tag."""
        self.send(session, SystemMessage(self.time_ms, self._tag(tags), text))

    def _send_advanced(self, session: Session, tags: tuple[str, ...]) -> None:
        """The reply to ``emulator.advance``, sent after all the output of its cycles."""
        self.devices.keep_frame()  # a pipelined driver fetches it behind the next advance
        self._info(session, tags, f"advanced {self.time_ms}")

    def _send_value(self, session: Session, tags: tuple[str, ...], value: Value | tuple) -> None:
        t, tag = self.time_ms, self._tag(tags)
        if isinstance(value, float):
            msg: Message = NumberMessage(t, tag, value)
        elif isinstance(value, str):
            msg = StringMessage(t, tag, value)
        elif isinstance(value, ImageMessage):  # re-stamped (a constructor costs less than replace)
            msg = ImageMessage(t, tag, value.format, value.width, value.height, value.data)
        elif isinstance(value, SoundMessage):
            msg = SoundMessage(
                t, tag, value.format, value.channels, value.rate, value.bits,
                value.sample_format, value.data,
            )
        else:
            msg = ListMessage(t, tag, value)
        self.send(session, msg)

    # -- the work cycle ---------------------------------------------------------------

    def cycle(self) -> None:
        """One 32 ms work cycle: the world moves 4 OPEN-R frames, then due jobs run.

        Due jobs run in the order they were started, each connection's up to ``job_steps``
        resumptions a cycle: the rest stay due, and the next cycle starts that connection at
        the first one held back (its earlier ones after), so its jobs take turns and one
        connection's flood cannot take the cycle from the others' streams. A cycle in which no
        connection reaches its budget runs exactly as without one.
        """
        self.world.step(CYCLE_MS)  # in 8 ms frames
        self.cycle_no += 1
        cycle_no = self.cycle_no
        now = self.world.time_ms
        if self.battery_monitor:
            for session in self.sessions:
                self._check_battery(session)
        budget = self.job_steps
        touched: list[Session] = []
        wrapped: list[Job] = []  # held-back turns: jobs before their connection's cursor
        for job in list(self._jobs):
            if job.done or job.running or job.joining:
                continue
            if (job.wake_cycle is not None and cycle_no >= job.wake_cycle) or (
                job.wake_time is not None and now >= job.wake_time
            ):
                session = job.session
                if session.step_cycle != cycle_no:
                    session.step_cycle, session.steps, session.held = cycle_no, 0, None
                    touched.append(session)
                if session.cursor is not None and job.serial < session.cursor:
                    wrapped.append(job)
                else:
                    self._take_turn(job, budget)
        for job in wrapped:
            if not (job.done or job.running or job.joining):
                self._take_turn(job, budget)
        for session in touched:
            session.cursor = session.held
        self._jobs = [j for j in self._jobs if not j.done]

    def _take_turn(self, job: Job, budget: int) -> None:
        """Run a due job if its connection has steps left this cycle; else hold it back (the
        first held back is where the connection starts next cycle)."""
        session = job.session
        if session.steps < budget:
            session.steps += 1
            self._run(job)
        elif session.held is None:
            session.held = job.serial

    def _check_battery(self, session: Session) -> None:
        """CLIENT.INI: ``power:at (current_power - power() >= 0.01) power:echo ...``."""
        power = float(self.world.battery)
        if session.current_power - power >= 0.01:
            session.current_power = power
            text = "Battery at %f %%" % (power * 100)
            self.send(session, SystemMessage(self.time_ms, "power", text))

    def request_advance(self, ms: float, done: Callable[[], None]) -> None:
        """Queue an advance of robot time (lockstep); ``done`` runs after its cycles."""
        self.advances.append((ms, done))
        if self.on_advance is not None:
            self.on_advance()

    # -- jobs -------------------------------------------------------------------------

    def _spawn(
        self,
        gen: JobGen,
        session: Session,
        tags: tuple[str, ...],
        on_stop: Callable[[], None] | None = None,
        admitted: bool = False,
    ) -> Job:
        """Start ``gen`` as a job and run it until it waits; past the job limit (unless the
        statement was ``admitted`` as a whole), the ``!!!`` line under ``tags`` instead,
        ``on_stop`` (undoing what started it), and a job that is already done (serial 0)."""
        job = Job(gen, session, tags, on_stop)
        refusal = None if admitted else self._job_limit(session)
        if refusal is not None:
            job.done = True
            gen.close()
            if on_stop is not None:
                on_stop()
            self._error(session, tags, refusal)
            return job
        self._serial += 1
        job.serial = self._serial
        session.jobs += 1
        self.live_jobs += 1
        self._jobs.append(job)
        self._run(job)
        return job

    def _job_limit(self, session: Session) -> str | None:
        """Why ``session`` may not start another job now (None: it may)."""
        if session.jobs >= self.max_jobs:
            return f"job limit: this connection runs {session.jobs} jobs (max_jobs {self.max_jobs})"
        if self.live_jobs >= self.max_jobs_total:
            total = self.max_jobs_total
            return f"job limit: {self.live_jobs} jobs run in all (max_jobs_total {total})"
        return None

    def _run(self, job: Job) -> None:
        """Resume ``job`` until it waits or ends."""
        job.wake_cycle = job.wake_time = None
        while True:
            job.running = True
            try:
                cond = job.gen.send(None)
            except StopIteration:
                job.running = False
                self._finish(job)
                return
            except DeviceError as err:  # e.g. `loopn ("x") ...` met inside a loop
                job.running = False
                self._error(job.session, job.tags, str(err))
                self._finish(job)
                return
            except Exception as exc:  # a bug must cost one statement, not the server
                job.running = False
                log.exception("job failed")
                self._error(job.session, job.tags, f"internal error: {exc}")
                self._finish(job)
                return
            job.running = False
            if job.killed:
                self._finish(job)
                return
            if cond is NEXT_CYCLE:
                job.wake_cycle = self.cycle_no + 1
                return
            if isinstance(cond, float):
                if cond <= self.world.time_ms:
                    continue
                job.wake_time = cond
                return
            if isinstance(cond, AdvanceWait):
                job.joining = {job}  # parked (the cycle skips joining jobs) until the advance ends
                self.request_advance(cond.ms, lambda j=job: self._wake(j))
                return
            pending = {c for c in cond if not c.done}
            if not pending:
                continue
            job.joining = pending
            for child in pending:
                child.waiters.append(job)
            return

    def _wake(self, job: Job) -> None:
        job.joining = None
        if not job.done:
            self._run(job)

    def _finish(self, job: Job) -> None:
        if job.done:
            return
        job.done = True
        job.session.jobs -= 1
        self.live_jobs -= 1
        job.gen.close()
        if job.killed and job.on_stop is not None:
            job.on_stop()
        for callback in job.on_done:
            callback(job)
        for waiter in job.waiters:
            if waiter.joining and job in waiter.joining:
                waiter.joining.discard(job)
                if not waiter.joining and not waiter.done and not waiter.killed:
                    waiter.joining = None
                    self._run(waiter)

    def _kill(self, jobs: list[Job]) -> None:
        for job in jobs:  # mark first, so that no victim is resumed by another victim's end
            job.killed = True
        for job in jobs:
            if not job.running:
                self._finish(job)

    def stop_tag(self, tag: str) -> None:
        """``stop tag``: end every job carrying the tag, on every connection (tags are global)."""
        self._kill([j for j in self._jobs if not j.done and tag in j.tags])

    # -- statements ---------------------------------------------------------------------

    def _guarded_start(self, node: Node, session: Session, tags: tuple[str, ...]) -> JobGen | None:
        try:
            return self._start(node, session, tags)
        except DeviceError as err:
            self._error(session, tags, str(err))
            return None
        except Exception as exc:
            log.exception("statement failed")
            self._error(session, tags, f"internal error: {exc}")
            return None

    def _start(self, node: Node, session: Session, tags: tuple[str, ...]) -> JobGen | None:
        """Run ``node`` now; returns a generator for the part that has to wait, or None."""
        kind = type(node)
        if kind is ExprStatement:
            return self._expr_statement(node.expr, session, tags)
        if kind is Tagged:
            inner = (*tags, node.tag)
            gen = self._guarded_start(node.body, session, inner)  # errors carry the inner tag
            return None if gen is None else self._join([self._spawn(gen, session, inner)])
        if kind is Keyword:  # early: every driver loop's body ends in a noop
            return self._keyword(node.word, session, tags)
        if kind is Assign:
            return self._assign(node, session, tags)
        if kind is Block:
            return self._block(node.items, session, tags)
        if kind is Strict:
            return self._block([(item, ";") for item in node.items], session, tags)
        if kind is Parallel:
            children = []
            for item in node.items:
                gen = self._start(item, session, tags)
                if gen is not None:
                    children.append(self._spawn(gen, session, tags))
            return self._join(children) if children else None
        if kind is Loop:
            return self._loop(node.body, session, tags, None)
        if kind is LoopN or kind is While:
            head = self._eval_or_report(node.count if kind is LoopN else node.cond, session, tags)
            if head is None:
                return None
            if kind is LoopN:
                count = number(head)
                if not math.isfinite(count):
                    raise DeviceError("loopn needs a finite count")
                return self._loop(node.body, session, tags, int(count))
            return self._while(node, session, tags)
        if kind is For:
            return self._for(node, session, tags)
        if kind is Foreach:
            items = self._eval_or_report(node.items, session, tags)
            if items is None:
                return None
            if not isinstance(items, tuple):
                raise DeviceError("foreach needs a list")
            return self._foreach(node, items, session, tags)
        if kind is At or kind is Whenever:
            hold = 0.0 if node.hold is None else self._eval_or_report(node.hold, session, tags)
            if hold is None:
                return None
            # Installed in the background: the statement itself ends at once (CLIENT.INI's
            # ``power:at (...) ...;`` does not hold the connection).
            self._spawn(self._monitor(node, number(hold), session, tags), session, tags)
            return None
        if kind is Every:
            period = self._eval_or_report(node.period, session, tags)
            if period is None:
                return None
            if not number(period) > 0:
                self._error(session, tags, "every needs a period > 0 ms")
                return None
            return self._every(number(period), node.body, session, tags)
        if kind is Timeout:
            duration = self._eval_or_report(node.duration, session, tags)
            if duration is None:
                return None
            gen = self._start(node.body, session, tags)
            if gen is None:
                return None
            return self._timeout(self._spawn(gen, session, tags), number(duration))
        if kind is If:
            cond = self._eval_or_report(node.cond, session, tags)
            if cond is None:
                return None
            branch = node.then if truthy(cond) else node.orelse
            return None if branch is None else self._start(branch, session, tags)
        if kind is Stop:
            self.stop_tag(node.tag)
            return None
        if kind is DeviceSwitch:
            try:
                self.devices.switch(node.target, node.action)
            except DeviceError as err:
                self._error(session, tags, str(err))
            return None
        if kind is Echo:
            value = self._eval_or_report(node.expr, session, tags)
            if value is not None:
                self._info(session, tags, format_value(value))
            return None
        if kind is Unsupported:
            self._error(session, tags, f"{node.word} is not supported by the emulator")
            return None
        raise TypeError(f"unknown statement node {node!r}")

    def _keyword(self, word: str, session: Session, tags: tuple[str, ...]) -> None:
        if word == "noop":
            return
        if word == "ping":
            self._info(session, tags, f"pong time={float(self.world.time_ms):f}")
        elif word in ("motoron", "motoroff"):
            self._error(session, tags, MOTORON_TEXT.format(word[5:]))
        elif word == "devices":
            self._info(session, tags, "devices is deprecated. Use 'group objects' instead.")
        elif word == "stopall":
            self._kill([j for j in self._jobs if not j.done and not j.running])
        else:
            self._error(session, tags, f"{word} is not supported by the emulator")

    def _expr_statement(self, expr: Any, session: Session, tags: tuple[str, ...]) -> JobGen | None:
        if type(expr) is Call:
            return self._call_statement(expr, session, tags)
        value = self._eval_or_report(expr, session, tags)
        if value is not None:
            self._send_value(session, tags, value)
        return None

    def _call_statement(self, call: Call, session: Session, tags: tuple) -> JobGen | None:
        """A function call used as a statement: the ones that take time block here."""
        name = ".".join(call.path)
        if name == "waituntil" and len(call.args) == 1:
            return self._waituntil(call.args[0], session, tags)
        args = []
        for arg in call.args:
            value = self._eval_or_report(arg, session, tags)
            if value is None:
                return None
            args.append(value)
        if name == "wait" and len(args) == 1:
            return self._sleep(number(args[0]))
        if name == "emulator.advance" and len(args) == 1:
            if not self.lockstep:
                self._error(session, tags, "Unknown identifier: emulator.advance (not in lockstep)")
                return None
            ms = number(args[0])
            if not valid_advance(ms):
                self._error(session, tags, "emulator.advance needs a number of ms >= 0")
                return None
            return self._advance(ms, session, tags)
        if name in ("robot.stopwalk", "robot.stopturn") and not args:
            walk = name == "robot.stopwalk"
            self.stop_tag("walk" if walk else "turn")  # motion.u: stop walk / stop turn
            (self.world.stop_walk if walk else self.world.stop_turn)()
            return None
        if name in _BLOCKING_CALLS:
            refusal = self._job_limit(session)
            if refusal is not None:  # before the world moves
                self._error(session, tags, refusal)
                return None
        try:
            result = self.devices.call(call.path, args)
        except DeviceError as err:
            self._error(session, tags, str(err))
            return None
        if result.value is not None:
            self._send_value(session, tags, result.value)
        return self._blocking_call(result, session, tags)

    def _blocking_call(self, result: CallResult, session: Session, tags: tuple) -> JobGen | None:
        if result.wait_ms <= 0:
            return None
        if result.tag is None:
            return self._sleep(result.wait_ms)
        inner = (*tags, result.tag)
        child = self._spawn(self._sleep(result.wait_ms), session, inner, on_stop=result.on_stop)
        return None if child.serial == 0 else self._join([child])  # 0: refused (and undone)

    def _assign(self, node: Assign, session: Session, tags: tuple[str, ...]) -> JobGen | None:
        try:
            if type(node.value) is Binary:
                value: Any = node.value  # the payload goes to the device as it is
            else:
                value = self._eval(node.value)
                if isinstance(value, float) and not math.isfinite(value):
                    raise DeviceError("cannot assign an infinite or undefined number")
            mods = {name: number(self._eval(expr)) for name, expr in node.modifiers}
            wait_ms = self.devices.assign(node.target, value, mods)
        except DeviceError as err:
            self._error(session, tags, str(err))
            return None
        return self._sleep(wait_ms) if wait_ms > 0 else None

    # -- generators for statements that take time ------------------------------------------

    def _sleep(self, ms: float) -> JobGen:
        if math.isnan(ms):
            raise DeviceError("wait needs a number of ms")
        yield float(self.world.time_ms + ms)

    def _join(self, children: list[Job]) -> JobGen:
        yield children

    def _block(self, items: Sequence, session: Session, tags: tuple[str, ...]) -> JobGen | None:
        for i, (node, sep) in enumerate(items):
            gen = self._start(node, session, tags)
            if gen is None:
                continue
            if sep == ",":
                self._spawn(gen, session, tags)
                continue
            return self._block_rest(gen, items[i + 1 :], session, tags)
        return None

    def _block_rest(self, first: JobGen, rest: Sequence, session: Session, tags: tuple) -> JobGen:
        yield from first
        gen = self._block(rest, session, tags)
        if gen is not None:
            yield from gen

    def _advance(self, ms: float, session: Session, tags: tuple) -> JobGen:
        yield AdvanceWait(ms)
        # Sent after everything the cycles produced, so the client has all data up to now.
        self._send_advanced(session, tags)

    # -- expressions ----------------------------------------------------------------------

    def _eval_or_report(self, expr: Any, session: Session, tags: tuple) -> Value | tuple | None:
        """The value of ``expr``, or None after sending the ``!!!`` line that explains why not."""
        try:
            return self._eval(expr)
        except DeviceError as err:
            self._error(session, tags, str(err))
        except Exception as exc:  # a fault in the world costs this value, not the whole loop
            log.exception("evaluating %r failed", expr)
            self._error(session, tags, f"internal error: {exc}")
        return None


_INSTANT = (Keyword, Stop, Echo, DeviceSwitch, Unsupported)
# The calls that take time (a job): the kernel's own, then the devices'.
_JOB_CALLS = frozenset({"wait", "waituntil", "emulator.advance"}) | _BLOCKING_CALLS


def _may_start_jobs(node: Node) -> bool:
    """Whether a statement may need a job: at the job limit it is refused before it starts.
    (Reads, plain assignments, ``stop``, ``ping`` and the like still run, so a client at its
    limit can stop its jobs.)"""
    while type(node) is Tagged:
        node = node.body
    kind = type(node)
    if kind is Assign:
        return bool(node.modifiers)  # ``x = 1 time:500`` moves, then waits
    if kind is ExprStatement:
        return type(node.expr) is Call and ".".join(node.expr.path) in _JOB_CALLS
    if kind is If:
        return any(b is not None and _may_start_jobs(b) for b in (node.then, node.orelse))
    return kind not in _INSTANT


def _statement_tags(node: Node) -> tuple[str, ...]:
    tags: tuple[str, ...] = ()
    while type(node) is Tagged:
        tags = (*tags, node.tag)
        node = node.body
    return tags


def _top_level_advance(node: Node) -> tuple[tuple[str, ...], Any] | None:
    """``[tag:] emulator.advance(ms)`` as a whole statement: (tags, the ms expression)."""
    tags: tuple[str, ...] = ()
    while type(node) is Tagged:
        tags = (*tags, node.tag)
        node = node.body
    if type(node) is ExprStatement and type(node.expr) is Call:
        call = node.expr
        if call.path == ("emulator", "advance") and len(call.args) == 1:
            return tags, call.args[0]
    return None
