"""A setting of the schema (``Setting``) and the value types of its command-line options."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Setting", "TYPES", "positive_int", "seed_value", "number", "size_value"]


# --- value types: one line per error, as the command line prints them -------------------


def _whole(text) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def positive_int(text) -> int:
    """A whole number > 0 (argparse ``type``)."""
    value = _whole(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be > 0")
    return value


def seed_value(text) -> int:
    """A seed: a whole number in [0, 2^128) (argparse ``type``)."""
    value = _whole(text)
    if not 0 <= value < 2**128:
        raise argparse.ArgumentTypeError(f"{value} must be in [0, 2^128)")
    return value


def number(text) -> float:
    """A finite number (argparse ``type``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def size_value(text, what: str = "fiber size"):
    """A size: a finite number, or a distribution in one of ``sizes.FORMS``
    (``lognormal:10:0.3``), read and checked now (argparse ``type``; a table's file too)."""
    try:
        value = float(text)
    except ValueError:
        from .._util import FiberfillError
        from ..sizes import Sizes

        try:
            return Sizes.parse(text, what)
        except FiberfillError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


TYPES: dict[str, Callable | None] = {
    "count": positive_int,
    "int": int,
    "seed": seed_value,
    "number": number,
    "numbers": number,
    "size": size_value,
    "text": None,
    "file": None,
    "output": None,
    "choice": None,
    "flag": None,
}


@dataclass(frozen=True)
class Setting:
    """One setting.

    Attributes
    ----------
    name : str
        The key: argparse dest, batch TOML key, studio field.
    flags : tuple of str
        Its options (``("-n", "--count")``); empty for a positional argument.
    type : str
        ``count`` (whole > 0), ``int``, ``seed``, ``number``, ``numbers`` (several),
        ``size`` (a number or a distribution's text form, ``sizes.FORMS``), ``text``,
        ``file`` (an input file), ``output`` (a file written), ``choice``,
        ``flag`` (on or off).
    help : str
        What it does, without its default (which :func:`add_arguments` adds).
    group : str
        The group it is shown in (the CLI's help, the studio's panel).
    commands : tuple of str
        The commands that take it: ``fill``, ``convert``, ``render``, ``batch``, ``job``.
    unit : str
        ``shape units``, ``degrees``, ``fibers``, ...; "" for none.
    low, high : float or None
        Its range, inclusive; None for open.
    default : value, callable or None
        The value used when it is not given; a callable reads the library's own default.
        None: the library decides from the other settings (the help says how).
    parse_default
        What argparse stores when the option is absent (None: "not given" reaches the
        library, which applies ``default``).
    nargs, metavar, choices, const
        As argparse's; ``choices`` may be a callable (read when the parser is built);
        ``const`` is the value of an option given bare (``nargs="?"``).
    replaces : tuple of str
        Settings this one sets itself: giving both is an error.
    conflicts : tuple of str
        Settings that cannot be given with it.
    studio : bool
        Shown in the studio's panel.
    slider : (low, high) or None
        The studio shows the field off until toggled on, with a slider over this range on
        a log scale (the box beside it takes any value).
    batch : bool
        A key of a batch job.
    """

    name: str
    flags: tuple[str, ...]
    type: str
    help: str
    group: str
    commands: tuple[str, ...] = ("fill",)
    unit: str = ""
    low: float | None = None
    high: float | None = None
    default: Any = None
    parse_default: Any = None
    nargs: int | str | None = None
    metavar: str | tuple | None = None
    choices: tuple | Callable | None = None
    const: Any = None
    replaces: tuple[str, ...] = ()
    conflicts: tuple[str, ...] = ()
    studio: bool = False
    slider: tuple[float, float] | None = None
    batch: bool = True

    @property
    def flag(self) -> str:
        """The option written in a command line: the long one."""
        return self.flags[-1] if self.flags else self.name

    @property
    def label(self) -> str:
        return "/".join(self.flags) if self.flags else self.name

    def default_value(self):
        """The default, read from the library."""
        if self.parse_default is not None:
            return self.parse_default
        return self.default() if callable(self.default) else self.default

    def choice_values(self) -> tuple | None:
        return tuple(self.choices()) if callable(self.choices) else self.choices
