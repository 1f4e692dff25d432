"""One Pinocchio pass per control tick, shared by every task and constraint."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: FrameSets of at most this many frames use per-frame Pinocchio calls (see FrameSet)
PER_FRAME_MAX = 4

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


def _placement_table(placements, n: int) -> np.ndarray | None:
    """(n, 12) read-only view of a Pinocchio SE3 vector (see :attr:`KinematicsCache.frame_table`),
    or None if its memory is not laid out as 12 contiguous doubles a placement."""
    if n == 0:
        return None
    first = placements[0].rotation
    addr = first.__array_interface__["data"][0]
    stride = 12 * first.itemsize
    ok = first.dtype == np.float64 and first.flags.f_contiguous and not first.flags.owndata
    for i in range(n):
        if not ok:
            break
        t = placements[i].translation
        r = placements[i].rotation
        ok = (r.__array_interface__["data"][0] == addr + i * stride
              and t.__array_interface__["data"][0] == addr + i * stride + 9 * first.itemsize
              and not t.flags.owndata)
    if not ok:
        return None
    table = np.lib.stride_tricks.as_strided(first.reshape(-1, order="F"), shape=(n, 12),
                                            strides=(stride, first.itemsize), writeable=False)
    for i in range(n):
        if not (np.array_equal(table[i, 9:], placements[i].translation)
                and np.array_equal(table[i, :9], placements[i].rotation.reshape(-1, order="F"))):
            return None
    return table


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
        self._dJ_stamp = -1
        self._frame_table = _MISSING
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

    @property
    def frame_table(self) -> np.ndarray | None:
        """(nframes, 12) read-only live view of every ``data.oMf[i]``: its rotation in column
        order (9) then its translation (3); None where Pinocchio's layout is not that.

        Reading ``oMf[i].translation`` through the bindings costs 2-6 us per frame; this view
        over the same memory (``std::vector<SE3>``, 96 bytes a placement, never reallocated
        for a given ``data``) costs nothing. The layout is checked against the accessors once.
        """
        if self._frame_table is _MISSING:
            self._frame_table = _placement_table(self.data.oMf, self.model.nframes)
        return self._frame_table

    def dJ(self) -> np.ndarray:
        """(6, nv) time derivative of the world-frame joint Jacobians ``data.J`` (one
        ``computeJointJacobiansTimeVariation`` per state, on first use)."""
        if self._dJ_stamp != self.stamp:
            pin.computeJointJacobiansTimeVariation(self.model, self.data, self.q, self.v)
            self._dJ_stamp = self.stamp
        return self.data.dJ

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

    def translation(self, fid: int) -> np.ndarray:
        """(3,) ``placement(fid).translation``: a live view of the same memory (read only), from
        :attr:`frame_table` where it is there (a few times cheaper than through the SE3)."""
        table = self.frame_table
        if table is None:
            return self.data.oMf[fid].translation
        return table[fid, 9:]

    def rotation(self, fid: int) -> np.ndarray:
        """(3, 3) ``placement(fid).rotation``: a live view of the same memory (read only, column
        ordered as Pinocchio's), from :attr:`frame_table` where it is there."""
        table = self.frame_table
        if table is None:
            return self.data.oMf[fid].rotation
        return table[fid, :9].reshape(3, 3).T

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

    Everything comes from the joint Jacobians the cache's one Pinocchio pass left in
    ``data.J`` (world frame, (6, nv)) and their time derivative ``data.dJ`` (one
    ``computeJointJacobiansTimeVariation`` per state), with no per-frame Pinocchio call:
    with ``X_f = [[I, -[p_f]x], [0, I]]`` (6, 6) stacked in ``X`` (6F, 6) and ``S`` (6F, nv)
    the 0/1 mask of the columns supporting each frame,

    * ``J_f = S_f * (X_f J)``: the LWA Jacobian at the frame origin ``p_f``;
    * ``[v_f; w_f] = J_f v``: the frame's linear and angular velocity;
    * ``Jdot_f v = X_f (dJ (S_f v)) + [w_f x v_f; 0]``: the classical acceleration at zero
      vdot (``d/dt (v_o + w x p) = a_o + alpha x p + w x pdot``).

    Sets of at most :data:`PER_FRAME_MAX` frames call ``getFrameJacobian`` and
    ``getFrameClassicalAcceleration`` per frame instead (cheaper for so few). Positions and
    rotations are read from :attr:`KinematicsCache.frame_table` either way.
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
        self._H = np.zeros((nr, 4, 4))
        self._H_flat = self._H.reshape(4 * nr, 4)
        self.rot = self._H[:, :3, :3]
        # X (6F, 6) = per frame [[I, -[p]x], [0, I]]; its six p entries come from the positions
        self._X = np.tile(np.eye(6), (nf, 1))
        self._X3 = self._X.reshape(nf, 6, 6)
        dst, src, sign = [], [], []
        for k in range(nf):
            # -[p]x = [[0, pz, -py], [-pz, 0, px], [py, -px, 0]]; p is column 9 + c of _pos_buf row k
            for (i, j), (sg, c) in {(0, 4): (1, 2), (0, 5): (-1, 1), (1, 3): (-1, 2), (1, 5): (1, 0),
                                    (2, 3): (1, 1), (2, 4): (-1, 0)}.items():
                dst.append((6 * k + i) * 6 + j)
                src.append(12 * k + 9 + c)
                sign.append(float(sg))
        self._X_dst, self._X_src = np.array(dst, dtype=int), np.array(src, dtype=int)
        self._X_sign, self._X_val = np.array(sign), np.zeros(len(sign))
        self._mask_f = np.zeros((nf, nv))
        for k, fid in enumerate(self.ids):
            self._mask_f[k] = cache.frame_support(fid)
        self._mask = np.repeat(self._mask_f, 6, axis=0)   # (6F, nv)
        self._S = np.zeros((nf, nv))
        self._JJ = np.zeros((12, nv))
        self._W = np.zeros((nf, 12))
        self._VA = np.zeros((nf, 6, 2))                    # per frame [v_f, w_f | drift]
        self._XJ = np.zeros((6 * nf, nv))
        # w x v_f per frame: _VA flat index of (k, row, 0) is 12 k + 2 row
        k12 = np.repeat(12 * np.arange(nf), 3)
        c = np.tile(np.arange(3), nf)
        self._cross_idx = np.concatenate([k12 + 2 * (3 + (c + 1) % 3), k12 + 2 * ((c + 2) % 3),
                                          k12 + 2 * (3 + (c + 2) % 3), k12 + 2 * ((c + 1) % 3)])
        self._c4 = np.zeros((4, 3 * nf))
        self._cross = np.zeros(3 * nf)
        self._tmp = np.zeros(3 * nf)
        # rows of the cache's frame table (positions, rotations): one take each
        self._ids_arr = np.array(self.ids, dtype=int)
        self._pos_buf = np.zeros((nf, 12))
        self._rot_arr = np.array(self.rot_ids, dtype=int)
        self._rot_buf = np.zeros((nr, 12))
        #: few frames: per-frame Pinocchio calls cost less than the stacked products (measured
        #: crossover about 4 frames: 2 calls a frame against about 15 numpy calls in all)
        self._per_frame = nf <= PER_FRAME_MAX
        self._cache = cache
        self.stamp = -1

    def index(self, fid: int) -> int:
        return self.ids.index(int(fid))

    def compute(self, cache: KinematicsCache) -> None:
        """Fill ``JA_flat`` and ``rot`` at the cache's state (once per ``cache.stamp``)."""
        if self.stamp == cache.stamp and cache is self._cache:
            return
        d = cache.data
        ids = self.ids
        nv = cache.nv
        table = cache.frame_table
        if ids and self._per_frame:
            jac, acc = pin.getFrameJacobian, pin.getFrameClassicalAcceleration
            m = cache.model
            np.concatenate([jac(m, d, i, LWA) for i in ids], out=self.JA_frames[:, :nv])
            np.concatenate([acc(m, d, i, LWA).vector for i in ids], out=self.JA_frames[:, nv])
            if table is not None:
                table.take(self._ids_arr, 0, self._pos_buf, "clip")
                self.pos[...] = self._pos_buf[:, 9:]
            else:
                oMf = d.oMf
                np.stack([oMf[i].translation for i in ids], out=self.pos)
        elif ids:
            pos = self.pos
            if table is not None:
                table.take(self._ids_arr, 0, self._pos_buf, "clip")
                pos[...] = self._pos_buf[:, 9:]
            else:
                oMf = d.oMf
                np.stack([oMf[i].translation for i in ids], out=self._pos_buf[:, 9:])
                pos[...] = self._pos_buf[:, 9:]
            X = self._X
            np.multiply(self._pos_buf.take(self._X_src), self._X_sign, out=self._X_val)
            X.reshape(-1)[self._X_dst] = self._X_val
            np.multiply(self._mask_f, cache.v, out=self._S)      # (F, nv): v on each frame's support
            np.concatenate((d.J, cache.dJ()), out=self._JJ)       # (12, nv): [J; dJ], world frame
            np.matmul(self._S, self._JJ.T, out=self._W)          # (F, 12): [J v; dJ v] of each frame's body
            np.matmul(self._X3, self._W.reshape(-1, 2, 6).transpose(0, 2, 1), out=self._VA)  # (F, 6, 2)
            np.matmul(X, self._JJ[:6], out=self._XJ)
            np.multiply(self._XJ, self._mask, out=self.JA_frames[:, :nv])
            va = self._VA.reshape(-1)
            va.take(self._cross_idx, None, self._c4.reshape(-1), "clip")  # w and v_f, rotated twice
            c4 = self._c4
            np.multiply(c4[0], c4[1], out=self._cross)
            np.multiply(c4[2], c4[3], out=self._tmp)
            self._cross -= self._tmp
            self._VA[:, :3, 1] += self._cross.reshape(-1, 3)      # + w x v_f
            self.JA[:, :, nv] = self._VA[:, :, 1]
        if self.com:
            self.JA_flat[self.com_row:, :nv] = d.Jcom
            self.JA_flat[self.com_row:, nv] = d.acom[0]
            self.JA_flat[self.com_row:, nv + 1] = d.com[0]
        if self.rot_ids:
            if table is not None:  # column-ordered rotations read row-wise are R^T
                table.take(self._rot_arr, 0, self._rot_buf, "clip")
                np.copyto(self.rot, self._rot_buf[:, :9].reshape(-1, 3, 3).transpose(0, 2, 1))
            else:
                oMf = d.oMf
                np.concatenate([oMf[i].np for i in self.rot_ids], out=self._H_flat)
        self.stamp = cache.stamp
        self._cache = cache
