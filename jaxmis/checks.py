"""Value checks shared by the Python API and the command line, so that both accept the same
values and refuse the others with the same words.

A check is an object with `check(value)` (a Python value: returns it normalized, raises
`ValueError("expected ..., got ...")`) and `parse(text)` (a command-line string: the same
check after conversion). `field(name, value, check)` prefixes the field's name; the command
line wraps `parse` in `argtype`, which argparse prefixes with the option's name; `integer`,
`real` and `output_file` are the argparse types the subcommands share (`jaxmis.cli`,
`jaxmis.render.command`).
"""

import argparse
import dataclasses
import math
import numbers
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

MAX_INT = 2**31 - 1  # counts (passes, repetitions, ...) stay within int32 in jitted code
MAX_SEED = 2**63 - 1  # `jax.random.key` takes a signed 64-bit seed
MAX_BETA = 1000.0  # larger power-heuristic exponents are the maximum heuristic in floating point


@dataclasses.dataclass(frozen=True)
class Integer:
    """An integer in [low, high] (not a bool, not a float, even an integral one)."""

    low: int
    high: int = MAX_INT

    @property
    def expected(self) -> str:
        return f"an integer in [{self.low}, {self.high}]"

    def check(self, value) -> int:
        if (isinstance(value, bool) or not isinstance(value, numbers.Integral)
                or not self.low <= value <= self.high):
            raise ValueError(f"expected {self.expected}, got {value!r}")
        return int(value)

    def parse(self, text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise ValueError(f"expected {self.expected}, got {text!r}") from None
        if not self.low <= value <= self.high:
            raise ValueError(f"expected {self.expected}, got {text!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Real:
    """A finite number in [low, high] (`low_open`: in (low, high])."""

    low: float
    high: float = math.inf
    low_open: bool = False

    @property
    def expected(self) -> str:
        if self.high == math.inf:
            return f"a finite number {'>' if self.low_open else '>='} {self.low:g}"
        return f"a number in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"

    def _ok(self, value: float) -> bool:
        return (math.isfinite(value) and value <= self.high
                and (self.low < value if self.low_open else self.low <= value))

    def check(self, value) -> float:
        if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                or not self._ok(float(value))):
            raise ValueError(f"expected {self.expected}, got {value!r}")
        return float(value)

    def parse(self, text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not self._ok(value):
            raise ValueError(f"expected {self.expected}, got {text!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of `values` (strings)."""

    values: tuple[str, ...]

    @property
    def expected(self) -> str:
        return f"one of {', '.join(self.values)}"

    def check(self, value) -> str:
        if not isinstance(value, str) or value not in self.values:
            raise ValueError(f"expected {self.expected}, got {value!r}")
        return value

    parse = check


@dataclasses.dataclass(frozen=True)
class Flag:
    """True or False."""

    expected = "True or False"

    def check(self, value) -> bool:
        if not isinstance(value, bool):
            raise ValueError(f"expected {self.expected}, got {value!r}")
        return value


@dataclasses.dataclass(frozen=True)
class Resolution:
    """(width, height), each in [1, max_side]; on the command line `WxH`."""

    max_side: int

    @property
    def expected(self) -> str:
        return f"WxH with sides in [1, {self.max_side}]"

    def check(self, value) -> tuple[int, int]:
        side = Integer(1, self.max_side)
        try:
            width, height = value
            return side.check(width), side.check(height)
        except (TypeError, ValueError):
            raise ValueError(f"expected (width, height) with sides in [1, {self.max_side}], "
                             f"got {value!r}") from None

    def parse(self, text: str) -> tuple[int, int]:
        try:
            width, height = (int(v) for v in text.lower().split("x"))
        except ValueError:
            raise ValueError(f"expected WxH, e.g. 256x256, got {text!r}") from None
        if not (1 <= width <= self.max_side and 1 <= height <= self.max_side):
            raise ValueError(f"expected {self.expected}, got {text!r}")
        return width, height


@dataclasses.dataclass(frozen=True)
class Optional:
    """None, or what `inner` accepts."""

    inner: Any

    def check(self, value):
        return None if value is None else self.inner.check(value)

    def parse(self, text: str):
        return self.inner.parse(text)


def field(name: str, value, check) -> Any:
    """`check.check(value)`, its error prefixed with `name`."""
    try:
        return check.check(value)
    except ValueError as error:
        raise ValueError(f"{name}: {error}") from None


def argtype(check) -> Callable[[str], Any]:
    """An argparse `type=` from a check (argparse names the option in the message)."""

    def parse(text: str):
        try:
            return check.parse(text)
        except ValueError as error:
            raise argparse.ArgumentTypeError(str(error)) from None

    return parse


def integer(low: int, high: int = MAX_INT):
    """An argparse type: an integer in [low, high]."""
    return argtype(Integer(low, high))


def real(low: float, high: float = math.inf, *, low_open: bool = False):
    """An argparse type: a finite number in [low, high] (`low_open`: in (low, high])."""
    return argtype(Real(low, high, low_open))


def output_file(text: str) -> Path:
    """An argparse type: a file that can be written (its folder is created if needed)."""
    path = Path(text)
    if not text or path.is_dir():
        raise argparse.ArgumentTypeError(f"expected a file name, got the folder {text!r}")
    folder = next(p for p in path.absolute().parents if p.exists())
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {folder} is not a writable "
                                         "folder")
    return path
