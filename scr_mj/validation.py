"""Checks of user-given values (type, finiteness, range) with errors that name the value.

Two forms: the functions `integer`, `real`, `boolean` and `choice` check one argument, and a
`Range` describes the numbers a setting accepts, so that a config's fields and the command-line
options built from them (`Range.parse`) share one description (`Range.describe`).

Each check returns the value in its plain Python type (``numpy.int64(3)`` -> ``3``), so a
checked value can go into JSON as it is. Errors are `ArgumentError` (a `ValueError`); a value of
the wrong type raises `ArgumentTypeError`, which is also a `TypeError`. Booleans are not
numbers here: ``True`` for a count or a length is refused, as are strings such as ``"10"``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers

import numpy as np


class ArgumentError(ValueError):
    """A bad argument value; `argument` names the argument and `value` holds what was given."""

    def __init__(self, argument: str, value, message: str):
        super().__init__(message)
        self.argument = argument
        self.value = value


class ArgumentTypeError(ArgumentError, TypeError):
    """An argument of the wrong type (e.g. the string ``"10"`` for a number of seconds)."""


def brief(value, limit: int = 80) -> str:
    """``repr(value)``, cut to `limit` characters (for error messages about any input)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not hide the real error
        text = f"<{type(value).__name__} object>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _shown(value) -> str:
    """``'10' (str)``: the value and its type, for error messages."""
    return f"{brief(value)} ({type(value).__name__})"


def _is_bool(value) -> bool:
    return isinstance(value, bool | np.bool_)


def _range_text(minimum, maximum, exclusive_minimum: bool) -> str:
    parts = []
    if minimum is not None:
        parts.append(f"{'>' if exclusive_minimum else '>='} {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    return " and ".join(parts)


def integer(name: str, value, *, minimum: int | None = None, maximum: int | None = None,
            optional: bool = False) -> int | None:
    """`value` as an int, checked to be an integer (not a bool or a float) in range.

    Args:
        name: the argument's name, for the error message.
        value: the value given.
        minimum: smallest allowed value (None: no bound).
        maximum: largest allowed value (None: no bound).
        optional: whether None is allowed (and returned as None).

    Raises:
        ArgumentTypeError: if `value` is not an integer (or None when allowed).
        ArgumentError: if it is out of range.
    """
    if value is None and optional:
        return None
    wanted = "an int" + (" or None" if optional else "")
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise ArgumentTypeError(name, value, f"{name} must be {wanted}, got {_shown(value)}")
    value = int(value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ArgumentError(name, value, f"{name} must be an int "
                            f"{_range_text(minimum, maximum, False)}, got {value!r}")
    return value


def real(name: str, value, *, minimum: float | None = None, maximum: float | None = None,
         exclusive_minimum: bool = False, optional: bool = False) -> float | None:
    """`value` as a float, checked to be a finite real number (not a bool or a string) in
    range.

    Args:
        name: the argument's name, for the error message.
        value: the value given (an int or a float, numpy scalars included).
        minimum: smallest allowed value (None: no bound).
        maximum: largest allowed value (None: no bound).
        exclusive_minimum: whether `minimum` itself is refused (``> minimum``).
        optional: whether None is allowed (and returned as None).

    Raises:
        ArgumentTypeError: if `value` is not a real number (or None when allowed).
        ArgumentError: if it is not finite or out of range.
    """
    if value is None and optional:
        return None
    wanted = "a number" + (" or None" if optional else "")
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise ArgumentTypeError(name, value, f"{name} must be {wanted}, got {_shown(value)}")
    try:
        value = float(value)
    except OverflowError:  # an int too large for a float
        raise ArgumentError(name, value, f"{name} must be a finite number, got "
                            f"{_shown(value)}") from None
    if not math.isfinite(value):
        raise ArgumentError(name, value, f"{name} must be a finite number, got {value!r}")
    too_small = minimum is not None and (value <= minimum if exclusive_minimum
                                         else value < minimum)
    if too_small or (maximum is not None and value > maximum):
        raise ArgumentError(name, value, f"{name} must be a number "
                            f"{_range_text(minimum, maximum, exclusive_minimum)}, got {value!r}")
    return value


def boolean(name: str, value) -> bool:
    """`value` as a bool, checked to be one (``True``/``False`` or a numpy bool, not 0/1).

    Raises:
        ArgumentTypeError: if `value` is not a bool.
    """
    if not _is_bool(value):
        raise ArgumentTypeError(name, value, f"{name} must be True or False, got "
                                f"{_shown(value)}")
    return bool(value)


def choice(name: str, value, choices) -> str:
    """`value`, checked to be one of the strings `choices`.

    Raises:
        ArgumentTypeError: if `value` is not a string.
        ArgumentError: if it is not one of `choices`.
    """
    choices = tuple(choices)
    if not isinstance(value, str):
        raise ArgumentTypeError(name, value, f"{name} must be one of {choices}, got "
                                f"{_shown(value)}")
    if value not in choices:
        raise ArgumentError(name, value, f"{name} must be one of {choices}, got {value!r}")
    return value


# -- ranges of settings -------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Range:
    """The numbers a setting accepts.

    Attributes:
        integer: whole numbers only (an int, not a bool or a float); else any finite number.
        low: the smallest allowed value (None: no lower bound).
        high: the largest allowed value (None: no upper bound).
        low_open: `low` itself is excluded.
        high_open: `high` itself is excluded.
    """

    integer: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def describe(self) -> str:
        """What the range accepts, in words: ``"an integer >= 1"``, ``"a number in [0, 1]"``."""
        what = "an integer" if self.integer else "a number"
        low, high = _format(self.low), _format(self.high)
        if self.low is not None and self.high is not None:
            return (f"{what} in {'(' if self.low_open else '['}{low}, {high}"
                    f"{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"{what} {'>' if self.low_open else '>='} {low}"
        if self.high is not None:
            return f"{what} {'<' if self.high_open else '<='} {high}"
        return what if self.integer else "a finite number"

    def contains(self, value: float) -> bool:
        """Whether the number `value` (of the right kind) lies within the bounds."""
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return self.high is None or not (value > self.high
                                          or (self.high_open and value == self.high))

    def check(self, value, name: str) -> int | float:
        """`value` as an int (integer ranges) or a float.

        Raises:
            ArgumentTypeError: naming `name` and the value, for a value of another type
                (bools and strings included).
            ArgumentError: for a non-finite number or one outside the range.
        """
        kind = numbers.Integral if self.integer else numbers.Real
        message = f"{name} must be {self.describe()}, got {brief(value, 60)}"
        if not isinstance(value, kind) or _is_bool(value):
            raise ArgumentTypeError(name, value, message)
        number = value
        if not self.integer:
            try:
                number = float(value)
            except OverflowError:  # an int too large for a float
                number = math.inf
        if not (self.integer or math.isfinite(number)) or not self.contains(number):
            raise ArgumentError(name, value, message)
        return int(number) if self.integer else number

    def parse(self, text: str) -> int | float:
        """The number a command-line string gives.

        Raises:
            ValueError: saying what is expected and what `text` was.
        """
        try:
            value = int(text) if self.integer else float(text)
        except (TypeError, ValueError):
            value = None
        if value is None or (not self.integer and not math.isfinite(value)) \
                or not self.contains(value):
            raise ValueError(f"expected {self.describe()}, got {brief(text, 60)}")
        return value


def _format(bound: float | None) -> str:
    if bound is None:
        return ""
    return str(int(bound)) if float(bound).is_integer() else f"{bound:g}"


#: Common ranges.
POSITIVE_INT = Range(integer=True, low=1)
NONNEGATIVE_INT = Range(integer=True, low=0)
FINITE = Range()
POSITIVE = Range(low=0, low_open=True)
NONNEGATIVE = Range(low=0)
UNIT_INTERVAL = Range(low=0, high=1)
