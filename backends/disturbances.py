"""Disturbances shared by every backend: external force profiles and the velocity-estimate bias.

A force profile is a callable ``t -> (3,)`` world-frame force in N, ``t`` being the backend
time in s since the last :meth:`backends.Backend.reset`. Backends evaluate it at the start
of every simulation substep and apply the result at the pelvis centre of mass.

>>> push = ramp([100.0, 0.0, 0.0], duration=0.5)
>>> push(0.25)
array([50.,  0.,  0.])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

ForceProfile = Callable[[float], np.ndarray]


def as_vector3(value, what: str) -> np.ndarray:
    """``value`` as a finite float (3,) array, or ValueError naming ``what``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a (3,) array of floats, got {value!r}") from exc
    if arr.shape != (3,):
        raise ValueError(f"{what} must have shape (3,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr}")
    return arr


@dataclass(frozen=True)
class Constant:
    """A constant world-frame force (3,), N."""

    force: np.ndarray

    def __call__(self, t: float) -> np.ndarray:
        return self.force.copy()


@dataclass(frozen=True)
class Ramp:
    """A force growing linearly from 0 at ``start`` to ``force`` at ``start + duration``, then held.

    Attributes:
        force: (3,) final world-frame force, N.
        duration: ramp time, s (0: a step at ``start``).
        start: time the ramp begins, s.
        hold: how long the full force is held after the ramp, s (``inf``: for ever, then 0).
    """

    force: np.ndarray
    duration: float
    start: float = 0.0
    hold: float = float("inf")

    def __call__(self, t: float) -> np.ndarray:
        s = t - self.start
        if s < 0.0 or s >= self.duration + self.hold:
            return np.zeros(3)
        if self.duration <= 0.0 or s >= self.duration:
            return self.force.copy()
        return self.force * (s / self.duration)


def constant(force) -> Constant:
    """A constant force profile; ``force`` (3,) world frame, N."""
    return Constant(as_vector3(force, "force"))


def ramp(force, duration: float, start: float = 0.0, hold: float = float("inf")) -> Ramp:
    """A force ramping linearly to ``force`` (3,) N over ``duration`` s, starting at ``start`` s.

    The full force is then held for ``hold`` s (default: for ever) and removed.
    """
    if not np.isfinite(duration) or duration < 0:
        raise ValueError(f"ramp duration must be a finite number >= 0 s, got {duration}")
    if not np.isfinite(start) or start < 0:
        raise ValueError(f"ramp start must be a finite number >= 0 s, got {start}")
    if np.isnan(hold) or hold < 0:
        raise ValueError(f"ramp hold must be >= 0 s, got {hold}")
    return Ramp(as_vector3(force, "force"), float(duration), float(start), float(hold))


def pulse(force, start: float, duration: float) -> Ramp:
    """A push: ``force`` (3,) N applied from ``start`` for ``duration`` s, zero otherwise."""
    if not np.isfinite(duration) or duration <= 0:
        raise ValueError(f"pulse duration must be a finite number > 0 s, got {duration}")
    return ramp(force, 0.0, start=start, hold=duration)


def as_profile(force) -> ForceProfile | None:
    """Normalise what :meth:`Backend.set_external_force` accepts: None, a (3,) array or a callable."""
    if force is None:
        return None
    if callable(force):
        return force
    return constant(force)
