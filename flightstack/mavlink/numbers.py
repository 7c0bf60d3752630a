"""Numbers at the wire: command parameters (floats, NaN for unset) read as whole numbers only when they are
one, and values packed into integer fields clamped to the field, so that no input or state raises."""

import math
from typing import Callable

INT16 = (-(2**15), 2**15 - 1)
UINT16 = (0, 2**16 - 1)
INT32 = (-(2**31), 2**31 - 1)


def whole(value: float, low: int, high: int) -> int | None:
    """`value` as an int when it is a whole number in [low, high]; None otherwise (NaN, inf, 2.5, ...)."""
    if not (math.isfinite(value) and value == math.floor(value) and low <= value <= high):
        return None
    return int(value)


def clamped(value: float, low: int, high: int, invalid: int, to_int: Callable[[float], int] = int) -> int:
    """`value` made an int by `to_int` (int truncates, round rounds) and clamped into an integer field
    [low, high]; `invalid` (the field's unknown value) when it is NaN."""
    if math.isnan(value):
        return invalid
    return to_int(min(max(value, low), high))


def wrapped(value: float, modulo: int) -> int:
    """`value` truncated to an int and wrapped into [0, modulo) (a heading in degrees or centidegrees); 0 when
    it is not finite."""
    return int(value) % modulo if math.isfinite(value) else 0
