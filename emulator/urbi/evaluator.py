"""Expressions of the emulator's URBI interpreter: the value of a syntax tree, over the devices.

Pure evaluation, no output: a fault the robot would refuse raises
:class:`~emulator.urbi.devices.DeviceError`, which the kernel answers as a ``!!!`` line.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any

from emulator.urbi.devices import DeviceError, Devices, Value
from protocols.urbi.syntax import Binary, BinOp, Call, ListLit, Name, Number, String, Unary

__all__ = ["Evaluator", "format_value", "number", "truthy"]


class Evaluator:
    """Evaluates expressions against ``devices``; remembers the readers of sensor-loop lists."""

    def __init__(self, devices: Devices) -> None:
        self.devices = devices
        self._lists: dict[int, tuple[ListLit, Callable[[], tuple[float, ...]] | None]] = {}

    def eval(self, expr: Any) -> Value | tuple:
        """The value of ``expr``. Raises :class:`~emulator.urbi.devices.DeviceError` (the text
        of its ``!!!`` line) if the robot would refuse it."""
        kind = type(expr)
        if kind is Number:
            return expr.value
        if kind is Name:
            if expr.path in _CONSTANTS:
                return _CONSTANTS[expr.path]
            return self.devices.read(expr.path)
        if kind is String:
            return expr.value
        if kind is BinOp:
            return self._binop(expr)
        if kind is Unary:
            value = self.eval(expr.operand)
            return -number(value) if expr.op == "-" else float(not truthy(value))
        if kind is Call:
            name = ".".join(expr.path)
            if name in ("wait", "waituntil", "emulator.advance"):
                raise DeviceError(f"{name} can only be used as a statement")
            result = self.devices.call(expr.path, [self.eval(a) for a in expr.args])
            if result.value is None:
                raise DeviceError(f"{name} has no value")
            return result.value
        if kind is ListLit:
            read = self._list_reader(expr)
            if read is not None:
                return read()
            return tuple([self.eval(item) for item in expr.items])
        if kind is Binary:
            raise DeviceError("a binary value can only be assigned (speaker.val = BIN ...)")
        raise DeviceError(f"cannot evaluate {expr!r}")

    def _list_reader(self, expr: ListLit) -> Callable[[], tuple[float, ...]] | None:
        """A sensor loop's list (``[legLF1.val, ..., accelZ.val]``, evaluated every cycle) as
        the devices' reader of all its items at once, found once per list; None unless every
        item is a joint's or sensor's ``val``."""
        known = self._lists.get(id(expr))
        if known is not None and known[0] is expr:  # the very node (ids are reused)
            return known[1]
        names = all(type(item) is Name and item.path not in _CONSTANTS for item in expr.items)
        reader = self.devices.quick_list([item.path for item in expr.items]) if names else None
        if len(self._lists) >= _LISTS_MAX:  # scripts keep a few loops; clients may send many
            self._lists.clear()
        self._lists[id(expr)] = (expr, reader)
        return reader

    def _binop(self, expr: BinOp) -> Value:
        op = expr.op
        left = self.eval(expr.left)
        if op == "&&":
            return float(truthy(left) and truthy(self.eval(expr.right)))
        if op == "||":
            return float(truthy(left) or truthy(self.eval(expr.right)))
        right = self.eval(expr.right)
        if op == "+" and (isinstance(left, str) or isinstance(right, str)):
            return format_value(left) + format_value(right)
        if op in ("==", "!="):
            same = left == right
            return float(same if op == "==" else not same)
        a, b = number(left), number(right)
        if op in ("/", "%") and b == 0:
            raise DeviceError("Division by zero")
        try:
            return float(_ARITHMETIC[op](a, b))
        except (OverflowError, ValueError, TypeError) as exc:  # 1e308 ^ 2, (-1) ^ 0.5
            raise DeviceError(f"EXPR evaluation failed ({exc})") from None


_CONSTANTS: dict[tuple[str, ...], float] = {("pi",): math.pi, ("inf",): math.inf}
_LISTS_MAX = 256  # list nodes whose readers Evaluator._list_reader remembers
_ARITHMETIC: dict[str, Callable[[float, float], Any]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
    "/": operator.truediv,
    "%": operator.mod,
    "^": operator.pow,
    "<": operator.lt,
    ">": operator.gt,
    "<=": operator.le,
    ">=": operator.ge,
}


def number(value: Any) -> float:
    """``value`` as a number; :class:`DeviceError` (``a number was expected``) if it is not."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DeviceError("a number was expected")
    return float(value)


def truthy(value: Any) -> bool:
    """URBI's truth of a value (0 is false)."""
    return bool(value) if not isinstance(value, float) else value != 0.0


def format_value(value: Any) -> str:
    """A value as ``echo`` and string ``+`` print it."""
    if isinstance(value, float):
        return f"{value:f}"
    if isinstance(value, str):
        return value
    if isinstance(value, tuple):
        return "[" + ",".join(format_value(v) for v in value) + "]"
    return f"BIN {len(value.data)}"
