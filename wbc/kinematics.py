"""One Pinocchio pass per control tick, shared by every task and constraint."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: Bumped whenever a :class:`Watched` attribute changes value (task and contact activity,
#: constraint and contact gains, force bounds, friction): a QP re-reads them only then.
EPOCH = [0]
_MISSING = object()


class Watched:
    """A plain attribute whose changes bump :data:`EPOCH` (for scalars and flags)."""

    def __set_name__(self, owner, name: str) -> None:
        self.slot = "_w_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        return getattr(obj, self.slot)

    def __set__(self, obj, value) -> None:
        old = getattr(obj, self.slot, _MISSING)
        if old is _MISSING or old != value or type(old) is not type(value):
            setattr(obj, self.slot, value)
            EPOCH[0] += 1


class KinematicsCache:
    """Dynamics and kinematics terms of one state ``(q, v)``.

    After :meth:`update`: ``M`` (nv, nv) joint-space inertia (armature included, symmetric),
    ``h`` (nv,) Coriolis, centrifugal and gravity terms, joint Jacobians, frame placements,
    frame velocities, and frame/COM accelerations at zero joint acceleration (the drift
    terms ``Jdot v``), all from one ``computeAllTerms`` call. ``M`` and ``h`` are filled on
    first access (the QP reads Pinocchio's upper triangle directly); :class:`FrameSet`
    stacks the terms of many frames at once.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self._M = np.zeros((model.nv, model.nv))
        self._h = np.zeros(model.nv)
        self._stale = False
        self.q = pin.neutral(model)
        self.v = np.zeros(model.nv)
        self._lower = np.tril_indices(model.nv, -1)
        self.stamp = 0  # incremented by every update: FrameSet results are valid for one stamp
        # a free-flyer root lets every frame position be read off its LWA Jacobian (see FrameSet)
        self.free_flyer_root = (model.njoints > 1 and model.joints[1].shortname() == "JointModelFreeFlyer"
                                and model.joints[1].idx_q == 0 and model.joints[1].idx_v == 0)

    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Compute every term at ``q`` (nq,), ``v`` (nv,)."""
        m, d = self.model, self.data
        self.q[:] = q
        self.v[:] = v
        pin.computeAllTerms(m, d, q, v)  # leaves data.a = classical acc. at zero vdot
        pin.updateFramePlacements(m, d)
        pin.centerOfMass(m, d, pin.KinematicLevel.ACCELERATION, False)
        self._stale = True
        self.stamp += 1

    def _refresh(self) -> None:
        d = self.data
        self._M[:] = d.M  # Pinocchio fills the upper triangle
        self._M[self._lower] = self._M.T[self._lower]
        self._h[:] = d.nle
        self._stale = False

    @property
    def M(self) -> np.ndarray:
        """(nv, nv) symmetric joint-space inertia of the last update."""
        if self._stale:
            self._refresh()
        return self._M

    @property
    def h(self) -> np.ndarray:
        """(nv,) nonlinear effects of the last update."""
        if self._stale:
            self._refresh()
        return self._h

    @property
    def M_upper(self) -> np.ndarray:
        """Pinocchio's own (nv, nv) inertia buffer: only its upper triangle is meaningful."""
        return self.data.M

    # ------------------------------------------------------------------ structure
    def joint_support(self, joint_id: int) -> np.ndarray:
        """(nv,) bool: the v entries that move joint ``joint_id`` (its ancestors' and its own)."""
        m = self.model
        mask = np.zeros(m.nv, dtype=bool)
        for j in m.supports[joint_id]:
            if j > 0:
                mask[m.idx_vs[j]:m.idx_vs[j] + m.nvs[j]] = True
        return mask

    def frame_support(self, fid: int) -> np.ndarray:
        """(nv,) bool: the columns where the frame's Jacobian (and drift) can be nonzero."""
        return self.joint_support(self.model.frames[fid].parentJoint)

    def inertia_pattern(self) -> np.ndarray:
        """(nv, nv) bool: the entries of M that can be nonzero (joints on one root path)."""
        m = self.model
        pattern = np.zeros((m.nv, m.nv), dtype=bool)
        for j in range(1, m.njoints):
            rows = slice(m.idx_vs[j], m.idx_vs[j] + m.nvs[j])
            pattern[rows] |= self.joint_support(j)
        return pattern | pattern.T

    # ------------------------------------------------------------------ frames
    def frame_id(self, name: str) -> int:
        fid = self.model.getFrameId(name)
        if fid >= self.model.nframes:
            raise KeyError(f"model has no frame {name!r}")
        return fid

    def placement(self, fid: int) -> pin.SE3:
        return self.data.oMf[fid]

    def jacobian(self, fid: int) -> np.ndarray:
        """(6, nv) frame Jacobian, world-aligned axes at the frame origin (linear; angular)."""
        return pin.getFrameJacobian(self.model, self.data, fid, LWA)

    def velocity(self, fid: int) -> pin.Motion:
        return pin.getFrameVelocity(self.model, self.data, fid, LWA)

    def drift(self, fid: int) -> pin.Motion:
        """Classical acceleration of the frame at zero vdot: ``Jdot v`` (world-aligned)."""
        return pin.getFrameClassicalAcceleration(self.model, self.data, fid, LWA)

    # ------------------------------------------------------------------ COM
    @property
    def com(self) -> np.ndarray:
        return self.data.com[0]

    @property
    def com_velocity(self) -> np.ndarray:
        return self.data.vcom[0]

    @property
    def com_jacobian(self) -> np.ndarray:
        """(3, nv)."""
        return self.data.Jcom

    @property
    def com_drift(self) -> np.ndarray:
        """(3,) COM acceleration at zero vdot."""
        return self.data.acom[0]


class FrameSet:
    """World-aligned terms of a fixed list of frames, stacked in one preallocated array.

    After :meth:`compute` (at the cache's current state), ``JA`` (F, 6, nv + 2) holds per
    frame its LWA Jacobian (linear; angular) in columns ``:nv``, its classical
    acceleration at zero vdot (``Jdot v``) in column ``nv`` and its world position in
    column ``nv + 1`` of the three linear rows (zero in the angular rows): a row of
    ``JA_flat`` (6F, nv + 2) times ``[x; 1; 1]`` is "row of J x + drift + position".
    ``J``, ``drift`` and ``pos`` are views of it; ``rot`` (R, 3, 3) holds the world
    rotations of the ``rotations`` frames. With ``com``, three more rows of ``JA_flat``
    (from ``com_row``) hold the COM Jacobian, drift and position.

    With a free-flyer root, positions need no placement look-up: for any frame the LWA
    Jacobian's linear rows in the base's angular columns are ``-[p - p_base]x R_base``
    and its angular rows there are ``R_base``, so ``p = p_base - vee(J_lin[:, 3:6] R_base^T)``
    (exact to rounding; checked against ``oMf`` in the tests).
    """

    def __init__(self, cache: KinematicsCache, frames: Sequence[int], rotations: Sequence[int] = (),
                 com: bool = False) -> None:
        self.ids = [int(f) for f in frames]
        self.rot_ids = [int(f) for f in rotations]
        self.com = com
        nf, nr, nv = len(self.ids), len(self.rot_ids), cache.nv
        self.JA_flat = np.zeros((6 * nf + (3 if com else 0), nv + 2))
        self.JA_frames = self.JA_flat[:6 * nf]   # (6F, nv + 2): the frames only
        self.JA = self.JA_frames.reshape(nf, 6, nv + 2)
        self.com_row = 6 * nf  # with com: rows com_row.. +3 hold [J_com | COM drift | COM position]
        self.J = self.JA[:, :, :nv]
        self.drift = self.JA[:, :, nv]
        self.pos = self.JA[:, :3, nv + 1]
        self._J_out = self.JA_flat[:, :nv]
        self._drift_out = self.JA_flat[:, nv]
        self._H = np.zeros((nr, 4, 4))
        self._H_flat = self._H.reshape(4 * nr, 4)
        self.rot = self._H[:, :3, :3]
        # free-flyer position trick: X = J_lin[:, 3:6] R_base^T for every frame, then vee(-X)
        self._A = self.JA_flat[:6 * nf, 3:6]
        self._X = np.zeros((6 * nf, 3))
        self._vee_idx = np.array([[(6 * k + 2) * 3 + 1, 6 * k * 3 + 2, (6 * k + 1) * 3] for k in range(nf)],
                                 dtype=int).reshape(-1)
        self._vee = np.zeros((nf, 3))
        self._ff = cache.free_flyer_root
        self._cache = cache
        self.stamp = -1

    def index(self, fid: int) -> int:
        return self.ids.index(int(fid))

    def compute(self, cache: KinematicsCache) -> None:
        if self.stamp == cache.stamp and cache is self._cache:
            return
        m, d = cache.model, cache.data
        ids = self.ids
        if self.com:
            jac, acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
            np.concatenate([jac(m, d, i, LWA) for i in ids] + [d.Jcom], out=self._J_out)
            np.concatenate([acc(m, d, i, LWA).vector for i in ids] + [d.acom[0]], out=self._drift_out)
            self.JA_flat[self.com_row:, -1] = d.com[0]
        elif ids:
            jac, acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
            np.concatenate([jac(m, d, i, LWA) for i in ids], out=self._J_out)
            np.concatenate([acc(m, d, i, LWA).vector for i in ids], out=self._drift_out)
        if ids:
            if self._ff:
                np.matmul(self._A, self.JA[0, 3:6, 3:6].T, out=self._X)
                self._X.take(self._vee_idx, None, self._vee.reshape(-1), "clip")
                np.subtract(cache.q[:3], self._vee, out=self.pos)
            else:
                oMf = d.oMf
                np.stack([oMf[i].translation for i in ids], out=self.pos)
        if self.rot_ids:
            oMf = d.oMf
            np.concatenate([oMf[i].np for i in self.rot_ids], out=self._H_flat)
        self.stamp = cache.stamp
        self._cache = cache
