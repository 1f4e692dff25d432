"""The stance leg of a biped."""

from __future__ import annotations

from enum import Enum


class Stance(str, Enum):
    """Stance leg. ``Stance("left")`` and ``Stance.LEFT`` are the same member.

    The lateral axis y points to the robot's left, so during left stance the swing
    (right) foot is placed to the right: the lateral step has sign ``lateral_sign = -1``.
    """

    LEFT = "left"
    RIGHT = "right"

    @property
    def other(self) -> "Stance":
        """The other leg."""
        return Stance.RIGHT if self is Stance.LEFT else Stance.LEFT

    @property
    def lateral_sign(self) -> float:
        """Sign of a lateral step (new stance foot y - old stance foot y) taken from this stance."""
        return -1.0 if self is Stance.LEFT else 1.0

    @classmethod
    def parse(cls, value: "Stance | str") -> "Stance":
        """Return the member for ``value`` ("left"/"right", any case, or a member)."""
        if isinstance(value, Stance):
            return value
        if isinstance(value, str):
            try:
                return cls(value.lower())
            except ValueError:
                pass
        raise ValueError(f"stance must be one of {[s.value for s in cls]}, got {value!r}")
