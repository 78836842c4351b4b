"""Validation of configuration values: errors that name the field, the value and what is allowed.

Python and numpy accept more than a configuration means: ``float("0.001")`` parses a string,
``True`` is an integer, ``np.asarray("4", float)`` is 4.0 and an infinite scale silently zeroes an
observation column. These helpers refuse all of that with one message format,
``"<field> must be <allowed>, got <value>"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["integer", "real", "reals"]


def _is_real(value: Any) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)))


def real(name: str, value: Any, ok: Callable[[float], bool] = lambda v: True, allowed: str = "a finite number",
         finite: bool = True) -> float:
    """``value`` as a float if it is a real number (not a bool or a string), finite unless
    ``finite=False`` (NaN never), and ``ok(value)``; else ``ValueError``."""
    if not _is_real(value):
        raise ValueError(f"{name} must be {allowed}, got {value!r} ({type(value).__name__})")
    x = float(value)
    if math.isnan(x) or (finite and math.isinf(x)) or not ok(x):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return x


def integer(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool, not a float) within the bounds."""
    if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        bounds = f">= {minimum}" if maximum is None else (f"<= {maximum}" if minimum is None
                                                          else f"in [{minimum}, {maximum}]")
        raise ValueError(f"{name} must be an integer {bounds}, got {v}")
    return v


def reals(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float64 array of real numbers (no strings, bools or complex numbers), all
    finite, of ``shape`` when given."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):  # ragged
        raise ValueError(f"{name} must be an array of real numbers, got {value!r}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers, got {value!r} (dtype {arr.dtype})")
    arr = arr.astype(np.float64)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}: {value!r}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr
