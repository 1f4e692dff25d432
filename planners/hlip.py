"""Hybrid linear inverted pendulum (H-LIP): step-to-step model of one horizontal axis.

Per axis the H-LIP has a single support phase (SSP, duration ``t_ssp``) with
``p'' = lam^2 p``, ``lam = sqrt(g / z0)``, and a double support phase (DSP, duration
``t_dsp``) with ``p'' = 0`` at whose end the pivot switches, ``p <- p - u``. Sampling the
state ``x = [p, v]`` just before each foot impact gives ``x+ = A^H x + B^H u``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from . import _validation as check
from .s2s import P1Orbit, P2Orbit, S2SModel, p2_step_sizes

GRAVITY = 9.81


def shifted_flow(transition: np.ndarray, x: np.ndarray, pivot_shift: float = 0.0) -> np.ndarray:
    """(2,) the LIP flow ``transition (2, 2)`` (:meth:`HLIPModel.ssp_transition`) of the state
    ``x (2,)`` about a pivot moved by ``-d`` (``d = pivot_shift``, m): ``transition (x + [d, 0])
    - [d, 0]``, written ``transition x + d [transition_00 - 1, transition_10]``; ``transition x``
    for ``d = 0`` (no validation: the 1 kHz path calls it)."""
    out = transition @ x
    if pivot_shift != 0.0:
        out[0] += pivot_shift * (transition[0, 0] - 1.0)
        out[1] += pivot_shift * transition[1, 0]
    return out


@dataclass(frozen=True)
class HLIPModel:
    """H-LIP of one horizontal axis.

    Attributes:
        z0: constant COM height (m), > 0.
        t_ssp: single support duration (s), > 0.
        t_dsp: double support duration (s), >= 0.
        g: gravity (m/s^2), > 0.
    """

    z0: float
    t_ssp: float
    t_dsp: float = 0.0
    g: float = GRAVITY

    def __post_init__(self) -> None:
        object.__setattr__(self, "z0", check.positive(self.z0, "z0"))
        object.__setattr__(self, "t_ssp", check.positive(self.t_ssp, "t_ssp"))
        object.__setattr__(self, "t_dsp", check.nonnegative(self.t_dsp, "t_dsp"))
        object.__setattr__(self, "g", check.positive(self.g, "g"))

    @property
    def lam(self) -> float:
        """``sqrt(g / z0)`` (1/s)."""
        return math.sqrt(self.g / self.z0)

    @property
    def period(self) -> float:
        """Step duration ``T = t_ssp + t_dsp`` (s)."""
        return self.t_ssp + self.t_dsp

    @cached_property
    def A(self) -> np.ndarray:
        """``A^H = [[c, c T_D + s/lam], [lam s, lam s T_D + c]]``, shape (2, 2), read-only."""
        lam, td = self.lam, self.t_dsp
        c, s = math.cosh(lam * self.t_ssp), math.sinh(lam * self.t_ssp)
        return check.frozen(np.array([[c, c * td + s / lam], [lam * s, lam * s * td + c]]))

    @cached_property
    def B(self) -> np.ndarray:
        """``B^H = [-c, -lam s]``, shape (2,), read-only."""
        lam = self.lam
        return check.frozen(np.array([-math.cosh(lam * self.t_ssp), -lam * math.sinh(lam * self.t_ssp)]))

    @cached_property
    def model(self) -> S2SModel:
        """The H-LIP as an :class:`S2SModel` (``C = 0``, commanded step = actual step)."""
        return S2SModel(self.A, self.B)

    # --- continuous phases --------------------------------------------------------------
    def ssp_transition(self, dt: float) -> np.ndarray:
        """``exp(A_S dt)`` with ``A_S = [[0, 1], [lam^2, 0]]``, shape (2, 2)."""
        lam = self.lam
        c, s = math.cosh(lam * dt), math.sinh(lam * dt)
        return np.array([[c, s / lam], [lam * s, c]])

    def predict_pre_impact(self, x: np.ndarray, t: float, t_impact: float | None = None,
                           pivot_shift: float = 0.0) -> np.ndarray:
        """Pre-impact state predicted from the state ``x (2,)`` at time ``t`` into the SSP.

        ``x^- = exp(A_S (t_impact - t)) x(t)`` with ``t_impact`` the expected impact time
        (default ``t_ssp``); for ``t >= t_impact`` (late impact) returns ``x``. With
        ``pivot_shift`` ``d`` (m), the flow about a pivot moved by ``-d``: ``p'' = lam^2 (p +
        d)``, the LIP under a steady horizontal force ``F = m g d / z0`` (see
        :meth:`planners.SteppingController.pivot_shift`): ``x^- = exp(A_S dt) (x + [d, 0]) -
        [d, 0]``.
        """
        x = check.array(x, (2,), "x")
        t = check.finite(t, "t")
        t_impact = self.t_ssp if t_impact is None else check.positive(t_impact, "t_impact")
        return shifted_flow(self.ssp_transition(max(t_impact - t, 0.0)), x, check.finite(pivot_shift, "pivot_shift"))

    # --- closed forms -------------------------------------------------------------------
    @property
    def sigma1(self) -> float:
        """P1 orbital slope ``lam coth(lam t_ssp / 2)``: P1 pre-impact states satisfy ``p = v / sigma1``."""
        return self.lam / math.tanh(self.lam * self.t_ssp / 2.0)

    @property
    def sigma2(self) -> float:
        """P2 orbital slope ``lam tanh(lam t_ssp / 2)`` (in-place P2 states satisfy ``p = v / sigma2``)."""
        return self.lam * math.tanh(self.lam * self.t_ssp / 2.0)

    def deadbeat_gain(self) -> np.ndarray:
        """H-LIP deadbeat gain ``K = [1, t_dsp + coth(lam t_ssp) / lam]``, shape (2,)."""
        lam = self.lam
        return np.array([1.0, self.t_dsp + 1.0 / (math.tanh(lam * self.t_ssp) * lam)])

    def p1_orbit(self, v_des: float) -> P1Orbit:
        """P1 orbit for the mean velocity ``v_des`` from the orbital line.

        ``u* = v_des T``, ``v* = u* / (2 / sigma1 + t_dsp)``, ``p* = v* / sigma1``.
        """
        u = check.finite(v_des, "v_des") * self.period
        v = u / (2.0 / self.sigma1 + self.t_dsp)
        return P1Orbit(np.array([v / self.sigma1, v]), u)

    def p2_orbit(self, v_des: float, step_width: float) -> P2Orbit:
        """P2 orbit for the mean velocity ``v_des`` and lateral step width, from orbital lines.

        Steps from :func:`~planners.s2s.p2_step_sizes`. The orbit is the P1 orbit of the mean
        step plus the in-place P2 orbit of the half difference ``d = (u_L - u_R) / 2``:
        ``v_L = v1 + d / (2 / sigma2 + t_dsp)``, ``p_L = v1 / sigma1 + (v_L - v1) / sigma2``,
        and the mirror image of the P2 part for the right leg.
        """
        u_left, u_right = p2_step_sizes(v_des, self.period, step_width)
        v1 = 0.5 * (u_left + u_right) / (2.0 / self.sigma1 + self.t_dsp)
        v2 = 0.5 * (u_left - u_right) / (2.0 / self.sigma2 + self.t_dsp)
        p1, p2 = v1 / self.sigma1, v2 / self.sigma2
        return P2Orbit(np.array([p1 + p2, v1 + v2]), np.array([p1 - p2, v1 - v2]), u_left, u_right)
