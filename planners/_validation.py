"""Input checks shared by the planner modules (private).

Every check raises :class:`ValueError` naming the offending argument and value.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def positive(value: Any, name: str) -> float:
    """Return ``value`` as a float, requiring a finite number > 0."""
    v = _finite_scalar(value, name)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def nonnegative(value: Any, name: str) -> float:
    """Return ``value`` as a float, requiring a finite number >= 0."""
    v = _finite_scalar(value, name)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def finite(value: Any, name: str) -> float:
    """Return ``value`` as a finite float."""
    return _finite_scalar(value, name)


def _finite_scalar(value: Any, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def array(value: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
    """Return ``value`` as a new float array of exactly ``shape`` with finite entries."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == shape and value.size <= 16:
        # the controllers' small states, every tick: the same copy, finiteness read as floats
        arr = np.array(value, dtype=float)
        if all(map(math.isfinite, arr.ravel().tolist())):
            return arr
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a numeric array of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr!r}")
    return arr


def frozen(arr: np.ndarray) -> np.ndarray:
    """Mark an array read-only (for arrays held by frozen dataclasses) and return it."""
    arr.setflags(write=False)
    return arr
