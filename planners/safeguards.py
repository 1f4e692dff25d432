"""Safeguards of online S2S learning: what keeps adaptation from making walking worse.

Placeholder while the failures are measured (see README, "Robustness to model error").
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Safeguards:
    """Safeguards of the adaptive stepping controllers (``enabled=False``: the paper's plain laws)."""

    enabled: bool = True

    @classmethod
    def off(cls) -> "Safeguards":
        return cls(enabled=False)
