"""Validation helpers shared by the plant models (ValueError naming the setting and value)."""

from __future__ import annotations

import math
import numbers


def finite(name: str, value: object) -> float:
    """Return ``value`` as a float, or raise ``ValueError`` if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        msg = f'{name}: must be a finite real number, got {value!r}'
        raise ValueError(msg)
    number = float(value)
    if not math.isfinite(number):
        msg = f'{name}: must be a finite real number, got {value!r}'
        raise ValueError(msg)
    return number


def positive(name: str, value: object) -> float:
    """A finite number > 0."""
    number = finite(name, value)
    if number <= 0.0:
        msg = f'{name}: must be > 0, got {value!r}'
        raise ValueError(msg)
    return number


def non_negative(name: str, value: object) -> float:
    """A finite number >= 0."""
    number = finite(name, value)
    if number < 0.0:
        msg = f'{name}: must be >= 0, got {value!r}'
        raise ValueError(msg)
    return number


def in_range(name: str, value: object, low: float, high: float) -> float:
    """A finite number in the closed interval ``[low, high]``."""
    number = finite(name, value)
    if not low <= number <= high:
        msg = f'{name}: must lie in [{low}, {high}], got {value!r}'
        raise ValueError(msg)
    return number


def limit(name: str, value: object) -> float:
    """An actuator limit: a real number that is not NaN (plus or minus infinity allowed)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or math.isnan(float(value)):
        msg = f'{name}: must be a real number (not NaN), got {value!r}'
        raise ValueError(msg)
    return float(value)


def integer(name: str, value: object, *, minimum: int | None = None) -> int:
    """An integer (bool rejected), optionally at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        msg = f'{name}: must be an integer, got {value!r}'
        raise ValueError(msg)
    number = int(value)
    if minimum is not None and number < minimum:
        msg = f'{name}: must be >= {minimum}, got {value!r}'
        raise ValueError(msg)
    return number


def flag(name: str, value: object) -> bool:
    """A boolean switch (only ``True``/``False`` accepted)."""
    if not isinstance(value, bool):
        msg = f'{name}: must be True or False, got {value!r}'
        raise ValueError(msg)
    return value
