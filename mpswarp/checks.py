"""Checks of the Python API's arguments: each returns the value, or raises a TypeError or
ValueError whose message starts with the argument's name."""

from __future__ import annotations

import math
import numbers

import numpy as np


def check_integer(value, name: str, minimum: int, default: str = "") -> int:
    """``value`` as an int: an integer (Python's or numpy's, not a bool) of at least ``minimum``.
    ``default`` says what None gives, for the message."""
    hint = f" (None: {default})" if default else ""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer{hint}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}{hint}, got {value!r}")
    return int(value)


def check_flag(value, name: str) -> bool | None:
    """A switch: True, False (Python's or numpy's) or None (the default). A string such as "no"
    would otherwise count as on."""
    if value is None:
        return None
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True, False or None (the default), got {value!r}")
    return bool(value)


def check_choice(value, name: str, choices) -> str:
    """``value`` if it is one of ``choices``."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
    return value


def check_number(value, name: str) -> float:
    """A real number (Python's or numpy's, not a bool) as a float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r:.60}")
    return float(value)


def check_finite(value, name: str) -> float:
    """A finite real number as a float."""
    value = check_number(value, name)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return value


def check_positive(value, name: str, what: str = "number") -> float:
    """A finite real number above 0 as a float; ``what`` it is, for the message ("rate [1/s]")."""
    value = check_number(value, name)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive, finite {what}, got {value!r}")
    return value


def check_time(value, name: str) -> float:
    """A simulated time [s]: a finite number >= 0."""
    t = check_number(value, name)
    if not (math.isfinite(t) and t >= 0.0):
        raise ValueError(f"{name} must be a finite time >= 0 [s], got {value!r}")
    return t
