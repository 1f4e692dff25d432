"""Tasks of the task-space QP: each a small class with error, Jacobian and drift.

A task ``i`` with output ``y_i(q)`` (k,) contributes to the QP cost

    w_i || J_i vdot + Jdot_i v - a*_i ||^2,   a*_i = a_ref - Kp e_i - Kd (J_i v - v_ref)

where ``e_i = compute_error()`` is "current minus reference" (k,), ``J_i`` is
``compute_jacobian()`` (k, nv) and ``Jdot_i v`` is ``compute_drift()`` (k,). Gains and
weights may be scalars or (k,) arrays. Every task reads the shared
:class:`~wbc.kinematics.KinematicsCache` of the tick; none runs Pinocchio itself.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from .kinematics import KinematicsCache


class Task:
    """Base class. Subclasses set ``dim`` and implement the three ``compute_*`` methods."""

    dim: int = 0

    def __init__(self, name: str, kp: float | np.ndarray, kd: float | np.ndarray,
                 weight: float | np.ndarray = 1.0) -> None:
        self.name = name
        self.kp = np.broadcast_to(np.asarray(kp, float), (self.dim,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, float), (self.dim,)).copy()
        self.weight = np.broadcast_to(np.asarray(weight, float), (self.dim,)).copy()
        self.v_ref = np.zeros(self.dim)
        self.a_ref = np.zeros(self.dim)
        self.active = True

    def compute_error(self, cache: KinematicsCache) -> np.ndarray:
        """(dim,) current output minus its reference."""
        raise NotImplementedError

    def compute_jacobian(self, cache: KinematicsCache) -> np.ndarray:
        """(dim, nv) output Jacobian."""
        raise NotImplementedError

    def compute_drift(self, cache: KinematicsCache) -> np.ndarray:
        """(dim,) ``Jdot v``."""
        raise NotImplementedError

    def desired_acceleration(self, cache: KinematicsCache, jac: np.ndarray) -> np.ndarray:
        """(dim,) ``a* = a_ref - Kp e - Kd (J v - v_ref)``."""
        return self.a_ref - self.kp * self.compute_error(cache) - self.kd * (jac @ cache.v - self.v_ref)

    def set_reference(self, pos=None, vel=None, acc=None) -> None:
        """Set the reference trajectory point (position-like, velocity (dim,), acceleration (dim,))."""
        if vel is not None:
            self.v_ref[:] = vel
        if acc is not None:
            self.a_ref[:] = acc
        if pos is not None:
            self._set_position(pos)

    def _set_position(self, pos) -> None:
        raise NotImplementedError


class ComTask(Task):
    """Centre-of-mass position (3) in the world frame (optionally a subset of its axes)."""

    def __init__(self, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str = "com") -> None:
        self.axes = np.asarray(axes, dtype=int)
        self.dim = len(self.axes)
        super().__init__(name, kp, kd, weight)
        self.target = np.zeros(self.dim)

    def _set_position(self, pos) -> None:
        self.target[:] = np.asarray(pos, float)[self.axes] if np.size(pos) == 3 else pos

    def compute_error(self, cache):
        return cache.com[self.axes] - self.target

    def compute_jacobian(self, cache):
        return cache.com_jacobian[self.axes]

    def compute_drift(self, cache):
        return cache.com_drift[self.axes]


class FramePositionTask(Task):
    """World position (3) of a frame's origin (optionally a subset of its axes)."""

    def __init__(self, frame: str, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str | None = None):
        self.frame = frame
        self.axes = np.asarray(axes, dtype=int)
        self.dim = len(self.axes)
        super().__init__(name or f"{frame}-position", kp, kd, weight)
        self.target = np.zeros(self.dim)
        self._fid: int | None = None

    def fid(self, cache: KinematicsCache) -> int:
        if self._fid is None:
            self._fid = cache.frame_id(self.frame)
        return self._fid

    def _set_position(self, pos) -> None:
        self.target[:] = np.asarray(pos, float)[self.axes] if np.size(pos) == 3 else pos

    def compute_error(self, cache):
        return cache.placement(self.fid(cache)).translation[self.axes] - self.target

    def compute_jacobian(self, cache):
        return cache.jacobian(self.fid(cache))[self.axes]

    def compute_drift(self, cache):
        return cache.drift(self.fid(cache)).linear[self.axes]


class FrameOrientationTask(Task):
    """Orientation of a frame (3 world-axis angular rows, optionally a subset).

    Error: ``e = log3(R R_ref^T)`` (3,), the world-frame rotation vector from the reference
    to the current orientation; ``axes`` picks world rows (e.g. (0, 1): roll and pitch only).
    """

    def __init__(self, frame: str, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str | None = None):
        self.frame = frame
        self.axes = np.asarray(axes, dtype=int)
        self.dim = len(self.axes)
        super().__init__(name or f"{frame}-orientation", kp, kd, weight)
        self.target = np.eye(3)
        self._fid: int | None = None

    def fid(self, cache: KinematicsCache) -> int:
        if self._fid is None:
            self._fid = cache.frame_id(self.frame)
        return self._fid

    def _set_position(self, pos) -> None:
        rot = np.asarray(pos, float)
        if rot.shape != (3, 3):
            raise ValueError(f"orientation reference must be a (3, 3) rotation, got shape {rot.shape}")
        self.target[:] = rot

    def compute_error(self, cache):
        rot = cache.placement(self.fid(cache)).rotation
        return pin.log3(rot @ self.target.T)[self.axes]

    def compute_jacobian(self, cache):
        return cache.jacobian(self.fid(cache))[3 + self.axes]

    def compute_drift(self, cache):
        return cache.drift(self.fid(cache)).angular[self.axes]


class JointTask(Task):
    """Joint positions of a subset of 1-DOF joints (posture regularisation)."""

    def __init__(self, model: pin.Model, joints: Sequence[str], kp, kd, weight=1.0, name: str = "posture"):
        self.dim = len(joints)
        super().__init__(name, kp, kd, weight)
        ids = [model.getJointId(j) for j in joints]
        if any(i >= model.njoints for i in ids):
            bad = [j for j, i in zip(joints, ids) if i >= model.njoints]
            raise KeyError(f"posture task: unknown joints {bad}")
        self.joints = list(joints)
        self.iq = np.array([model.joints[i].idx_q for i in ids])
        self.iv = np.array([model.joints[i].idx_v for i in ids])
        self.target = np.zeros(self.dim)
        self._jac = np.zeros((self.dim, model.nv))
        self._jac[np.arange(self.dim), self.iv] = 1.0

    def _set_position(self, pos) -> None:
        self.target[:] = pos

    def compute_error(self, cache):
        return cache.q[self.iq] - self.target

    def compute_jacobian(self, cache):
        return self._jac

    def compute_drift(self, cache):
        return np.zeros(self.dim)
