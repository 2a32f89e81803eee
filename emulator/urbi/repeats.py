"""The kernel's statements that repeat or watch a condition (``loop``, ``loopn``, ``while``,
``for``, ``foreach``, ``every``, ``timeout``, ``waituntil``, ``at``, ``whenever``): generators
that the work cycle resumes, each pass started through the kernel. :class:`Repeats` is a base
of :class:`~emulator.urbi.kernel.Kernel`, apart so that the kernel module stays readable.
"""

from __future__ import annotations

from typing import Any

from emulator.urbi.evaluator import truthy
from emulator.urbi.jobs import NEXT_CYCLE, Job, JobGen, Session
from protocols.urbi.syntax import At, For, Foreach, Node, Whenever, While

__all__ = ["Repeats"]


class Repeats:
    """The repeating statements' generators. They use the kernel's ``world``, ``devices``,
    ``_start``, ``_spawn``, ``_kill`` and ``_eval_or_report``; each yields :data:`NEXT_CYCLE`
    (or a robot time) between passes, so that no loop runs twice in one work cycle."""

    world: Any
    devices: Any

    def _inline(self, node: Node, session: Session, tags: tuple) -> JobGen:
        """Run ``node`` inside the calling job: started now, its passes (if any) to their end."""
        gen = self._start(node, session, tags)
        if gen is not None:
            yield from gen

    def _loop(self, body: Node, session: Session, tags: tuple, count: int | None) -> JobGen:
        """``loop``/``loopn``: one pass per work cycle at most."""
        done = 0
        while count is None or done < count:
            gen = self._start(body, session, tags)  # _inline's work, without a generator per pass
            if gen is not None:
                yield from gen
            done += 1
            yield NEXT_CYCLE

    def _while(self, node: While, session: Session, tags: tuple) -> JobGen:
        while True:
            cond = self._eval_or_report(node.cond, session, tags)
            if cond is None or not truthy(cond):
                return
            yield from self._inline(node.body, session, tags)
            yield NEXT_CYCLE

    def _for(self, node: For, session: Session, tags: tuple) -> JobGen:
        """``for (init; cond; step) body``: a ``while`` with an init and a step."""
        if node.init is not None:
            yield from self._inline(node.init, session, tags)
        while True:
            cond = self._eval_or_report(node.cond, session, tags)
            if cond is None or not truthy(cond):
                return
            yield from self._inline(node.body, session, tags)
            if node.step is not None:
                yield from self._inline(node.step, session, tags)
            yield NEXT_CYCLE

    def _foreach(self, node: Foreach, items: tuple, session: Session, tags: tuple) -> JobGen:
        """``foreach x in [list] body``: one item per work cycle at most, like ``loopn``."""
        for item in items:
            self.devices.assign(node.var, item, {})
            yield from self._inline(node.body, session, tags)
            yield NEXT_CYCLE

    def _monitor(self, node: At | Whenever, hold: float, session: Session, tags: tuple) -> JobGen:
        """``at``/``whenever``: the condition re-evaluated every work cycle, like ``waituntil``;
        ``at`` acts on each change (its branches run beside it), ``whenever`` runs its body
        (to its end) while the condition is true and its ``else`` branch (to its end) while it
        is false. A condition that fails ends the monitor."""
        whenever = type(node) is Whenever
        was, since = False, None
        while True:
            value = self._eval_or_report(node.cond, session, tags)
            if value is None:
                return
            now = float(self.world.time_ms)
            since = (since if since is not None else now) if truthy(value) else None
            held = since is not None and now - since >= hold
            branch = None
            if whenever:
                branch = node.body if held else node.orelse
            elif held != was:
                branch = node.then if held else node.onleave
            was = held
            gen = None if branch is None else self._start(branch, session, tags)
            if gen is not None and whenever:
                yield from gen
            elif gen is not None:
                self._spawn(gen, session, tags)
            yield NEXT_CYCLE

    def _every(self, period: float, body: Node, session: Session, tags: tuple) -> JobGen:
        due = float(self.world.time_ms)
        while True:
            gen = self._start(body, session, tags)
            if gen is not None:
                self._spawn(gen, session, tags)
            due += period
            while due <= self.world.time_ms:  # never more than once per cycle, no catch-up burst
                due += period
            yield due

    def _timeout(self, child: Job, ms: float) -> JobGen:
        deadline = self.world.time_ms + ms
        while not child.done and self.world.time_ms < deadline:
            yield NEXT_CYCLE
        if not child.done:
            self._kill([child])

    def _waituntil(self, cond: Any, session: Session, tags: tuple) -> JobGen | None:
        def wait() -> JobGen:
            while True:
                value = self._eval_or_report(cond, session, tags)
                if value is None or truthy(value):
                    return
                yield NEXT_CYCLE

        return wait()
