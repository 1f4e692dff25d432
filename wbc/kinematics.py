"""One Pinocchio pass per control tick, shared by every task and constraint."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class KinematicsCache:
    """Dynamics and kinematics terms of one state ``(q, v)``.

    After :meth:`update`: ``M`` (nv, nv) joint-space inertia (armature included, symmetric),
    ``h`` (nv,) Coriolis, centrifugal and gravity terms, joint Jacobians, frame placements,
    frame velocities, and frame/COM accelerations at zero joint acceleration (the drift
    terms ``Jdot v``), all from one ``computeAllTerms`` call.
    """

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self.M = np.zeros((model.nv, model.nv))
        self.h = np.zeros(model.nv)
        self.q = pin.neutral(model)
        self.v = np.zeros(model.nv)
        self._lower = np.tril_indices(model.nv, -1)

    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Compute every term at ``q`` (nq,), ``v`` (nv,)."""
        m, d = self.model, self.data
        self.q[:] = q
        self.v[:] = v
        pin.computeAllTerms(m, d, q, v)  # leaves data.a = classical acc. at zero vdot
        pin.updateFramePlacements(m, d)
        pin.centerOfMass(m, d, pin.KinematicLevel.ACCELERATION, False)
        self.M[:] = d.M  # Pinocchio fills the upper triangle
        self.M[self._lower] = self.M.T[self._lower]
        self.h[:] = d.nle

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
