"""The controller's passive loop joints a user plant does not measure, estimated every tick.

A user plant (``docs/user-plant.md``) may leave controller joints unmapped when they are
passive joints of loop closures (Cassie's achilles and plantar rod joints). The
:class:`LoopEstimator` computes them from the controller model's own loops, given every
other joint, with a warm-started Gauss-Newton step per tick. Engine-independent.
"""

from __future__ import annotations

import collections
import time

import numpy as np
import pinocchio as pin

__all__ = ["LoopEstimator"]


class LoopEstimator:
    """Per-tick estimate of the controller's passive loop joints the plant does not measure.

    Warm-started from the previous tick (extrapolated with its velocity), then at most
    ``max_iter`` Gauss-Newton steps on the controller model's loop residual, restricted to the
    estimated joints' columns of the loop Jacobian. Their rates solve
    ``J_p qdot_p = -J_rest qdot_rest`` (least squares).

    Args:
        robot: the controller's :class:`robots.RobotModel`.
        joints: names of the 1-DOF joints to estimate (each on at least one loop).
        max_iter: at most this many Gauss-Newton steps per call.
        step_tol: no further step once the last one is below this, rad (at 1 kHz one step
            usually is: the extrapolated warm start is within ~1e-6 rad).

    Attributes:
        last_residual: loop residual norm (m) at the extrapolated warm start of the last call
            (before its Gauss-Newton step; the residual after it is about its square).
    """

    def __init__(self, robot, joints: list[str], max_iter: int = 2, step_tol: float = 1e-6) -> None:
        self.model = robot.model
        self.data = self.model.createData()
        self.joints = list(joints)
        self.max_iter = int(max_iter)
        self.step_tol = float(step_tol)
        for j in self.joints:
            jm = self.model.joints[self.model.getJointId(j)]
            if jm.nq != 1 or jm.nv != 1:
                raise ValueError(f"passive joint {j!r} has {jm.nq} position coordinates: only 1-DOF joints can be "
                                 f"estimated")
        self.iq = np.array([robot.joint_q_index(j) for j in self.joints], dtype=int)
        self.iv = np.array([robot.joint_v_index(j) for j in self.joints], dtype=int)
        jac = robot.loop_jacobian(robot.q_stand)
        loops = []
        for k, lc in enumerate(robot.loops):
            if self.iv.size and np.abs(jac[3 * k:3 * k + 3][:, self.iv]).max() > 1e-9:
                loops.append(lc)
        self.loops = loops
        self._frames = [(self.model.getFrameId(f"{lc.name}-a"), self.model.getFrameId(f"{lc.name}-b")) for lc in loops]
        if self.iv.size:
            rows = np.concatenate([np.arange(3 * k, 3 * k + 3) for k, lc in enumerate(robot.loops) if lc in loops])
            jp = jac[rows][:, self.iv] if rows.size else np.zeros((0, self.iv.size))
            off_loop = [j for j, col in zip(self.joints, jp.T) if not np.any(np.abs(col) > 1e-9)]
            if off_loop:
                raise ValueError(f"joint(s) {off_loop} are on no loop closure: they cannot be estimated, map them")
            sv = np.linalg.svd(jp, compute_uv=False)
            if sv.size < self.iv.size or sv[-1] < 1e-6:
                raise ValueError(f"the loops do not determine the unmapped joints {self.joints} (loop Jacobian rank "
                                 f"{int(np.sum(sv > 1e-6))} < {self.iv.size}): map some of them")
        self.qp = robot.q_stand[self.iq].copy()
        self.vp = np.zeros(self.iv.size)
        self.last_residual = 0.0
        self._r = np.zeros(3 * len(self._frames))
        self._jac = np.zeros((3 * len(self._frames), self.model.nv))
        self._times: collections.deque = collections.deque(maxlen=20000)
        self._residuals: collections.deque = collections.deque(maxlen=20000)

    def reset(self, q: np.ndarray) -> None:
        """Warm start (nq,) from a configuration's passive values (velocity 0)."""
        self.qp = q[self.iq].copy()
        self.vp = np.zeros(self.iv.size)

    def _residual_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        lwa = pin.LOCAL_WORLD_ALIGNED
        r, jac = self._r, self._jac
        for k, (a, b) in enumerate(self._frames):
            r[3 * k:3 * k + 3] = d.oMf[a].translation - d.oMf[b].translation
            jac[3 * k:3 * k + 3] = pin.getFrameJacobian(m, d, a, lwa)[:3] - pin.getFrameJacobian(m, d, b, lwa)[:3]
        return r, jac

    def estimate(self, q: np.ndarray, v: np.ndarray, dt: float = 0.0) -> None:
        """Fill the estimated joints of q (nq,) and v (nv,) in place.

        Args:
            q, v: controller configuration and velocity with every other joint set.
            dt: time since the previous call, s (the warm start is extrapolated over it).
        """
        if not self.iv.size:
            return
        t0 = time.perf_counter()
        qp = self.qp + self.vp * dt if dt > 0.0 else self.qp.copy()
        v[self.iv] = 0.0
        for it in range(self.max_iter):
            q[self.iq] = qp
            r, jac = self._residual_jacobian(q)
            jp = jac[:, self.iv]
            rhs = np.empty((self.iv.size, 2))
            rhs[:, 0] = jp.T @ r
            rhs[:, 1] = jp.T @ (jac @ v)          # J_rest v_rest (v is 0 on the estimated joints)
            sol = np.linalg.solve(jp.T @ jp, rhs)  # one factorisation: Gauss-Newton step and rates
            qp = qp - sol[:, 0]
            if it == 0:
                self.last_residual = float(np.sqrt(r @ r))
            if np.abs(sol[:, 0]).max() < self.step_tol:
                break
        q[self.iq] = qp
        v[self.iv] = -sol[:, 1]
        self.qp, self.vp = qp, -sol[:, 1]
        self._times.append(time.perf_counter() - t0)
        self._residuals.append(self.last_residual)

    def residual(self, q: np.ndarray) -> float:
        """Norm of the residual (m) of the loops this estimator closes, at q (nq,)."""
        if not self._frames:
            return 0.0
        return float(np.linalg.norm(self._residual_jacobian(q)[0]))

    def stats(self) -> dict:
        """``calls``, ``median_us``, ``p99_us`` of :meth:`estimate` and ``max_residual_m`` (at the warm starts) so far."""
        t = np.asarray(self._times) * 1e6
        if not t.size:
            return {"calls": 0, "median_us": 0.0, "p99_us": 0.0, "max_residual_m": 0.0}
        return {"calls": int(t.size), "median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)),
                "max_residual_m": float(np.max(self._residuals))}

    def clear_stats(self) -> None:
        self._times.clear()
        self._residuals.clear()
