"""Holonomic constraints of the task-space QP: kinematic loops and locked (rigid) joints.

Each constraint ``c(q) = 0`` (k rows) enters the QP as an equality at acceleration level,
with Baumgarte drift stabilisation, and brings k constraint forces ``lambda``:

    J_c vdot + Jdot_c v = -Kp c(q) - Kd J_c v,     (M vdot + h = ... + J_c^T lambda)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .kinematics import KinematicsCache, Watched


class HolonomicConstraint:
    """Base class: ``dim`` rows, ``compute_error``, ``compute_jacobian``, ``compute_drift``."""

    dim: int = 0
    kp, kd = Watched(), Watched()

    def __init__(self, name: str, kp: float, kd: float) -> None:
        self.name, self.kp, self.kd = name, kp, kd

    def compute_error(self, cache: KinematicsCache) -> np.ndarray:
        raise NotImplementedError

    def compute_jacobian(self, cache: KinematicsCache) -> np.ndarray:
        raise NotImplementedError

    def compute_drift(self, cache: KinematicsCache) -> np.ndarray:
        raise NotImplementedError

    def desired_acceleration(self, cache: KinematicsCache, jac: np.ndarray) -> np.ndarray:
        return -self.kp * self.compute_error(cache) - self.kd * (jac @ cache.v)


class LoopClosure(HolonomicConstraint):
    """Point-to-point loop closure: frame ``frame_a`` and frame ``frame_b`` coincide.

    The 3-D gap is expressed in ``frame_a``'s axes and projected on the ``basis`` (k, 3)
    of the directions the loop actually constrains: a planar loop constrains only 2 of
    the 3 (its third row is identically zero and would make the QP degenerate).
    Use :meth:`with_basis_from` to find the basis numerically.
    """

    def __init__(self, name: str, frame_a: str, frame_b: str, kp: float = 400.0, kd: float = 40.0,
                 basis: np.ndarray | None = None) -> None:
        super().__init__(name, kp, kd)
        self.frame_a, self.frame_b = frame_a, frame_b
        self.basis = np.eye(3) if basis is None else np.asarray(basis, float)
        self.dim = self.basis.shape[0]
        self._ids: tuple[int, int] | None = None

    def ids(self, cache: KinematicsCache) -> tuple[int, int]:
        if self._ids is None:
            self._ids = (cache.frame_id(self.frame_a), cache.frame_id(self.frame_b))
        return self._ids

    def _proj(self, cache: KinematicsCache) -> np.ndarray:
        return self.basis @ cache.placement(self.ids(cache)[0]).rotation.T

    def compute_error(self, cache):
        a, b = self.ids(cache)
        return self._proj(cache) @ (cache.placement(a).translation - cache.placement(b).translation)

    def compute_jacobian(self, cache):
        a, b = self.ids(cache)
        return self._proj(cache) @ (cache.jacobian(a)[:3] - cache.jacobian(b)[:3])

    def compute_drift(self, cache):
        a, b = self.ids(cache)
        return self._proj(cache) @ (cache.drift(a).linear - cache.drift(b).linear)

    def with_basis_from(self, cache: KinematicsCache, tol: float = 1e-6) -> "LoopClosure":
        """Keep only the directions with a non-vanishing Jacobian at the cache's state."""
        self.basis = np.eye(3)
        jac = self.compute_jacobian(cache)
        u, s, _ = np.linalg.svd(jac)
        self.basis = u[:, s > tol * max(s.max(), 1.0)].T
        self.dim = self.basis.shape[0]
        return self

    def padded_basis(self) -> np.ndarray:
        """(3, 3) basis with zero rows below its ``dim`` rows (for the QP's batched assembly)."""
        if self.basis.shape != (self.dim, 3) or not 1 <= self.dim <= 3:
            raise ValueError(f"loop {self.name!r}: basis must be (dim, 3) with 1 <= dim <= 3, got {self.basis.shape}")
        out = np.zeros((3, 3))
        out[:self.dim] = self.basis
        return out


class JointLock(HolonomicConstraint):
    """Joints held rigid (e.g. stiff springs in the controller's model): ``vdot_j = -Kd v_j``.

    No position term: the measured deflection is real and is kept. The QP eliminates these
    rows exactly (``vdot_j`` is known, and ``lambda_j`` is the joint's dynamics row).
    """

    def __init__(self, model: pin.Model, joints: Sequence[str], kd: float = 0.0, name: str = "locked-joints"):
        super().__init__(name, 0.0, kd)
        self.joints = list(joints)
        self.dim = len(joints)
        self._jac = np.zeros((self.dim, model.nv))
        iv = []
        for k, j in enumerate(joints):
            jid = model.getJointId(j)
            if jid >= model.njoints:
                raise KeyError(f"joint lock: unknown joint {j!r}")
            if model.joints[jid].nv != 1:
                raise ValueError(f"joint lock: joint {j!r} has {model.joints[jid].nv} DOF, only 1-DOF joints can be locked")
            iv.append(model.joints[jid].idx_v)
            self._jac[k, iv[-1]] = 1.0
        if len(set(iv)) != len(iv):
            raise ValueError(f"joint lock: joints listed twice in {self.joints}")
        self.iv = np.array(iv, dtype=int)

    def compute_error(self, cache):
        return np.zeros(self.dim)

    def compute_jacobian(self, cache):
        return self._jac

    def compute_drift(self, cache):
        return np.zeros(self.dim)


class JointServo(HolonomicConstraint):
    """Joints whose accelerations are prescribed: ``vdot_j = -Kp (q_j - q_ref) - Kd v_j``.

    A generic constraint row block (``J = S_j`` (k, nv), no drift) with a force ``lambda_j``
    (k,) that enters the dynamics as ``S_j^T lambda_j``: whatever generalised force the model
    needs to move the joints so. Unlike :class:`JointLock` the joints may be actuated (the
    QP's own torque on them is then held at zero by the caller: ``lambda_j`` stands for it).
    ``q_ref`` (k,) is read every tick (write into it).
    """

    def __init__(self, model: pin.Model, iq: Sequence[int], iv: Sequence[int], q_ref: np.ndarray,
                 kp: float = 0.0, kd: float = 0.0, name: str = "joint-servo"):
        super().__init__(name, kp, kd)
        self.iq, self.iv = np.asarray(iq, dtype=int), np.asarray(iv, dtype=int)
        self.dim = len(self.iv)
        if self.dim == 0 or len(self.iq) != self.dim or np.shape(q_ref) != (self.dim,):
            raise ValueError(f"joint servo {name!r}: iq, iv and q_ref must have one entry per joint")
        self.q_ref = q_ref
        self._jac = np.zeros((self.dim, model.nv))
        self._jac[np.arange(self.dim), self.iv] = 1.0

    def compute_error(self, cache):
        return cache.q[self.iq] - self.q_ref

    def compute_jacobian(self, cache):
        return self._jac

    def compute_drift(self, cache):
        return np.zeros(self.dim)
