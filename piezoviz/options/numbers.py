"""Range-checked numbers for argparse: one place where every numeric option is parsed.

Each factory returns an argparse ``type``: it turns the text into a finite
``int`` or ``float`` inside a range, or raises ``argparse.ArgumentTypeError``
with one line that says what was expected (``expected an integer in [1, 64],
not '0'``).  NaN and infinities are never accepted, nor empty text.
"""

from __future__ import annotations

import argparse
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Generic, TypeVar

N = TypeVar("N", int, float)

#: TCP/UDP ports; 0 lets the system choose.
MAX_PORT: Final = 65535
#: The most actuators (sectors) a robot of a command may have: the virtual board's.
MAX_ACTUATORS: Final = 64
#: The longest duration or timeout, in seconds (about 116 days): "longer" is "never"
#: (leave the option out), and a wait of 1e300 s overflows the platform's clock.
MAX_SECONDS: Final = 1e7


def _bounds(low: float, high: float, open_low: bool, open_high: bool) -> str:
    """The range as words: ``in [1, 64]``, ``> 0``, ``<= 10``, or '' (any)."""
    has_low, has_high = math.isfinite(low), math.isfinite(high)
    if has_low and has_high:
        left, right = "(" if open_low else "[", ")" if open_high else "]"
        return f" in {left}{low:g}, {high:g}{right}"
    if has_low:
        return f" {'>' if open_low else '>='} {low:g}"
    if has_high:
        return f" {'<' if open_high else '<='} {high:g}"
    return ""


@dataclass(frozen=True)
class Number(Generic[N]):
    """An argparse type: a finite number ``cast`` from the text, in [low, high] (or as told).

    ``what`` names the value in the message (default "a number" or "an integer");
    ``low``/``high`` of ±inf mean no bound on that side.  Its fields say the range,
    so that tests and help can read it.
    """

    cast: Callable[[str], N]
    low: float = -math.inf
    high: float = math.inf
    open_low: bool = False
    open_high: bool = False
    what: str | None = None

    def accepts(self, value: float) -> bool:
        """Whether ``value`` is inside the range (and finite)."""
        if not (isinstance(value, int) or math.isfinite(value)):
            return False
        above = value > self.low if self.open_low else value >= self.low
        below = value < self.high if self.open_high else value <= self.high
        return above and below

    @property
    def expected(self) -> str:
        """``expected an integer in [1, 64]``."""
        integer = self.cast is int or self.what == "an integer"
        if self.low == 0 and self.open_low and not math.isfinite(self.high) and not self.what:
            return f"expected {'a positive integer' if integer else 'a positive number'}"
        noun = self.what or ("an integer" if integer else "a number")
        return f"expected {noun}{_bounds(self.low, self.high, self.open_low, self.open_high)}"

    def __call__(self, text: str) -> N:
        try:
            value = self.cast(text.strip())
        except ValueError:
            value = None
        if value is None or not self.accepts(value):
            raise argparse.ArgumentTypeError(f"{self.expected}, not {text!r}")
        return value


def number(
    cast: Callable[[str], N],
    low: float = -math.inf,
    high: float = math.inf,
    *,
    open_low: bool = False,
    open_high: bool = False,
    what: str | None = None,
) -> Number[N]:
    """A :class:`Number` type (see there)."""
    return Number(cast, low, high, open_low, open_high, what)


def int_in(
    low: float = -math.inf, high: float = math.inf, *, what: str | None = None, base: int = 10
) -> Number[int]:
    """An integer in [low, high] (``base`` 0 also takes 0x.. and 0o..)."""
    cast: Callable[[str], int] = int if base == 10 else functools.partial(int, base=base)
    return number(cast, low, high, what=what or "an integer")


#: A robot's actuator count c, in [1, :data:`MAX_ACTUATORS`] (a board's, a monitor's).
ACTUATOR_COUNT: Final = int_in(1, MAX_ACTUATORS)


def float_in(
    low: float = -math.inf,
    high: float = math.inf,
    *,
    open_low: bool = False,
    open_high: bool = False,
    what: str | None = None,
) -> Number[float]:
    """A finite float in the range (closed unless told open)."""
    return number(float, low, high, open_low=open_low, open_high=open_high, what=what)


#: > 0 (a speed, a step, a frequency)
positive_float: Final = number(float, 0.0, open_low=True)
#: >= 0
non_negative_float: Final = number(float, 0.0)
#: >= 1
positive_int: Final = number(int, 1, what="an integer")
#: >= 0
non_negative_int: Final = number(int, 0, what="an integer")
#: a share in [0, 1) (slip, relative noise)
fraction: Final = number(float, 0.0, 1.0, open_high=True)
#: a number of seconds in [0, MAX_SECONDS]
seconds: Final = number(float, 0.0, MAX_SECONDS, what="a number of seconds")
#: a number of seconds in (0, MAX_SECONDS]
positive_seconds: Final = number(float, 0.0, MAX_SECONDS, open_low=True, what="a number of seconds")
#: a TCP port, 0 (any free port) to 65535
port: Final = number(int, 0, MAX_PORT, what="a port (0: any free port)")
