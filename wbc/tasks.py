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

from .kinematics import KinematicsCache, Watched


_PARAMS = ("kp", "kd", "weight", "v_ref", "a_ref")


def _param(row: int, doc: str) -> property:
    def get(self) -> np.ndarray:
        return self._params[row]

    def set(self, value) -> None:
        self._params[row] = np.broadcast_to(np.asarray(value, float), (self.dim,))

    return property(get, set, doc=doc)


class Task:
    """Base class. Subclasses set ``dim`` and implement the three ``compute_*`` methods.

    ``kp``, ``kd``, ``weight``, ``v_ref`` and ``a_ref`` are (dim,) arrays; assigning one
    writes into it (``task.kp = 10`` and ``task.kp[:2] = 0`` both work). A
    :class:`~wbc.qp.TaskSpaceQP` moves them into its stacked parameter arrays so that it
    reads every task's parameters in one operation.
    """

    dim: int = 0
    active = Watched()

    def __init__(self, name: str, kp: float | np.ndarray, kd: float | np.ndarray,
                 weight: float | np.ndarray = 1.0) -> None:
        self.name = name
        self._params = np.zeros((len(_PARAMS), self.dim))
        self._owner = None
        self.kp, self.kd, self.weight = kp, kd, weight
        self.active = True

    kp = _param(0, "(dim,) position gains.")
    kd = _param(1, "(dim,) velocity gains.")
    weight = _param(2, "(dim,) cost weights.")
    v_ref = _param(3, "(dim,) reference velocity.")
    a_ref = _param(4, "(dim,) reference (feed-forward) acceleration.")

    def _bind(self, storage: np.ndarray, owner) -> None:
        """Keep the parameters in ``storage`` (5, dim), a view owned by ``owner`` (a QP)."""
        if self._owner is not None and self._owner is not owner:
            raise ValueError(f"task {self.name!r} already belongs to another TaskSpaceQP")
        storage[:] = self._params
        self._params = storage
        self._owner = owner

    # --- batched assembly (TaskSpaceQP): where the Jacobian and drift rows come from
    def terms_source(self) -> tuple | None:
        """How the QP gets ``J`` and ``Jdot v`` without calling this task each tick.

        ``("frame", frame_name, rows)``: rows (of the 6 LWA rows, linear then angular) of
        the frame's stacked terms; ``("com", axes)``: rows of the COM Jacobian and drift;
        ``("constant",)``: ``compute_jacobian`` is constant and the drift is zero; ``None``
        (default): ``compute_jacobian`` and ``compute_drift`` are called every tick.
        """
        return None

    def rotation_frame(self) -> str | None:
        """Frame whose world rotation :meth:`error_into` reads from the QP's frame set."""
        return None

    def error_into(self, cache: KinematicsCache, out: np.ndarray, frames=None, k: int = -1, kr: int = -1) -> None:
        """Write :meth:`compute_error` into ``out`` (dim,); ``frames`` (a
        :class:`~wbc.kinematics.FrameSet`) holds this task's frame at ``k`` and its
        rotation at ``kr`` when :meth:`terms_source` / :meth:`rotation_frame` name them."""
        out[:] = self.compute_error(cache)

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
        params = self._params
        if vel is not None:
            params[3] = vel  # (v_ref)
        if acc is not None:
            params[4] = acc  # (a_ref)
        if pos is not None:
            self._set_position(pos)

    def _set_position(self, pos) -> None:
        raise NotImplementedError


def _axes(axes: Sequence[int]) -> tuple[np.ndarray, slice | np.ndarray]:
    """Axes as an index array and as the cheapest index (a slice when they are 0, 1, 2)."""
    axes = np.asarray(axes, dtype=int)
    if axes.ndim != 1 or axes.size == 0 or np.any((axes < 0) | (axes > 2)) or len(set(axes.tolist())) != axes.size:
        raise ValueError(f"axes must be distinct values in 0, 1, 2, got {axes.tolist()}")
    return axes, (slice(None) if axes.tolist() == [0, 1, 2] else axes)


class ComTask(Task):
    """Centre-of-mass position (3) in the world frame (optionally a subset of its axes)."""

    def __init__(self, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str = "com") -> None:
        self.axes, self._ax = _axes(axes)
        self.dim = len(self.axes)
        super().__init__(name, kp, kd, weight)
        self.target = np.zeros(self.dim)

    def _set_position(self, pos) -> None:
        if type(pos) is np.ndarray and pos.shape == (3,) and pos.dtype == np.float64:  # (the 1 kHz case)
            self.target[:] = pos[self._ax]
            return
        self.target[:] = np.asarray(pos, float)[self.axes] if np.size(pos) == 3 else pos

    def terms_source(self):
        return ("com", self.axes)

    def error_into(self, cache, out, frames=None, k=-1, kr=-1):
        np.subtract(cache.com[self._ax], self.target, out=out)

    def compute_error(self, cache):
        return cache.com[self.axes] - self.target

    def compute_jacobian(self, cache):
        return cache.com_jacobian[self.axes]

    def compute_drift(self, cache):
        return cache.com_drift[self.axes]


class _FrameTask(Task):
    def __init__(self, frame: str, kp, kd, weight, axes: Sequence[int], name: str) -> None:
        self.frame = frame
        self.axes, self._ax = _axes(axes)
        self.dim = len(self.axes)
        super().__init__(name, kp, kd, weight)
        self._fid: int | None = None

    def fid(self, cache: KinematicsCache) -> int:
        if self._fid is None:
            self._fid = cache.frame_id(self.frame)
        return self._fid


class FramePositionTask(_FrameTask):
    """World position (3) of a frame's origin (optionally a subset of its axes)."""

    def __init__(self, frame: str, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str | None = None):
        super().__init__(frame, kp, kd, weight, axes, name or f"{frame}-position")
        self.target = np.zeros(self.dim)

    def _set_position(self, pos) -> None:
        if type(pos) is np.ndarray and pos.shape == (3,) and pos.dtype == np.float64:  # (the 1 kHz case)
            self.target[:] = pos[self._ax]
            return
        self.target[:] = np.asarray(pos, float)[self.axes] if np.size(pos) == 3 else pos

    def terms_source(self):
        return ("frame", self.frame, self.axes)

    def error_into(self, cache, out, frames=None, k=-1, kr=-1):
        pos = frames.pos[k] if frames is not None and k >= 0 else cache.placement(self.fid(cache)).translation
        np.subtract(pos[self._ax], self.target, out=out)

    def compute_error(self, cache):
        return cache.placement(self.fid(cache)).translation[self.axes] - self.target

    def compute_jacobian(self, cache):
        return cache.jacobian(self.fid(cache))[self.axes]

    def compute_drift(self, cache):
        return cache.drift(self.fid(cache)).linear[self.axes]


class FrameOrientationTask(_FrameTask):
    """Orientation of a frame (3 world-axis angular rows, optionally a subset).

    Error: ``e = log3(R R_ref^T)`` (3,), the world-frame rotation vector from the reference
    to the current orientation; ``axes`` picks world rows (e.g. (0, 1): roll and pitch only).
    """

    def __init__(self, frame: str, kp, kd, weight=1.0, axes: Sequence[int] = (0, 1, 2), name: str | None = None):
        super().__init__(frame, kp, kd, weight, axes, name or f"{frame}-orientation")
        self.target = np.eye(3)

    def _set_position(self, pos) -> None:
        rot = np.asarray(pos, float)
        if rot.shape != (3, 3):
            raise ValueError(f"orientation reference must be a (3, 3) rotation, got shape {rot.shape}")
        self.target[:] = rot

    def terms_source(self):
        return ("frame", self.frame, 3 + self.axes)

    def rotation_frame(self):
        return self.frame

    def error_into(self, cache, out, frames=None, k=-1, kr=-1):
        rot = frames.rot[kr] if frames is not None and kr >= 0 else cache.placement(self.fid(cache)).rotation
        out[:] = pin.log3(rot.dot(self.target.T))[self._ax]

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

    def terms_source(self):
        return ("constant",)

    def error_into(self, cache, out, frames=None, k=-1, kr=-1):
        np.subtract(cache.q[self.iq], self.target, out=out)

    def compute_error(self, cache):
        return cache.q[self.iq] - self.target

    def compute_jacobian(self, cache):
        return self._jac

    def compute_drift(self, cache):
        return np.zeros(self.dim)
