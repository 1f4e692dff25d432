"""Safeguards of online S2S learning: what keeps adaptation from making walking worse than H-LIP.

The paper's adaptive laws (projection algorithm on ``x+ = A x + B u + C``) assume every
sample is a clean step of the same linear S2S map. On a plant that is not the model, some
are not (a slipping stance foot, a touchdown long before or after the expected time, a step
during which the QP failed), and nothing bounds where the estimate may wander. Four
standard robust-adaptive-control pieces, each with a unit test reproducing the failure it
prevents (``tests/test_planners_safeguards.py``):

1. **Parameter projection** (:meth:`Safeguards.projector`): after every update each entry of
   ``Theta`` is projected back into a box around the H-LIP initial estimate: ``A`` and ``B``
   entries within ``theta_rel`` of their nominal size, the offsets ``C`` within
   ``c_bound`` (m, m/s), the output-model entries ``D``, ``E``, ``F`` within ``d_bound``,
   ``e_range`` and ``f_bound``. Without it a persistent bias (e.g. lateral creep of the
   stance foot) drives the learned offset without bound (the "learned lateral offset
   drifts" failure on an independent Cassie model).
2. **Robust gain check** (:meth:`Safeguards.gain_is_robust`): an update is refused when the
   feedback gain ``K`` it yields does not also stabilise the nominal H-LIP
   (spectral radius of ``A_H + B_H K`` above ``rho_max``): the plant walks with H-LIP's
   gain, so a learned model whose gain would not walk the model itself is not trusted (a
   learned ``B`` shrunk by a few bad samples gives a deadbeat gain that overcorrects).
3. **Frozen learning on abnormal steps** (:meth:`Safeguards.step_is_clean`, used by the
   walking controller): no update from a step with QP failures, a stance-foot slip more than
   ``max_slip`` m beyond the plant's usual creep (the median of the last steps' stance
   displacement), or a touchdown more than ``max_timing_error`` x T away from the expected
   impact time (including a step the clock ended at ``tau = 1`` without contact). Those
   samples are not the S2S map, and one of them moves ``Theta`` as much as ten clean ones.
   A steady creep is not frozen: it is part of the plant's S2S map (on a randomized plant
   with floor friction 0.5-0.7 the stance sole moves 2-3 cm every step when stepping in
   place or sideways; an absolute 2 cm threshold froze a third of the steps and left a
   0.23 m/s error on the sideways plateau).
4. **H-LIP fallback** (``fallback``): when the learned controller's step lies outside the
   step limits (infeasible: it would be clipped) and the H-LIP step for the same state is
   feasible, the H-LIP step is taken.
5. **Warm-up** (``warmup_steps``): no learning from the first steps after the launch from
   rest: the transient from standing is not the periodic S2S map (prediction errors of
   0.3-0.8 m/s in the first three steps on a randomized plant, against ~0.1-0.2 later);
   learned from, it threw both adaptive laws off the orbit on plant 4 (fall at 5.2 s, while
   H-LIP settled by 3.5 s).
6. **Bounded prediction error** (``error_clip``): each component of the prediction error is
   clipped before the update (``(0.1 m, 0.6 m/s)``, about twice the 95th percentile of the
   H-LIP prediction errors of normal steps on randomized plants, 0.02-0.07 m and
   0.2-0.38 m/s), so one odd sample moves ``Theta`` by a bounded amount.

``Safeguards.off()`` gives the paper's plain laws (``--safeguards off`` on walk.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import _validation as check


@dataclass(frozen=True)
class Safeguards:
    """Safeguards of the adaptive stepping controllers (see the module docstring).

    Attributes:
        enabled: False: the paper's plain adaptive laws (every field below ignored).
        theta_rel: half-width of the box of each ``A``/``B`` entry, relative to its nominal
            magnitude (``0.5``: within 50 %).
        theta_abs: absolute floor of that half-width (for entries whose nominal is ~0).
        c_bound: ``(p, v)`` bounds of the offset ``C`` (m, m/s).
        d_bound: bound of the output model's ``D`` entries (state-to-step gains, m/m, s).
        e_range: range of the output model's ``E`` (actual per commanded step).
        f_bound: bound of the output model's ``F`` (m).
        rho_max: largest spectral radius of the nominal H-LIP closed loop ``A_H + B_H K``
            under a learned gain ``K``.
        max_slip: largest horizontal stance-foot displacement over a step beyond the median
            of the recent steps' (the usual creep) for learning, m.
        max_timing_error: largest ``|t_impact - expected| / T`` for learning.
        freeze_on_qp_failure: no learning from a step during which a QP failed.
        fallback: take the H-LIP step when the learned one is infeasible and H-LIP's is not.
        warmup_steps: touchdowns after the launch not learned from.
        error_clip: ``(p, v)`` bounds of the prediction error entering an update (m, m/s;
            the output-tracking step error shares ``p``).
    """

    enabled: bool = True
    theta_rel: float = 0.5
    theta_abs: float = 0.05
    c_bound: tuple[float, float] = (0.25, 1.0)
    d_bound: float = 0.5
    e_range: tuple[float, float] = (0.5, 1.5)
    f_bound: float = 0.1
    rho_max: float = 0.95
    max_slip: float = 0.02
    max_timing_error: float = 0.25
    freeze_on_qp_failure: bool = True
    fallback: bool = True
    warmup_steps: int = 4
    error_clip: tuple[float, float] = (0.1, 0.6)

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ValueError(f"enabled must be True or False, got {self.enabled!r}")
        check.positive(self.theta_rel, "theta_rel")
        check.nonnegative(self.theta_abs, "theta_abs")
        for v in self.c_bound:
            check.positive(v, "c_bound")
        check.positive(self.d_bound, "d_bound")
        check.positive(self.f_bound, "f_bound")
        lo, hi = (check.finite(v, "e_range") for v in self.e_range)
        if not 0 < lo < 1 < hi:
            raise ValueError(f"e_range must be (low, high) with 0 < low < 1 < high, got {self.e_range!r}")
        check.positive(self.rho_max, "rho_max")
        check.positive(self.max_slip, "max_slip")
        check.positive(self.max_timing_error, "max_timing_error")
        if isinstance(self.warmup_steps, bool) or not isinstance(self.warmup_steps, (int, np.integer)) \
                or self.warmup_steps < 0:
            raise ValueError(f"warmup_steps must be an integer >= 0, got {self.warmup_steps!r}")
        for v in self.error_clip:
            check.positive(v, "error_clip")

    def error_bounds(self, with_output: bool) -> np.ndarray | None:
        """Per-component prediction-error clip ``(2,)`` or ``(3,)`` (None when disabled)."""
        if not self.enabled:
            return None
        p, v = self.error_clip
        return np.array([p, v, p] if with_output else [p, v])

    @classmethod
    def off(cls) -> "Safeguards":
        """The paper's plain adaptive laws."""
        return cls(enabled=False)

    # ------------------------------------------------------------------ 1. projection
    def bounds(self, theta0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (N, m) box of ``Theta`` around the initial estimate ``theta0`` (4, 2) or (4, 3).

        Rows of ``Theta``: ``[x_p, x_v, u, 1]``; columns: ``[p+, v+]`` (and the actual step ``y``).
        """
        theta0 = np.asarray(theta0, dtype=float)
        half = self.theta_rel * np.abs(theta0) + self.theta_abs
        lo, hi = theta0 - half, theta0 + half
        lo[3, 0], hi[3, 0] = -self.c_bound[0], self.c_bound[0]
        lo[3, 1], hi[3, 1] = -self.c_bound[1], self.c_bound[1]
        if theta0.shape[1] == 3:  # output model y = D x + E u + F
            lo[:2, 2], hi[:2, 2] = -self.d_bound, self.d_bound
            lo[2, 2], hi[2, 2] = self.e_range
            lo[3, 2], hi[3, 2] = -self.f_bound, self.f_bound
        return lo, hi

    def projector(self, theta0: np.ndarray) -> Callable[[np.ndarray], np.ndarray] | None:
        """``Theta -> Theta`` projected onto :meth:`bounds` (None when disabled)."""
        if not self.enabled:
            return None
        lo, hi = self.bounds(theta0)
        return lambda theta: np.clip(theta, lo, hi)

    # ------------------------------------------------------------------ 2. robust gain
    def gain_is_robust(self, A_nominal: np.ndarray, B_nominal: np.ndarray, K: np.ndarray) -> bool:
        """Whether ``K (2,)`` keeps the nominal S2S closed loop ``A + B K`` within ``rho_max``."""
        if not self.enabled:
            return True
        closed = np.asarray(A_nominal, dtype=float) + np.outer(B_nominal, K)
        if closed.shape == (2, 2):  # every touchdown validates a gain: closed form, no LAPACK call
            return bool(spectral_radius_2x2(closed) <= self.rho_max)
        return bool(np.max(np.abs(np.linalg.eigvals(closed))) <= self.rho_max)

    # ------------------------------------------------------------------ 3. clean steps
    def step_is_clean(self, qp_failures: int, slip: float, timing_error: float,
                      step_index: int | None = None) -> tuple[bool, str]:
        """Whether a step may be learned from, and why not.

        Args:
            qp_failures: QP failures during the step.
            slip: horizontal displacement of the stance foot over the step beyond the plant's
                usual creep (the median of the last steps' displacements), m.
            timing_error: ``|t_impact - expected| / T`` (``inf`` for a step ended by the clock).
            step_index: touchdowns since the launch, this one included (None: not counted).
        """
        if not self.enabled:
            return True, ""
        if step_index is not None and step_index <= self.warmup_steps:
            return False, "warmup"
        if self.freeze_on_qp_failure and qp_failures > 0:
            return False, "qp_failure"
        if slip > self.max_slip:
            return False, "slip"
        if timing_error > self.max_timing_error:
            return False, "timing"
        return True, ""


def spectral_radius_2x2(M: np.ndarray) -> float:
    """``max |eig(M)|`` of a real (2, 2) matrix, from its trace and determinant (plain floats:
    about 1 us where ``np.linalg.eigvals`` costs 10-30 us). NaN entries give NaN."""
    a, b, c, d = M.reshape(4).tolist()
    half = 0.5 * (a + d)
    det = a * d - b * c
    disc = half * half - det
    if disc >= 0.0:  # real eigenvalues half +- sqrt(disc)
        return abs(half) + disc ** 0.5
    if disc < 0.0:   # complex pair, |lambda|^2 = det
        return det ** 0.5
    return float("nan")
