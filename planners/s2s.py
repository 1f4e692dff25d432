"""Linear step-to-step (S2S) models of one horizontal axis: orbits, gains, feedforward.

The model, per axis, with the pre-impact state ``x = [p, v]`` (COM position relative to
the stance pivot, COM velocity) and the commanded step size ``u``::

    x_{k+1} = A x_k + B u_k + C          (state)
    y_k     = D x_k + E u_k + F          (actual step realised by the robot)

For a period-2 (P2) gait there is one model per stance leg: the model of leg ``s`` maps
the pre-impact state at the end of an ``s``-stance step to the pre-impact state at the
end of the following (other-leg) step.

All functions are pure; shapes: ``A (2, 2)``, ``B, C, D, x, K (2,)``, ``E, F, u`` scalars.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg

from . import _validation as check
from .stance import Stance

_I2 = np.eye(2)

#: default bound on condition numbers above which a matrix is treated as singular
DEFAULT_COND_MAX = 1e8


@dataclass(frozen=True, eq=False)  # holds arrays: compare by identity
class S2SModel:
    """Linear S2S model ``x+ = A x + B u + C`` with actual step ``y = D x + E u + F``.

    Attributes: ``A (2, 2)``, ``B (2,)``, ``C (2,)``, ``D (2,)``, ``E`` and ``F`` floats.
    Arrays are stored read-only.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray = field(default_factory=lambda: np.zeros(2))
    D: np.ndarray = field(default_factory=lambda: np.zeros(2))
    E: float = 1.0
    F: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "A", check.frozen(check.array(self.A, (2, 2), "A")))
        for name in ("B", "C", "D"):
            object.__setattr__(self, name, check.frozen(check.array(getattr(self, name), (2,), name)))
        object.__setattr__(self, "E", check.finite(self.E, "E"))
        object.__setattr__(self, "F", check.finite(self.F, "F"))

    # --- parameter matrix Theta = [A B C; D E F]^T -------------------------------------
    @classmethod
    def from_theta(cls, theta: np.ndarray) -> "S2SModel":
        """Build from ``Theta`` of shape (4, 2) (state only) or (4, 3) (state and output).

        Row layout (regressor ``phi = [p, v, u, 1]``): ``Theta[:, :2] = [A B C]^T`` and,
        for (4, 3), ``Theta[:, 2] = [D E F]``.
        """
        theta = np.asarray(theta, dtype=float)
        if theta.shape not in ((4, 2), (4, 3)):
            raise ValueError(f"theta must have shape (4, 2) or (4, 3), got shape {theta.shape}")
        A, B, C = theta[:2, :2].T, theta[2, :2], theta[3, :2]
        if theta.shape[1] == 2:
            return cls(A, B, C)
        return cls(A, B, C, theta[:2, 2], theta[2, 2], theta[3, 2])

    def theta(self, with_output: bool = False) -> np.ndarray:
        """``Theta = [A B C]^T`` (4, 2), or ``[A B C; D E F]^T`` (4, 3) if ``with_output``."""
        th = np.zeros((4, 3 if with_output else 2))
        th[:2, :2] = self.A.T
        th[2, :2] = self.B
        th[3, :2] = self.C
        if with_output:
            th[:, 2] = [self.D[0], self.D[1], self.E, self.F]
        return th

    def next_state(self, x: np.ndarray, u: float) -> np.ndarray:
        """``A x + B u + C``, shape (2,)."""
        return self.A @ x + self.B * u + self.C

    def actual_step(self, x: np.ndarray, u: float) -> float:
        """``D x + E u + F``."""
        return float(self.D @ x + self.E * u + self.F)

    def closed_loop(self, K: np.ndarray) -> "S2SModel":
        """The model under ``u = K x + w``, with ``w`` as its input:
        ``(A + B K, B, C, D + E K, E, F)``."""
        return S2SModel(self.A + np.outer(self.B, K), self.B, self.C, self.D + self.E * K, self.E, self.F)


class P1Orbit(NamedTuple):
    """Period-1 orbit: pre-impact state ``x (2,)`` and step size ``u``."""

    x: np.ndarray
    u: float


class P2Orbit(NamedTuple):
    """Period-2 orbit: pre-impact states at the end of left/right stance, and the steps
    taken from them (``u_left`` is the step decided at the end of left stance)."""

    x_left: np.ndarray
    x_right: np.ndarray
    u_left: float
    u_right: float

    def x(self, stance: Stance | str) -> np.ndarray:
        return self.x_left if Stance.parse(stance) is Stance.LEFT else self.x_right

    def u(self, stance: Stance | str) -> float:
        return self.u_left if Stance.parse(stance) is Stance.LEFT else self.u_right


# --- controllability and gains ----------------------------------------------------------
def controllability_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``[B, A B]``, shape (2, 2)."""
    return np.column_stack((B, A @ B))


def condition_number(M: np.ndarray) -> float:
    """2-norm condition number of a square matrix (closed form for 2x2); inf if singular."""
    if M.shape != (2, 2):
        return float(np.linalg.cond(M))
    a = float(M[0, 0] ** 2 + M[0, 1] ** 2 + M[1, 0] ** 2 + M[1, 1] ** 2)
    d = abs(float(M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]))
    if not (d > 0.0 and np.isfinite(a)):
        return np.inf
    # singular values s1 >= s2: s1^2 + s2^2 = a, s1 s2 = d, so s1 / s2 = s1^2 / d
    return (a + np.sqrt(max(a * a - 4.0 * d * d, 0.0))) / (2.0 * d)


def is_controllable(A: np.ndarray, B: np.ndarray, cond_max: float = DEFAULT_COND_MAX) -> bool:
    """True if ``[B, A B]`` has condition number below ``cond_max``."""
    return bool(condition_number(controllability_matrix(A, B)) < cond_max)


def is_well_conditioned(M: np.ndarray, cond_max: float = DEFAULT_COND_MAX) -> bool:
    """True if the square matrix ``M`` has condition number below ``cond_max``."""
    return bool(condition_number(M) < cond_max)


def deadbeat_gain(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Deadbeat gain for ``u = K x`` on a controllable 2x2 pair (Ackermann's formula).

    ``K = -[0 1] [B, A B]^-1 A^2``, so that ``(A + B K)^2 = 0``. Returns shape (2,).
    Raises ValueError if ``(A, B)`` is not controllable.
    """
    A = check.array(A, (2, 2), "A")
    B = check.array(B, (2,), "B")
    ctrb = controllability_matrix(A, B)
    if not is_controllable(A, B):
        raise ValueError(f"(A, B) is not controllable: [B, AB] = {ctrb.tolist()}")
    # [0 1] [B, AB]^-1 is the second row of the inverse: [-b1, b0] / det with b = B
    det = ctrb[0, 0] * ctrb[1, 1] - ctrb[0, 1] * ctrb[1, 0]
    return -(np.array([-ctrb[1, 0], ctrb[0, 0]]) / det) @ (A @ A)


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray | None = None, R: float = 10.0) -> np.ndarray:
    """Discrete-time LQR gain for ``u = K x``: ``K = -(R + B^T P B)^-1 B^T P A``.

    ``P`` solves the discrete algebraic Riccati equation with state weight ``Q (2, 2)``
    (default identity) and input weight ``R > 0``. Returns shape (2,).
    """
    A = check.array(A, (2, 2), "A")
    B = check.array(B, (2,), "B")
    Q = np.eye(2) if Q is None else check.array(Q, (2, 2), "Q")
    R = check.positive(R, "R")
    # balancing costs 15x the solve and buys nothing for a 2x2 pair
    P = scipy.linalg.solve_discrete_are(A, B[:, None], Q, np.array([[R]]), balanced=False)
    return -(B @ P @ A) / (R + B @ P @ B)


# --- orbits -----------------------------------------------------------------------------
def p1_orbit_state(model: S2SModel, u: float) -> np.ndarray:
    """P1 fixed point ``x* = (I - A)^-1 (B u + C)`` for the step ``u``; shape (2,)."""
    return np.linalg.solve(_I2 - model.A, model.B * u + model.C)


def bias_fixed_point(model: S2SModel, K: np.ndarray, x_ref: np.ndarray, u_ref: float,
                     bias: np.ndarray) -> tuple[np.ndarray, float]:
    """Fixed point of the S2S map under a stepping controller that sees a biased state.

    With ``u = u_ref + K (x + b - x_ref)`` on ``x+ = A x + B u + C`` (the paper's E4 H-LIP
    controller with estimation bias ``b``), ``x+ = x`` gives

        x_e = (I - A - B K)^-1 (B K b - B K x_ref + B u_ref + C),   u_e = u_ref + K (x_e + b - x_ref).

    Args:
        model: the plant's S2S model (``A, B, C``).
        K: (2,) feedback gain; x_ref: (2,) the controller's target state; u_ref: its step (m).
        bias: (2,) estimation bias ``b`` on ``[p, v]``.

    Returns:
        ``(x_e (2,), u_e)``: the biased pre-impact state and step; the walked mean velocity is
        ``u_e`` over the step period.
    """
    K = check.array(K, (2,), "K")
    x_ref = check.array(x_ref, (2,), "x_ref")
    b = check.array(bias, (2,), "bias")
    u_ref = check.finite(u_ref, "u_ref")
    BK = np.outer(model.B, K)
    x_e = np.linalg.solve(_I2 - model.A - BK, BK @ b - BK @ x_ref + model.B * u_ref + model.C)
    return x_e, float(u_ref + K @ (x_e + b - x_ref))


def p2_step_sizes(v_des: float, period: float, step_width: float) -> tuple[float, float]:
    """Lateral P2 steps ``(u_left, u_right)`` with ``u_left + u_right = 2 v_des T``.

    Symmetric choice about the mean step: ``u_left = v_des T - w`` (left stance steps the
    right foot to the right), ``u_right = v_des T + w``; ``w = step_width`` is the lateral
    foot spacing when stepping in place.
    """
    mean = check.finite(v_des, "v_des") * check.positive(period, "period")
    w = check.nonnegative(step_width, "step_width")
    return mean - w, mean + w


def p2_orbit_states(
    model_left: S2SModel, model_right: S2SModel, u_left: float, u_right: float
) -> tuple[np.ndarray, np.ndarray]:
    """P2 fixed points ``(x_left, x_right)`` of leg-dependent models, each shape (2,).

    ``x_L = (I - A_R A_L)^-1 (A_R B_L u_L + B_R u_R + A_R C_L + C_R)`` and
    ``x_R = A_L x_L + B_L u_L + C_L`` (identical to the symmetric formula with L/R swapped).
    """
    mL, mR = model_left, model_right
    x_left = np.linalg.solve(
        _I2 - mR.A @ mL.A, mR.A @ (mL.B * u_left + mL.C) + mR.B * u_right + mR.C
    )
    return x_left, mL.next_state(x_left, u_left)


# --- output-tracking feedforward ---------------------------------------------------------
def split_feedforward(w: float, r: float) -> tuple[float, float]:
    """Split the feedforward ``w = k_f r + b_f``: ``(w / r, 0)`` if ``r != 0`` else ``(0, w)``."""
    return (w / r, 0.0) if r != 0.0 else (0.0, w)


def p1_output_feedforward(model: S2SModel, K: np.ndarray, r: float) -> tuple[float, float]:
    """``(k_f, b_f)`` so that ``u = K x + k_f r + b_f`` makes the equilibrium actual step ``r``.

    With ``M = (D + E K)(I - A - B K)^-1`` and ``w = k_f r + b_f`` the equilibrium step is
    ``y_e = (M B + E) w + M C + F``; solving ``y_e = r`` gives
    ``w = (M B + E)^-1 (r - F - M C)``. Raises ValueError if ``M B + E`` is zero.
    """
    m = model
    M = np.linalg.solve((_I2 - m.A - np.outer(m.B, K)).T, m.D + m.E * K)  # row vector (2,)
    gain = float(M @ m.B + m.E)
    if not np.isfinite(gain) or abs(gain) < 1e-9:
        raise ValueError(f"output feedforward undefined: M B + E = {gain!r}")
    return split_feedforward((r - m.F - float(M @ m.C)) / gain, r)


def p2_output_feedforward(
    model_left: S2SModel,
    model_right: S2SModel,
    K_left: np.ndarray,
    K_right: np.ndarray,
    r_left: float,
    r_right: float,
) -> tuple[float, float]:
    """Feedforward ``(w_left, w_right)`` for ``u_s = K_s x + w_s`` on a P2 gait, so that the
    periodic actual steps are ``r_left`` and ``r_right``.

    The closed-loop periodic states are affine in ``w = (w_L, w_R)``, so are the actual
    steps ``y_s = (D_s + E_s K_s) x_s + E_s w_s + F_s``; the 2x2 system ``y(w) = r`` is
    solved exactly. Split each with :func:`split_feedforward` to get ``k_f, b_f``.
    """
    closed_left, closed_right = model_left.closed_loop(K_left), model_right.closed_loop(K_right)

    def steps(w: np.ndarray) -> np.ndarray:
        x_left, x_right = p2_orbit_states(closed_left, closed_right, w[0], w[1])
        return np.array([closed_left.actual_step(x_left, w[0]), closed_right.actual_step(x_right, w[1])])

    y0 = steps(np.zeros(2))
    jac = np.column_stack((steps(np.array([1.0, 0.0])) - y0, steps(np.array([0.0, 1.0])) - y0))
    if not is_well_conditioned(jac):
        raise ValueError(f"P2 output feedforward undefined: step sensitivity {jac.tolist()}")
    w = np.linalg.solve(jac, np.array([r_left, r_right]) - y0)
    return float(w[0]), float(w[1])
