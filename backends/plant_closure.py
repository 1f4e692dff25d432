"""Closing a MuJoCo plant's own loops (its equality constraints) at reset.

A reset puts the plant at a controller configuration through the map. The map fixes the
base and the actuated joints exactly; the plant's passive joints that the map measures
(springs, estimated joints) are *targets*; its unmapped joints are free. The plant's
loops must close: :class:`LoopCloser` finds the configuration on the plant's own loop
manifold nearest to the targets (weighted least squares, Gauss-Newton on the constraint
linearisation), and the velocity nearest to the target velocity in its tangent space.

Where the plant's geometry is the controller model's, the unmapped joints close the loops
and every target is met exactly. Where it differs (a rod a few mm longer, rigid loops where
the model has springs in them), the passive targets move by what the loops require.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = ["LoopCloser", "equality_rows", "weighted_step", "FREE_WEIGHT"]

_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
#: weight of a free (unmapped) dof's step relative to a target dof's: they move first
FREE_WEIGHT = 1e-6


def weighted_step(r: np.ndarray, jac: np.ndarray, e: np.ndarray, winv: np.ndarray) -> np.ndarray:
    """The step dx (n,) nearest to ``e`` (n,) in the metric diag(1 / winv) with ``r + jac dx = 0``.

    Args:
        r: (k,) constraint residual; jac: (k, n) its Jacobian over the moving coordinates.
        e: (n,) the wanted step (targets minus current; 0 for free coordinates).
        winv: (n,) inverse weights (1 for targets, 1 / FREE_WEIGHT for free coordinates).
    """
    if not r.size:
        return e.copy()
    lam = np.linalg.lstsq((jac * winv) @ jac.T, -r - jac @ e, rcond=1e-12)[0]
    return e + winv * (jac.T @ lam)


def equality_rows(m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """(residual (k,), Jacobian (k, nv)) of the active equality constraints (after ``mj_fwdPosition``)."""
    rows = np.flatnonzero(d.efc_type[:d.nefc] == _EQUALITY)
    if not rows.size:
        return np.zeros(0), np.zeros((0, m.nv))
    if mujoco.mj_isSparse(m):
        dense = np.zeros((d.nefc, m.nv))
        mujoco.mju_sparse2dense(dense, d.efc_J, d.efc_J_rownnz[:d.nefc], d.efc_J_rowadr[:d.nefc], d.efc_J_colind)
    else:
        dense = d.efc_J[:d.nefc * m.nv].reshape(d.nefc, m.nv)
    return d.efc_pos[rows].copy(), dense[rows].copy()


@dataclass
class LoopCloser:
    """Puts a plant on its loop manifold, nearest to targets for some of its dofs.

    Args:
        model, data: the plant.
        soft_dofs: (ns,) dofs of 1-DOF joints with targets (their qpos addresses ``soft_q``).
        soft_q: (ns,) qpos addresses of the same joints.
        free_dofs: (nf,) dofs that move freely to close the loops (no target).

    Every other dof (base, actuated joints, other trees) is held.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    soft_dofs: np.ndarray
    soft_q: np.ndarray
    free_dofs: np.ndarray

    def __post_init__(self) -> None:
        self.soft_dofs = np.asarray(self.soft_dofs, dtype=int)
        self.soft_q = np.asarray(self.soft_q, dtype=int)
        self.free_dofs = np.asarray(self.free_dofs, dtype=int)
        self._cols = np.concatenate([self.soft_dofs, self.free_dofs])
        self._winv = np.concatenate([np.ones(self.soft_dofs.size), np.full(self.free_dofs.size, 1.0 / FREE_WEIGHT)])
        held = np.ones(self.model.nv, dtype=bool)
        held[self._cols] = False
        self._held = np.flatnonzero(held)

    def residual(self) -> float:
        """Norm of the equality residual at ``data.qpos`` (m, rad for angular rows)."""
        mujoco.mj_fwdPosition(self.model, self.data)
        r, _ = equality_rows(self.model, self.data)
        return float(np.linalg.norm(r)) if r.size else 0.0

    def close(self, targets: np.ndarray, iters: int = 50, tol: float = 1e-12, step_tol: float = 1e-11,
              max_step: float = 0.2) -> float:
        """Move ``data.qpos`` onto the loop manifold nearest to ``targets`` (ns,); returns the residual norm."""
        m, d = self.model, self.data
        cols, winv = self._cols, self._winv
        res = 0.0
        for _ in range(iters):
            mujoco.mj_fwdPosition(m, d)
            r, jac = equality_rows(m, d)
            res = float(np.linalg.norm(r)) if r.size else 0.0
            e = np.zeros(cols.size)
            e[:self.soft_dofs.size] = targets - d.qpos[self.soft_q]
            step = weighted_step(r, jac[:, cols], e, winv)
            if res < tol and np.abs(step).max(initial=0.0) < step_tol:
                break
            step *= min(1.0, max_step / (np.abs(step).max(initial=0.0) + 1e-300))
            dq = np.zeros(m.nv)
            dq[cols] = step
            mujoco.mj_integratePos(m, d.qpos, dq, 1.0)
        return res

    def project_velocity(self, targets: np.ndarray) -> None:
        """Set ``data.qvel`` on the soft and free dofs: nearest to ``targets`` (ns,) (free: 0) with the loops' rates 0.

        Call after :meth:`close` (uses the constraint Jacobian at ``data.qpos``); held dofs keep their ``qvel``.
        """
        m, d = self.model, self.data
        mujoco.mj_fwdPosition(m, d)
        r, jac = equality_rows(m, d)
        cols, winv = self._cols, self._winv
        vt = np.zeros(cols.size)
        vt[:self.soft_dofs.size] = targets
        vt = weighted_step(jac[:, self._held] @ d.qvel[self._held], jac[:, cols], vt, winv)
        d.qvel[cols] = vt
