"""Bezier curves on the phase ``s`` in [0, 1], with time derivatives for a given duration."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from math import comb
from typing import NamedTuple

import numpy as np

from . import _validation as check


class TrajectoryPoint(NamedTuple):
    """Value and first/second time derivatives (floats, or arrays of matching shape)."""

    pos: float | np.ndarray
    vel: float | np.ndarray
    acc: float | np.ndarray


@dataclass(frozen=True, eq=False)  # holds arrays: compare by identity
class Bezier:
    """Bezier curve ``b(s) = sum_i c_i C(n, i) s^i (1 - s)^(n - i)`` of degree ``n``.

    ``coeffs`` has shape (n + 1,) (scalar curve) or (n + 1, d) (curve in R^d); n >= 1.
    Evaluation is not clipped to [0, 1].
    """

    coeffs: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.coeffs, dtype=float)
        if c.ndim not in (1, 2) or c.shape[0] < 2 or not np.all(np.isfinite(c)):
            raise ValueError(f"coeffs must be a finite array of shape (n+1,) or (n+1, d) with n >= 1, got {self.coeffs!r}")
        object.__setattr__(self, "coeffs", check.frozen(c))

    @property
    def degree(self) -> int:
        return self.coeffs.shape[0] - 1

    def derivative(self) -> "Bezier":
        """The derivative ``db/ds`` (degree n - 1; for n = 1 a constant as a degree-1 curve)."""
        return self._derivative

    @cached_property
    def _derivative(self) -> "Bezier":
        n = self.degree
        d = n * np.diff(self.coeffs, axis=0)
        return Bezier(d if n > 1 else np.concatenate([d, d]))

    @cached_property
    def _binomials(self) -> np.ndarray:
        n = self.degree
        return np.array([comb(n, j) for j in range(n + 1)], dtype=float)

    @cached_property
    def _scalar_coeffs(self) -> list[float] | None:
        """``C(n, i) c_i`` as floats for the fast scalar path (scalar curves only)."""
        if self.coeffs.ndim != 1:
            return None
        return [float(b * c) for b, c in zip(self._binomials, self.coeffs)]

    def __call__(self, s: float | np.ndarray) -> np.ndarray:
        """``b(s)``: a float for a scalar curve at scalar ``s``; otherwise an array of shape
        ``s.shape + coeffs.shape[1:]``."""
        fast = self._scalar_coeffs
        if fast is not None and isinstance(s, (float, int)):  # the 1 kHz path: plain floats
            n, u, value, sp = self.degree, 1.0 - s, 0.0, 1.0
            for i, c in enumerate(fast):
                value += c * sp * u ** (n - i)
                sp *= s
            return value
        s_arr = np.asarray(s, dtype=float)
        n = self.degree
        i = np.arange(n + 1)
        basis = self._binomials * s_arr[..., None] ** i * (1.0 - s_arr[..., None]) ** (n - i)  # (..., n+1)
        out = np.tensordot(basis, self.coeffs, axes=([-1], [0]))
        return out if out.ndim else float(out)

    def evaluate(self, s: float | np.ndarray, duration: float = 1.0) -> TrajectoryPoint:
        """Value and time derivatives at phase ``s = t / duration``.

        ``db/dt = b'(s) / duration``, ``d2b/dt2 = b''(s) / duration^2``.
        """
        duration = check.positive(duration, "duration")
        d1 = self._derivative
        d2 = d1._derivative
        fast = self._scalar_coeffs
        if fast is not None and isinstance(s, (float, int)):  # (what __call__ does, three times, in one call)
            return TrajectoryPoint(_scalar_value(fast, s), _scalar_value(d1._scalar_coeffs, s) / duration,
                                   _scalar_value(d2._scalar_coeffs, s) / duration**2)
        return TrajectoryPoint(self(s), d1(s) / duration, d2(s) / duration**2)


def _scalar_value(fast: list[float], s: float) -> float:
    """``b(s)`` of a scalar curve from its ``C(n, i) c_i`` (:meth:`Bezier.__call__`'s sum, term by term)."""
    n, u, value, sp = len(fast) - 1, 1.0 - s, 0.0, 1.0
    for i, c in enumerate(fast):
        value += c * sp * u ** (n - i)
        sp *= s
    return value
