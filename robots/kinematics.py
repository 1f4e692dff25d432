"""Closed-loop kinematics helpers on a Pinocchio model (setup time, not the 1 kHz path): frame
positions, Gauss-Newton on a residual, and the standing pose (loops closed, feet on the floor)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from .description import RobotDescription

log = logging.getLogger(__name__)


def frame_position(model: pin.Model, data: pin.Data, frame: str) -> np.ndarray:
    """World position (3,) of ``frame`` (call after ``framesForwardKinematics``)."""
    return data.oMf[model.getFrameId(frame)].translation.copy()


def solve_least_squares(
    model: pin.Model,
    q0: np.ndarray,
    residual: Callable[[np.ndarray], np.ndarray],
    free_dofs: Sequence[int],
    jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
    tol: float = 1e-12,
    max_iter: int = 100,
    max_step: float = 0.1,
) -> tuple[np.ndarray, float]:
    """Gauss-Newton on ``residual(q)`` over the velocity coordinates ``free_dofs``.

    ``jacobian(q)`` returns d residual / d v (m, nv); without it, finite differences are used
    (this runs at setup, a few hundred evaluations).

    Returns:
        The configuration (nq,) and the final residual norm.
    """
    q = q0.copy()
    free = np.asarray(free_dofs, dtype=int)
    eps = 1e-7
    r = residual(q)
    for _ in range(max_iter):
        if r @ r < tol * tol:
            break
        if jacobian is not None:
            jac = jacobian(q)[:, free]
        else:
            jac = np.zeros((r.size, free.size))
            for k, i in enumerate(free):
                dv = np.zeros(model.nv)
                dv[i] = eps
                jac[:, k] = (residual(pin.integrate(model, q, dv)) - r) / eps
        step = -np.linalg.lstsq(jac, r, rcond=1e-8)[0]  # drop structurally zero directions
        step *= min(1.0, max_step / (np.abs(step).max() + 1e-300))  # stay on the same branch
        # backtracking keeps the iteration monotone far from the solution
        alpha = 1.0
        while alpha > 1e-4:
            dv = np.zeros(model.nv)
            dv[free] = alpha * step
            q_new = pin.integrate(model, q, dv)
            r_new = residual(q_new)
            if r_new @ r_new < r @ r:
                q, r = q_new, r_new
                break
            alpha *= 0.5
        else:
            break
    return q, float(np.linalg.norm(r))


def solve_standing(model: pin.Model, desc: RobotDescription, free_joints: list[str], q0: np.ndarray,
                   loops_residual, loops_jacobian) -> tuple[np.ndarray, float]:
    """Standing pose: loops closed and every contact point on the floor (z = 0).

    Moves the base height, the passive joints and ``free_joints``; everything else stays at q0.
    """
    data = model.createData()
    free = [2] + [int(model.joints[model.getJointId(j)].idx_v) for j in free_joints]

    def residual(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        feet = [frame_position(model, data, c.name)[2] for c in desc.contacts]
        return np.concatenate([loops_residual(q), feet])

    def jacobian(q: np.ndarray) -> np.ndarray:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        feet = [pin.getFrameJacobian(model, data, model.getFrameId(c.name), pin.LOCAL_WORLD_ALIGNED)[2]
                for c in desc.contacts]
        return np.vstack([loops_jacobian(q), np.array(feet)])

    return solve_least_squares(model, q0, residual, free, jacobian)
