"""MuJoCo backend for a user-supplied plant file of the robot (see ``docs/user-plant.md``).

The controller is always built on stepwise's nominal model (``robots.load("cassie")``); the
simulated plant is the user's own MJCF, with its own names, base joint, loop topology, contact
geoms and physics settings. A :class:`backends.plant_map.PlantMap` relates the two. State and
torques cross the boundary in the controller model's conventions (:mod:`backends.base`).

What is changed in the user's file: the time step (``sim_dt``, the backend's contract with
``control_dt``), gravity when ``gravity=False`` (zeroed), the floor orientation when
``slope != 0`` (floor geoms must be planes), and the sliding friction of the floor and robot
geoms only when ``friction`` differs from :class:`SimConfig`'s default (1.0). Nothing else.

Controller joints the map leaves out must be passive joints of loop closures (e.g. the
achilles and plantar rod joints): :class:`LoopEstimator` computes them every tick from the
controller model's loops. Plant joints the map leaves out are solved from the plant's own
equality constraints when the backend is reset.

:func:`check_fit` compares plant and controller kinematics, mass, actuation and standing load;
:class:`UserPlantBackend` refuses a map that does not fit. :func:`calibrate` finds joint signs
and offsets from the plant's kinematics where body names match.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
import pinocchio as pin

from .base import Backend, FloorContact, SimConfig
from .plant_map import PlantMap, load_plant_map

log = logging.getLogger(__name__)

__all__ = ["UserPlantBackend", "LoopEstimator", "FitTolerance", "FitReport", "check_fit", "calibrate",
           "calibrate_report", "CalibrationReport"]

_JNT_FREE = int(mujoco.mjtJoint.mjJNT_FREE)
_JNT_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_JNT_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
_GEOM_PLANE, _GEOM_SPHERE = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_SPHERE)
_GEOM_CAPSULE, _GEOM_BOX = int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_BOX)
_OBJ = mujoco.mjtObj


def _se3_from_xyzquat_wxyz(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = quat_wxyz
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(pos, float).copy())


def _quat_wxyz(rot: np.ndarray) -> np.ndarray:
    c = pin.Quaternion(rot).coeffs()  # x y z w
    return np.array([c[3], c[0], c[1], c[2]])


# ================================================================== passive loop joints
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


# ================================================================== the backend
class UserPlantBackend(Backend):
    """The controller's robot simulated on a user's own MJCF through a :class:`PlantMap`.

    Args:
        robot: the controller's :class:`robots.RobotModel` (state is in its conventions).
        config: :class:`SimConfig` (``fixed_base`` is not supported).
        plant: path of the user's MJCF.
        plant_map: a :class:`PlantMap` or the path of its TOML file.
        check: run :func:`check_fit` and refuse a map that does not fit (ValueError).
        tolerance: thresholds of the check (default :class:`FitTolerance`).

    Attributes:
        model, data: the compiled user plant and its data.
        plant_map: the map in use.
        fit_report: the :class:`FitReport` of the construction check (None if ``check=False``).
        estimator: the :class:`LoopEstimator` of the unmapped passive joints.
    """

    name = "mujoco"

    def __init__(self, robot, config: SimConfig, plant, plant_map, *, check: bool = True,
                 tolerance: "FitTolerance | None" = None) -> None:
        super().__init__(robot, config)
        self.plant_path = os.fspath(plant)
        self.plant_map = plant_map if isinstance(plant_map, PlantMap) else load_plant_map(plant_map)
        self.fit_report: FitReport | None = None
        where = self.plant_map.source or "the plant map"
        self._where = where
        if config.fixed_base:
            raise ValueError("fixed_base is not supported with a user plant yet (weld the base in your MJCF instead)")
        if not os.path.isfile(self.plant_path):
            raise ValueError(f"plant file {self.plant_path}: no such file")
        try:
            spec = mujoco.MjSpec.from_file(self.plant_path)
            m = spec.compile()
        except Exception as exc:  # mujoco raises ValueError / mujoco.FatalError with the parser message
            raise ValueError(f"plant file {self.plant_path}: MuJoCo cannot load it: {exc}") from exc
        if m.opt.timestep != config.sim_dt:
            log.info("user plant: time step %g s -> sim_dt %g s", m.opt.timestep, config.sim_dt)
        m.opt.timestep = config.sim_dt
        if not config.gravity:
            m.opt.gravity[:] = 0.0
        self.model, self.data = m, mujoco.MjData(m)
        self._resolve_base()
        self._resolve_geoms(config)
        self._resolve_joints()
        self._f6 = np.zeros(6)
        self._reset_count = 0
        self._cache_key: tuple | None = None
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        self._last_estimate_time: float | None = None
        self._closed_qpos = m.qpos0.copy()
        self._close_plant_loops()
        self._closed_qpos = self.data.qpos.copy()
        log.info("user plant %s: nq %d, nv %d, %d mapped joints, %d estimated, dt %g s x %d", self.plant_path, m.nq,
                 m.nv, len(self.plant_map.joints), len(self.estimator.joints), config.sim_dt, self._substeps)
        self.reset()
        if check:
            self.fit_report = check_fit(robot, self, tolerance)
            log.info("user plant fit:\n%s", self.fit_report.format())
            if not self.fit_report.ok:
                raise ValueError(f"plant {self.plant_path} does not fit the controller model {robot.name!r} with "
                                 f"the map {where}:\n  " + "\n  ".join(self.fit_report.problems)
                                 + "\n(backends.user_plant.calibrate() finds signs and offsets where body names match)")

    # ------------------------------------------------------------------ setup
    def _name2id(self, kind, name: str, what: str, section: str) -> int:
        i = mujoco.mj_name2id(self.model, kind, name)
        if i < 0:
            raise ValueError(f"{self._where}: {section}: plant {what} {name!r} is not in {self.plant_path}")
        return int(i)

    def _resolve_base(self) -> None:
        m, pm = self.model, self.plant_map
        base = self._name2id(_OBJ.mjOBJ_BODY, pm.base_body, "body", "base_body")
        chain = [base]
        while m.body_parentid[chain[-1]] != 0:
            chain.append(int(m.body_parentid[chain[-1]]))
        top = chain[-1]
        for b in chain[:-1]:
            if m.body_jntnum[b]:
                raise ValueError(f"{self._where}: base_body {pm.base_body!r} must be welded to its floating body, but "
                                 f"body {mujoco.mj_id2name(m, _OBJ.mjOBJ_BODY, b)!r} between them has joints")
        if m.body_jntnum[top] != 1 or m.jnt_type[m.body_jntadr[top]] != _JNT_FREE:
            raise ValueError(f"{self._where}: base_body {pm.base_body!r}: its top-level body "
                             f"{mujoco.mj_id2name(m, _OBJ.mjOBJ_BODY, top)!r} needs exactly one free joint "
                             f"(other base joint forms are not supported)")
        t_top_base = pin.SE3.Identity()
        for b in reversed(chain[:-1]):
            t_top_base = t_top_base * _se3_from_xyzquat_wxyz(m.body_pos[b], m.body_quat[b])
        self._base_id, self._top_id = base, top
        self._free_jnt = int(m.body_jntadr[top])
        self._free_q, self._free_v = int(m.jnt_qposadr[self._free_jnt]), int(m.jnt_dofadr[self._free_jnt])
        self._t_top_ctrl = t_top_base * pin.SE3(pm.base_offset)
        self._t_ctrl_top = self._t_top_ctrl.inverse()
        # the pelvis force acts at the controller's pelvis COM: use xfrc_applied if that is the body's COM
        lever = self.robot.model.inertias[1].lever
        self._push_point_top = self._t_top_ctrl.act(lever)
        base_com_top = t_top_base.act(m.body_ipos[base])
        self._push_on_com = bool(np.linalg.norm(base_com_top - self._push_point_top) < 1e-9)
        robot_bodies = [b for b in range(m.nbody) if self._root_of(b) == top]
        self._robot_bodies = np.array(robot_bodies, dtype=int)

    def _root_of(self, b: int) -> int:
        m = self.model
        while b and m.body_parentid[b] != 0:
            b = int(m.body_parentid[b])
        return b

    def _resolve_geoms(self, config: SimConfig) -> None:
        m, pm, robot = self.model, self.plant_map, self.robot
        robot_body = set(self._robot_bodies.tolist())
        names = {c.name: c for c in robot.contacts}
        unknown = sorted(set(pm.contacts) - set(names))
        if unknown:
            raise ValueError(f"{self._where}: [contacts]: {unknown} are not contact points of {robot.name!r} "
                             f"(its contact points: {', '.join(names)})")
        missing = [n for n in names if n not in pm.contacts]
        if missing:
            raise ValueError(f"{self._where}: [contacts]: no plant geoms for contact point(s) {missing}")
        self._contact_geom: dict[int, tuple[str, str]] = {}
        for point, geoms in pm.contacts.items():
            for g in geoms:
                gid = self._name2id(_OBJ.mjOBJ_GEOM, g, "geom", f"contacts.{point}")
                if int(m.geom_bodyid[gid]) not in robot_body:
                    raise ValueError(f"{self._where}: contacts.{point}: geom {g!r} is not on the robot")
                self._contact_geom[gid] = (point, names[point].body)
        if pm.floor is None:
            floor = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0]
            if not floor:
                raise ValueError(f"{self.plant_path}: the world body has no geom; name the floor geom(s) in the map")
        else:
            floor = [self._name2id(_OBJ.mjOBJ_GEOM, g, "geom", "floor") for g in pm.floor]
        self._floor = np.array(floor, dtype=int)
        self._floor_set = set(floor)
        self._robot_geom = np.isin(m.geom_bodyid, self._robot_bodies)
        self._geom_body = [mujoco.mj_id2name(m, _OBJ.mjOBJ_BODY, int(b)) or f"body{b}" for b in m.geom_bodyid]
        if config.slope != 0.0:
            not_plane = [mujoco.mj_id2name(m, _OBJ.mjOBJ_GEOM, g) or f"geom{g}" for g in floor
                         if m.geom_type[g] != _GEOM_PLANE]
            if not_plane:
                raise ValueError(f"slope={config.slope}: floor geom(s) {not_plane} of {self.plant_path} are not planes; "
                                 f"only plane floors can be tilted")
            qs = config.floor_quat_xyzw
            rot = pin.Quaternion(qs[3], qs[0], qs[1], qs[2]).matrix()
            for g in floor:
                r_g = pin.Quaternion(*m.geom_quat[g]).matrix()
                m.geom_pos[g] = rot @ m.geom_pos[g]
                m.geom_quat[g] = _quat_wxyz(rot @ r_g)
        if config.friction != SimConfig.friction:
            sel = self._robot_geom.copy()
            sel[self._floor] = True
            m.geom_friction[sel, 0] = config.friction
            log.info("user plant: sliding friction of the floor and robot geoms set to %g", config.friction)

    def _resolve_joints(self) -> None:
        m, pm, robot = self.model, self.plant_map, self.robot
        rmodel = robot.model
        movable = [rmodel.names[j] for j in range(2, rmodel.njoints)]
        unknown = [j for j in pm.joints if j not in movable]
        if unknown:
            raise ValueError(f"{self._where}: [joints]: {unknown} are not joints of the controller model "
                             f"{robot.name!r} (its joints: {', '.join(movable)})")
        required = robot.actuated_joints + robot.spring_joints
        missing = [j for j in required if j not in pm.joints]
        if missing:
            raise ValueError(f"{self._where}: [joints]: actuated and spring joints must be mapped; missing {missing}")
        unmapped = [j for j in movable if j not in pm.joints]
        passive = set(robot.passive_joints) - set(robot.spring_joints)
        not_passive = [j for j in unmapped if j not in passive]
        if not_passive:
            raise ValueError(f"{self._where}: [joints]: {not_passive} must be mapped (only passive loop joints can be "
                             f"left out)")
        bad = [j for j, jm in pm.joints.items() if jm.estimate and j not in passive]
        if bad:
            raise ValueError(f"{self._where}: [joints]: estimate = true is for passive loop joints only, not {bad}")
        estimated = [j for j in movable if j not in pm.joints or pm.joints[j].estimate]
        self.estimator = LoopEstimator(robot, estimated)
        self._mapped = list(pm.joints)
        self._c_q = np.array([robot.joint_q_index(j) for j in self._mapped], dtype=int)
        self._c_v = np.array([robot.joint_v_index(j) for j in self._mapped], dtype=int)
        p_jnt = []
        for j in self._mapped:
            jid = self._name2id(_OBJ.mjOBJ_JOINT, pm.joints[j].plant, "joint", f"joints.{j}")
            if m.jnt_type[jid] not in (_JNT_HINGE, _JNT_SLIDE):
                raise ValueError(f"{self._where}: joints.{j}: plant joint {pm.joints[j].plant!r} is not a hinge or "
                                 f"slide joint")
            if self._root_of(int(m.jnt_bodyid[jid])) != self._top_id:
                raise ValueError(f"{self._where}: joints.{j}: plant joint {pm.joints[j].plant!r} is not on the robot "
                                 f"of base_body {pm.base_body!r}")
            p_jnt.append(jid)
        self._p_jnt = np.array(p_jnt, dtype=int)
        self._measured = np.array([not pm.joints[j].estimate for j in self._mapped], dtype=bool)
        self._p_q = m.jnt_qposadr[self._p_jnt].astype(int)
        self._p_v = m.jnt_dofadr[self._p_jnt].astype(int)
        fixed = set(self._p_v.tolist()) | set(range(self._free_v, self._free_v + 6))
        robot_dofs = [i for i in range(m.nv) if self._root_of(int(m.dof_bodyid[i])) == self._top_id]
        self._p_free_dofs = np.array([i for i in robot_dofs if i not in fixed], dtype=int)
        self._p_fixed_dofs = np.array(sorted(fixed), dtype=int)

        unknown = [a for a in pm.actuators if a not in robot.actuated_joints]
        if unknown:
            raise ValueError(f"{self._where}: [actuators]: {unknown} are not actuated joints of {robot.name!r} "
                             f"(actuated: {', '.join(robot.actuated_joints)})")
        missing = [a for a in robot.actuated_joints if a not in pm.actuators]
        if missing:
            raise ValueError(f"{self._where}: [actuators]: no plant actuator for {missing}")
        act_ids = []
        for j in robot.actuated_joints:
            am = pm.actuators[j]
            aid = self._name2id(_OBJ.mjOBJ_ACTUATOR, am.plant, "actuator", f"actuators.{j}")
            if m.actuator_trntype[aid] != int(mujoco.mjtTrn.mjTRN_JOINT):
                raise ValueError(f"{self._where}: actuators.{j}: plant actuator {am.plant!r} does not act on a joint")
            target = int(m.actuator_trnid[aid, 0])
            if target != self._p_jnt[self._mapped.index(j)]:
                raise ValueError(f"{self._where}: actuators.{j}: plant actuator {am.plant!r} drives plant joint "
                                 f"{mujoco.mj_id2name(m, _OBJ.mjOBJ_JOINT, target)!r}, but {j!r} is mapped to "
                                 f"{pm.joints[j].plant!r}")
            if (m.actuator_gaintype[aid] != int(mujoco.mjtGain.mjGAIN_FIXED)
                    or m.actuator_biastype[aid] != int(mujoco.mjtBias.mjBIAS_NONE) or m.actuator_dyntype[aid] != 0):
                raise ValueError(f"{self._where}: actuators.{j}: plant actuator {am.plant!r} is not a torque motor "
                                 f"(fixed gain, no bias, no dynamics)")
            act_ids.append(aid)
        self._act_ids = np.array(act_ids, dtype=int)
        extra = sorted(set(range(m.nu)) - set(act_ids))
        if extra:
            log.warning("user plant: actuators %s are not mapped; their ctrl stays 0",
                        [mujoco.mj_id2name(m, _OBJ.mjOBJ_ACTUATOR, a) for a in extra])
        self._apply_map_numbers()

    def _apply_map_numbers(self) -> None:
        """Sign, offset and ctrl scale arrays from :attr:`plant_map` (names already resolved)."""
        m, pm = self.model, self.plant_map
        self._sign = np.array([pm.joints[j].sign for j in self._mapped])
        self._offset = np.array([pm.joints[j].offset for j in self._mapped])
        scale = []
        for j, aid in zip(self.robot.actuated_joints, self._act_ids):
            gear = pm.actuators[j].gear
            if gear is None:
                gear = float(m.actuator_gear[aid, 0] * m.actuator_gainprm[aid, 0])
            scale.append(pm.joints[j].sign / gear)
        self._ctrl_scale = np.array(scale)

    def set_plant_map(self, plant_map: PlantMap) -> None:
        """Use new signs, offsets and gears (same names as the current map) and reset to ``q_stand``."""
        if set(plant_map.joints) != set(self.plant_map.joints) or any(
                plant_map.joints[j].plant != self.plant_map.joints[j].plant for j in self._mapped):
            raise ValueError("set_plant_map changes numbers only; build a new backend for other names")
        self.plant_map = plant_map
        self._apply_map_numbers()
        self.reset()

    # ------------------------------------------------------------------ plant-side loop closure
    def _equality_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(residual (k,), Jacobian (k, nv)) of the active plant equality constraints (after mj_fwdPosition)."""
        m, d = self.model, self.data
        rows = np.flatnonzero(d.efc_type[:d.nefc] == _EQUALITY)
        if not rows.size:
            return np.zeros(0), np.zeros((0, m.nv))
        if mujoco.mj_isSparse(m):
            dense = np.zeros((d.nefc, m.nv))
            mujoco.mju_sparse2dense(dense, d.efc_J, d.efc_J_rownnz[:d.nefc], d.efc_J_rowadr[:d.nefc],
                                    d.efc_J_colind)
        else:
            dense = d.efc_J[:d.nefc * m.nv].reshape(d.nefc, m.nv)
        return d.efc_pos[rows].copy(), dense[rows].copy()

    def _close_plant_loops(self, iters: int = 30, tol: float = 1e-11) -> float:
        """Move the plant's unmapped robot joints so its equality constraints hold (qpos in place)."""
        m, d = self.model, self.data
        free = self._p_free_dofs
        res = 0.0
        for _ in range(iters):
            mujoco.mj_fwdPosition(m, d)
            r, jac = self._equality_rows()
            res = float(np.linalg.norm(r)) if r.size else 0.0
            if res < tol or not free.size:
                break
            step = np.linalg.lstsq(jac[:, free], r, rcond=1e-10)[0]
            step *= min(1.0, 0.2 / (np.abs(step).max() + 1e-300))
            dq = np.zeros(m.nv)
            dq[free] = -step
            mujoco.mj_integratePos(m, d.qpos, dq, 1.0)
        return res

    def _set_plant_configuration(self, qpos_target: np.ndarray) -> float:
        """Go from the last closed plant configuration to the mapped joints of ``qpos_target`` by continuation."""
        d = self.data
        start = self._closed_qpos[self._p_q].copy()
        goal = qpos_target[self._p_q]
        d.qpos[:] = self._closed_qpos
        d.qpos[self._free_q:self._free_q + 7] = qpos_target[self._free_q:self._free_q + 7]
        n = max(1, int(math.ceil(np.abs(goal - start).max() / 0.1)))
        res = 0.0
        for k in range(1, n + 1):
            d.qpos[self._p_q] = start + (goal - start) * (k / n)
            res = self._close_plant_loops(iters=30 if k == n else 8, tol=1e-11 if k == n else 1e-8)
        self._closed_qpos = d.qpos.copy()
        return res

    # ------------------------------------------------------------------ conversions
    def _base_to_plant(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t_w_ctrl = pin.XYZQUATToSE3(q[:7])
        t_w_top = t_w_ctrl * self._t_ctrl_top
        r_top = t_w_top.rotation
        w_world = t_w_ctrl.rotation @ v[3:6]
        v_ctrl_world = t_w_ctrl.rotation @ v[:3]
        lin = v_ctrl_world - np.cross(w_world, r_top @ self._t_top_ctrl.translation)
        qpos = np.concatenate([t_w_top.translation, _quat_wxyz(r_top)])
        return qpos, np.concatenate([lin, r_top.T @ w_world])

    def _plant_to_controller(self, qpos: np.ndarray, qvel: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        a, b = self._free_q, self._free_v
        t_w_top = _se3_from_xyzquat_wxyz(qpos[a:a + 3], qpos[a + 3:a + 7])
        t_w_ctrl = t_w_top * self._t_top_ctrl
        w_world = t_w_top.rotation @ qvel[b + 3:b + 6]
        v_ctrl_world = qvel[b:b + 3] + np.cross(w_world, t_w_top.rotation @ self._t_top_ctrl.translation)
        q = self.robot.q_stand.copy()
        v = np.zeros(self.nv)
        q[:7] = pin.SE3ToXYZQUAT(t_w_ctrl)
        r_t = t_w_ctrl.rotation.T
        v[:3] = r_t @ v_ctrl_world
        v[3:6] = r_t @ w_world
        k = self._measured
        q[self._c_q[k]] = self._sign[k] * qpos[self._p_q[k]] + self._offset[k]
        v[self._c_v[k]] = self._sign[k] * qvel[self._p_v[k]]
        self.estimator.estimate(q, v, dt)
        return q, v

    def plant_qpos(self, q: np.ndarray) -> np.ndarray:
        """Plant qpos (model.nq,) of a controller configuration q (nq,): base and mapped joints only."""
        qpos = self._closed_qpos.copy()
        qpos[self._free_q:self._free_q + 7] = self._base_to_plant(q, np.zeros(self.nv))[0]
        qpos[self._p_q] = self._sign * (q[self._c_q] - self._offset)
        return qpos

    # ------------------------------------------------------------------ hooks
    def _engine_reset(self, q: np.ndarray, v: np.ndarray) -> None:
        m, d = self.model, self.data
        target = self.plant_qpos(q)
        mujoco.mj_resetData(m, d)
        res = self._set_plant_configuration(target)
        if res > 1e-6:
            log.warning("user plant: its loop constraints are left open by %.2e at reset", res)
        base_qpos, base_qvel = self._base_to_plant(q, v)
        d.qvel[:] = 0.0
        d.qvel[self._free_v:self._free_v + 6] = base_qvel
        d.qvel[self._p_v] = self._sign * v[self._c_v]
        mujoco.mj_fwdPosition(m, d)
        r, jac = self._equality_rows()
        if r.size and self._p_free_dofs.size:
            rhs = -jac[:, self._p_fixed_dofs] @ d.qvel[self._p_fixed_dofs]
            d.qvel[self._p_free_dofs] = np.linalg.lstsq(jac[:, self._p_free_dofs], rhs, rcond=1e-10)[0]
        mujoco.mj_forward(m, d)
        self.estimator.reset(q)
        self._reset_count += 1
        self._cache_key = None
        self._last_estimate_time = None

    def _engine_substep(self, tau: np.ndarray, force: np.ndarray) -> None:
        d = self.data
        d.ctrl[self._act_ids] = tau * self._ctrl_scale
        if self._push_on_com:
            d.xfrc_applied[self._base_id, :3] = force
        else:
            d.qfrc_applied[:] = 0.0
            if np.any(force):
                top = self._top_id
                point = d.xpos[top] + d.xmat[top].reshape(3, 3) @ self._push_point_top
                mujoco.mj_applyFT(self.model, d, force, np.zeros(3), point, top, d.qfrc_applied)
        mujoco.mj_step(self.model, d)

    def _engine_state(self) -> tuple[np.ndarray, np.ndarray]:
        key = (self._reset_count, self._n_sim_steps)
        if self._cache_key != key:
            t = self.time
            dt = 0.0 if self._last_estimate_time is None else t - self._last_estimate_time
            self._cache = self._plant_to_controller(self.data.qpos, self.data.qvel, dt)
            self._cache_key = key
            self._last_estimate_time = t
        q, v = self._cache
        return q.copy(), v.copy()

    def _engine_floor_contacts(self) -> list[FloorContact]:
        m, d = self.model, self.data
        out = []
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            if g1 in self._floor_set and self._robot_geom[g2]:
                geom, sign = g2, 1.0   # the frame normal points from geom1 to geom2
            elif g2 in self._floor_set and self._robot_geom[g1]:
                geom, sign = g1, -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            frame = d.contact.frame[i].reshape(3, 3)
            point, body = self._contact_geom.get(geom, (None, self._geom_body[geom]))
            out.append(FloorContact(body, point, d.contact.pos[i].copy(), sign * frame[0], float(self._f6[0]),
                                    sign * (frame.T @ self._f6[:3])))
        return out

    def _engine_close(self) -> None:
        self.model = None
        self.data = None

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", plant={self.plant_path!r}, plant_map={self._where!r})"


# ================================================================== fit check
@dataclass(frozen=True)
class FitTolerance:
    """Thresholds of :func:`check_fit` (a residual above its threshold refuses the map).

    Attributes:
        position: FK of matched bodies and contact points, m.
        angle: orientation of matched bodies, rad.
        com: centre of mass, m.
        velocity: velocity mapping vs finite differences, m/s or rad/s (unit-size velocities).
        axis: 1 - cos of the angle between a mapped joint's axis in the plant and in the model.
        mass_rel: |plant mass - model mass| / model mass.
        actuation: joint torque error per unit of commanded torque.
        loop: controller loop residual of the estimated passive joints, m.
        normal_force_rel: |standing sum Fn - m g| / m g after settling.
        contact_load: fraction of the standing load carried by the mapped contact geoms.
    """

    position: float = 2e-3
    angle: float = 0.02
    com: float = 2e-3
    velocity: float = 1e-3
    axis: float = 1e-4
    mass_rel: float = 0.02
    actuation: float = 1e-6
    loop: float = 1e-5
    normal_force_rel: float = 0.05
    contact_load: float = 0.9


@dataclass
class FitReport:
    """What :func:`check_fit` measured (residuals are maxima over the checked configurations).

    Attributes:
        matched_bodies: plant body names equal to controller body names (compared in FK).
        fk_position: (worst name, m) over matched bodies and contact points.
        fk_angle: (worst body, rad).
        contact_surface: (worst contact point, m): distance of the model's contact point to the
            surface of its plant geom (sphere, capsule, box; others skipped).
        stand_clearance: lowest point of the mapped contact geoms at the standing pose, m (0 expected).
        com: COM residual, m.
        velocity: (worst coordinate, residual) of the velocity mapping vs finite differences.
        axis: (worst joint, 1 - cos) of the joint-axis agreement at the standing pose.
        actuation: (worst actuated joint, residual per unit torque).
        loop: largest loop residual of the estimated passive joints, m.
        mass_plant, mass_model: kg.
        normal_force: mean vertical floor force on the robot over the last 0.2 s of settling,
            corrected by the COM momentum change over that window, N (nan if skipped).
        normal_force_raw: mean sum of floor normal forces over the same window, N.
        weight: plant m g, N.
        contact_load: fraction of it on the mapped contact geoms.
        height_drop: base height lost while settling, m.
        configurations: number of configurations compared (standing + random).
        problems: failed checks, worst first (empty: the map fits).
    """

    matched_bodies: list[str] = field(default_factory=list)
    fk_position: tuple[str, float] = ("", 0.0)
    fk_angle: tuple[str, float] = ("", 0.0)
    contact_surface: tuple[str, float] = ("", 0.0)
    stand_clearance: float = 0.0
    com: float = 0.0
    velocity: tuple[str, float] = ("", 0.0)
    axis: tuple[str, float] = ("", 0.0)
    actuation: tuple[str, float] = ("", 0.0)
    loop: float = 0.0
    mass_plant: float = 0.0
    mass_model: float = 0.0
    normal_force: float = float("nan")
    normal_force_raw: float = float("nan")
    weight: float = 0.0
    contact_load: float = float("nan")
    height_drop: float = float("nan")
    configurations: int = 0
    problems: list[str] = field(default_factory=list)
    axis_by_joint: dict[str, float] = field(default_factory=dict)
    fk_by_name: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def format(self) -> str:
        """A few lines for a log or a terminal."""
        lines = [
            f"plant fit over {self.configurations} configurations ({len(self.matched_bodies)} matched bodies): "
            f"{'OK' if self.ok else 'DOES NOT FIT'}",
            f"  FK position {self.fk_position[1]:.2e} m ({self.fk_position[0]}), orientation "
            f"{self.fk_angle[1]:.2e} rad ({self.fk_angle[0]})",
            f"  contact points: surface {self.contact_surface[1]:.2e} m ({self.contact_surface[0]}), "
            f"standing clearance {self.stand_clearance:+.2e} m",
            f"  COM {self.com:.2e} m; velocity map {self.velocity[1]:.2e} ({self.velocity[0]}); loops of the "
            f"estimated joints {self.loop:.2e} m",
            f"  joint axes 1-cos {self.axis[1]:.2e} ({self.axis[0]}); actuation {self.actuation[1]:.2e} per N m "
            f"({self.actuation[0]})",
            f"  mass plant {self.mass_plant:.3f} kg / model {self.mass_model:.3f} kg",
        ]
        if math.isnan(self.normal_force):
            lines.append("  standing load: skipped")
        else:
            lines.append(f"  standing load after settling: floor force {self.normal_force:.2f} N (momentum-balanced; raw "
                         f"sum Fn {self.normal_force_raw:.1f} N) vs m g {self.weight:.2f} N, "
                         f"{100 * self.contact_load:.1f} % on the mapped contact geoms, base height -"
                         f"{self.height_drop * 1e3:.1f} mm")
        lines += [f"  PROBLEM: {p}" for p in self.problems]
        return "\n".join(lines)


def _surface_distance(m: mujoco.MjModel, d: mujoco.MjData, gid: int, p: np.ndarray) -> float | None:
    """Distance (m) of world point p (3,) to the surface of geom gid; None for unsupported shapes."""
    local = d.geom_xmat[gid].reshape(3, 3).T @ (p - d.geom_xpos[gid])
    size = m.geom_size[gid]
    t = m.geom_type[gid]
    if t == _GEOM_SPHERE:
        return abs(np.linalg.norm(local) - size[0])
    if t == _GEOM_CAPSULE:
        z = np.clip(local[2], -size[1], size[1])
        return abs(np.linalg.norm(local - [0, 0, z]) - size[0])
    if t == _GEOM_BOX:
        q = np.abs(local) - size[:3]
        outside = np.linalg.norm(np.maximum(q, 0.0))
        return outside if outside > 0 else abs(q.max())
    return None


def _lowest_point(m: mujoco.MjModel, d: mujoco.MjData, gid: int) -> float | None:
    rot = d.geom_xmat[gid].reshape(3, 3)
    size = m.geom_size[gid]
    z = d.geom_xpos[gid][2]
    t = m.geom_type[gid]
    if t == _GEOM_SPHERE:
        return z - size[0]
    if t == _GEOM_CAPSULE:
        return z - abs(rot[2, 2]) * size[1] - size[0]
    if t == _GEOM_BOX:
        return z - float(np.abs(rot[2]) @ size[:3])
    return None


def _joint_axes(robot, data: pin.Data, q: np.ndarray, joints: list[str]) -> np.ndarray:
    """(n, 3) world axes of 1-DOF controller joints at q."""
    model = robot.model
    pin.computeJointJacobians(model, data, q)
    out = []
    for j in joints:
        jid = model.getJointId(j)
        jac = pin.getJointJacobian(model, data, jid, pin.WORLD)
        col = jac[:, model.joints[jid].idx_v]
        ang = col[3:6]
        out.append(ang / np.linalg.norm(ang) if np.linalg.norm(ang) > 1e-9 else col[:3] / np.linalg.norm(col[:3]))
    return np.array(out)


def _plant_axes(backend: UserPlantBackend) -> np.ndarray:
    """(n, 3) world axes of the mapped plant joints (after mj_forward), times the map signs."""
    return backend.data.xaxis[backend._p_jnt] * backend._sign[:, None]


def _compare_kinematics(robot, backend: UserPlantBackend, q: np.ndarray, data: pin.Data,
                        matched: list[tuple[str, int, int]], rep: FitReport) -> None:
    """FK, contact, COM and loop residuals at controller configuration q (plant set by reset)."""
    m, d = backend.model, backend.data
    backend.reset(q)
    s = backend.state()
    qc = s.q
    pin.framesForwardKinematics(robot.model, data, qc)
    pin.centerOfMass(robot.model, data, qc)

    def record(name: str, value: float) -> None:
        rep.fk_by_name[name] = max(rep.fk_by_name.get(name, 0.0), value)

    for name, fid, bid in matched:
        of = data.oMf[fid]
        dp = float(np.linalg.norm(of.translation - d.xpos[bid]))
        da = float(np.linalg.norm(pin.log3(of.rotation.T @ d.xmat[bid].reshape(3, 3))))
        record(name, dp)
        if dp > rep.fk_position[1]:
            rep.fk_position = (name, dp)
        if da > rep.fk_angle[1]:
            rep.fk_angle = (name, da)
    for gid, (point, _) in backend._contact_geom.items():
        p = data.oMf[robot.model.getFrameId(point)].translation
        dist = _surface_distance(m, d, gid, p)
        if dist is not None:
            record(point, dist)
            if dist > rep.contact_surface[1]:
                rep.contact_surface = (point, dist)
    com_p = d.subtree_com[backend._top_id]
    rep.com = max(rep.com, float(np.linalg.norm(data.com[0] - com_p)))
    rep.loop = max(rep.loop, backend.estimator.residual(qc))
    rep.configurations += 1


def _velocity_residual(robot, backend: UserPlantBackend, q: np.ndarray, rng: np.random.Generator) -> tuple[str, float]:
    """Velocity map vs finite differences of the position map at q with a random v."""
    m, d = backend.model, backend.data
    v = rng.normal(0.0, 1.0, backend.nv)
    est = backend.estimator
    if est.iv.size:  # loop-consistent passive rates
        jac = robot.loop_jacobian(q)
        v[est.iv] = 0.0
        v[est.iv] = -np.linalg.lstsq(jac[:, est.iv], jac @ v, rcond=None)[0]
    backend.reset(q, v)
    s0 = backend.state()
    h = 1e-6
    qpos1 = d.qpos.copy()
    mujoco.mj_integratePos(m, qpos1, d.qvel, h)
    est.reset(s0.q)
    q1, _ = backend._plant_to_controller(qpos1, d.qvel, 0.0)
    fd = pin.difference(robot.model, s0.q, q1) / h
    err = np.abs(fd - s0.v)
    k = int(np.argmax(err))
    names = ["base vx", "base vy", "base vz", "base wx", "base wy", "base wz"]
    for jid in range(2, robot.model.njoints):
        names.append(robot.model.names[jid])
    return names[k] if k < len(names) else f"v[{k}]", float(err[k])


def check_fit(robot, backend: UserPlantBackend, tolerance: FitTolerance | None = None, n_random: int = 3,
              seed: int = 0, settle_time: float = 0.5, settle_damping: float = 20.0) -> FitReport:
    """Compare a user plant with the controller model through the backend's map.

    Resets the backend (leaves it reset at ``robot.q_stand``). Measures FK of the bodies whose
    names match and of the contact points at the standing pose and ``n_random`` random
    loop-closed configurations, the COM, the velocity map (finite differences), joint axes,
    actuation (torque per unit command), plant vs model mass, and the standing load: the
    robot is held by a joint PD on the actuated joints for ``settle_time`` s, with
    ``settle_damping`` N m s/rad added to every robot joint meanwhile (the spring mode rings
    otherwise; the plant's damping is restored after), and the vertical floor force over
    the last 0.2 s, balanced by the change of the COM momentum, is compared with m g
    (skipped without gravity or on a slope).

    Returns:
        A :class:`FitReport`; ``report.problems`` lists what exceeds ``tolerance``.
    """
    tol = tolerance or FitTolerance()
    rep = FitReport()
    m, d = backend.model, backend.data
    data = robot.model.createData()
    body_frames = {f.name: i for i, f in enumerate(robot.model.frames) if f.type == pin.FrameType.BODY}
    matched = []
    for b in backend._robot_bodies:
        name = mujoco.mj_id2name(m, _OBJ.mjOBJ_BODY, int(b))
        if name in body_frames:
            matched.append((name, body_frames[name], int(b)))
    rep.matched_bodies = [n for n, _, _ in matched]

    # kinematics at standing and random configurations
    rng = np.random.default_rng(seed)
    configs = [robot.q_stand.copy()] + [robot.random_configuration(rng) for _ in range(n_random)]
    for q in configs:
        _compare_kinematics(robot, backend, q, data, matched, rep)

    # joint axes at standing
    backend.reset()
    axes_c = _joint_axes(robot, data, robot.q_stand, backend._mapped)
    axes_p = _plant_axes(backend)
    for j, ac, ap in zip(backend._mapped, axes_c, axes_p):
        rep.axis_by_joint[j] = float(1.0 - ac @ ap)
    worst_axis = max(rep.axis_by_joint.items(), key=lambda kv: kv[1])
    rep.axis = worst_axis

    # standing clearance of the contact geoms
    lows = [_lowest_point(m, d, g) for g in backend._contact_geom]
    lows = [z for z in lows if z is not None]
    rep.stand_clearance = float(min(lows)) if lows else 0.0

    # velocity map
    worst = ("", 0.0)
    for q in configs[:2]:
        name, err = _velocity_residual(robot, backend, q, rng)
        if err > worst[1]:
            worst = (name, err)
    rep.velocity = worst

    # actuation: torque on each plant dof per unit controller torque
    backend.reset()
    worst = (robot.actuated_joints[0], 0.0)
    for k, j in enumerate(robot.actuated_joints):
        d.ctrl[:] = 0.0
        tau = np.zeros(backend.nu)
        tau[k] = 1.0
        d.ctrl[backend._act_ids] = tau * backend._ctrl_scale
        mujoco.mj_fwdActuation(m, d)
        back = np.zeros(backend.nu)
        for i, jj in enumerate(robot.actuated_joints):
            c = backend._mapped.index(jj)
            back[i] = backend._sign[c] * d.qfrc_actuator[backend._p_v[c]]
        err = float(np.abs(back - tau).max())
        if err > worst[1]:
            worst = (j, err)
    d.ctrl[:] = 0.0
    rep.actuation = worst

    # masses
    rep.mass_plant = float(m.body_subtreemass[backend._top_id])
    rep.mass_model = robot.total_mass
    g = float(np.linalg.norm(m.opt.gravity))
    rep.weight = rep.mass_plant * g

    # standing load under a joint PD hold (extra joint damping while settling, restored after)
    if g > 0 and backend.config.slope == 0.0 and settle_time > 0:
        backend.reset()
        iq = np.array([robot.joint_q_index(j) for j in robot.actuated_joints])
        iv = robot.actuated_v_indices
        q_ref = robot.q_stand[iq]
        kp, kd = 10.0 * backend.torque_limit, 0.1 * backend.torque_limit
        ticks = max(1, int(round(settle_time / backend.control_dt)))
        tail = max(1, int(round(0.2 / backend.control_dt)))
        robot_dofs = np.flatnonzero(np.isin(m.dof_bodyid, backend._robot_bodies))
        robot_dofs = robot_dofs[~np.isin(robot_dofs, np.arange(backend._free_v, backend._free_v + 6))]
        saved = m.dof_damping.copy()
        m.dof_damping[robot_dofs] += settle_damping
        fz, mapped_fn, total_fn, vz = [], [], [], []
        try:
            for k in range(ticks):
                s = backend.state()
                backend.step(kp * (q_ref - s.q[iq]) - kd * s.v[iv])
                if k >= ticks - tail - 1:
                    mujoco.mj_subtreeVel(m, d)
                    vz.append(float(d.subtree_linvel[backend._top_id][2]))
                    fcs = backend.floor_contacts()
                    fz.append(sum(float(fc.force[2]) for fc in fcs))
                    total_fn.append(sum(fc.normal_force for fc in fcs))
                    mapped_fn.append(sum(fc.normal_force for fc in fcs if fc.point is not None))
        finally:
            m.dof_damping[:] = saved
        window = len(vz) - 1
        # sum of vertical contact force over the window, balanced by the COM momentum change
        rep.normal_force = float(np.mean(fz[1:]) - rep.mass_plant * (vz[-1] - vz[0]) / (window * backend.control_dt))
        rep.normal_force_raw = float(np.mean(total_fn[1:]))
        rep.contact_load = float(np.mean(mapped_fn[1:]) / max(np.mean(total_fn[1:]), 1e-12))
        rep.height_drop = float(robot.q_stand[2] - backend.state().q[2])
    backend.reset()
    backend.estimator.clear_stats()

    # verdict, worst first
    problems: list[tuple[float, str]] = []

    def fail(ratio: float, msg: str) -> None:
        if ratio > 1.0:
            problems.append((ratio, msg))

    for j, e in sorted(rep.axis_by_joint.items(), key=lambda kv: -kv[1]):
        if e > tol.axis:
            pj = backend.plant_map.joints[j]
            hint = " (the map sign looks flipped)" if e > 1.0 else ""
            fail(1e6 + e / tol.axis, f"joint {j!r} (plant {pj.plant!r}, sign {pj.sign:+.0f}): axis disagrees with "
                                     f"the model, 1 - cos = {e:.3g}{hint}")
    for name, e in sorted(rep.fk_by_name.items(), key=lambda kv: -kv[1])[:5]:
        fail(e / tol.position, f"FK residual of {name!r}: {e:.3g} m (> {tol.position:g})")
    fail(rep.fk_angle[1] / tol.angle, f"orientation residual of {rep.fk_angle[0]!r}: {rep.fk_angle[1]:.3g} rad")
    fail(rep.com / tol.com, f"COM residual {rep.com:.3g} m")
    fail(rep.velocity[1] / tol.velocity, f"velocity map residual {rep.velocity[1]:.3g} on {rep.velocity[0]}")
    fail(rep.actuation[1] / tol.actuation, f"actuation of {rep.actuation[0]!r}: {rep.actuation[1]:.3g} N m per N m "
                                           f"commanded (check the actuator gear in the map)")
    fail(rep.loop / tol.loop, f"loop residual of the estimated joints {rep.loop:.3g} m (loop topology differs?)")
    dm = abs(rep.mass_plant - rep.mass_model) / rep.mass_model
    fail(dm / tol.mass_rel, f"plant mass {rep.mass_plant:.3f} kg vs model {rep.mass_model:.3f} kg")
    fail(abs(rep.stand_clearance) / tol.position, f"contact geoms at the standing pose are "
                                                  f"{rep.stand_clearance:+.3g} m from the floor")
    if not math.isnan(rep.normal_force):
        fail(abs(rep.normal_force - rep.weight) / rep.weight / tol.normal_force_rel,
             f"standing floor force {rep.normal_force:.1f} N vs m g {rep.weight:.1f} N (floor geoms or "
             f"contact reporting wrong?)")
        fail(tol.contact_load / max(rep.contact_load, 1e-9), f"only {100 * rep.contact_load:.0f} % of the standing "
                                                             f"load is on the mapped contact geoms")
    rep.problems = [msg for _, msg in sorted(problems, key=lambda p: -p[0])]
    return rep


# ================================================================== calibration
@dataclass
class CalibrationReport:
    """Result of :func:`calibrate_report`.

    Attributes:
        plant_map: the map with calibrated signs and offsets.
        disagreements: (controller joint, "sign" or "offset", map value, calibrated value).
        unchecked: (controller joint, why its offset or sign could not be determined).
    """

    plant_map: PlantMap
    disagreements: list[tuple[str, str, float, float]] = field(default_factory=list)
    unchecked: list[tuple[str, str]] = field(default_factory=list)

    def format(self) -> str:
        lines = [f"calibration: {len(self.disagreements)} disagreement(s) with the map"]
        lines += [f"  {j}: {what} {old:+.6g} in the map, {new:+.6g} from the plant" for j, what, old, new in
                  self.disagreements]
        lines += [f"  {j}: not checked ({why})" for j, why in self.unchecked]
        return "\n".join(lines)


def calibrate_report(robot, plant, plant_map) -> CalibrationReport:
    """Signs and offsets of the mapped joints from plant and model kinematics at the standing pose.

    Joints are taken in the model's tree order (parents first), each with the ones before it
    already calibrated. The sign comes from the joint axes in the world (model vs plant, at
    the standing pose through the map); the offset from the orientation of the joint's child
    body, where the plant has a body of the same name moved by that joint.
    """
    pm = plant_map if isinstance(plant_map, PlantMap) else load_plant_map(plant_map)
    backend = UserPlantBackend(robot, SimConfig(), plant, pm, check=False)
    out = CalibrationReport(pm)
    try:
        m, d = backend.model, backend.data
        model = robot.model
        data = model.createData()
        order = sorted(backend._mapped, key=model.getJointId)
        q = robot.q_stand
        for j in order:
            k = backend._mapped.index(j)
            backend.reset(q)
            axis_c = _joint_axes(robot, data, q, [j])[0]
            axis_p = d.xaxis[backend._p_jnt[k]]
            cos = float(axis_c @ axis_p)
            if abs(cos) < 1.0 - 1e-4:
                out.unchecked.append((j, f"plant axis not parallel to the model's (cos {cos:.4f})"))
                continue
            sign = 1.0 if cos > 0 else -1.0
            cur = backend.plant_map.joints[j]
            if sign != cur.sign:
                out.disagreements.append((j, "sign", cur.sign, sign))
                backend.set_plant_map(backend.plant_map.with_joint(j, sign=sign))
                backend.reset(q)
            jid = model.getJointId(j)
            child = int(m.jnt_bodyid[backend._p_jnt[k]])
            child_name = mujoco.mj_id2name(m, _OBJ.mjOBJ_BODY, child)
            fids = [i for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY and f.parentJoint == jid
                    and f.name == child_name]
            if not fids:
                out.unchecked.append((j, f"offset: plant body {child_name!r} has no namesake in the model"))
                continue
            pin.framesForwardKinematics(model, data, backend.state().q)
            of = data.oMf[fids[0]]
            if m.jnt_type[backend._p_jnt[k]] == _JNT_HINGE:
                err = pin.log3(d.xmat[child].reshape(3, 3) @ of.rotation.T)
                delta = float(err @ axis_c)
            else:
                delta = float((d.xpos[child] - of.translation) @ axis_c)
            if abs(delta) > 1e-7:
                cur = backend.plant_map.joints[j]
                new = cur.offset + delta
                out.disagreements.append((j, "offset", cur.offset, new))
                backend.set_plant_map(backend.plant_map.with_joint(j, offset=new))
        out.plant_map = replace(backend.plant_map, source=pm.source)
    finally:
        backend.close()
    for j, what, old, new in out.disagreements:
        log.warning("calibration of %s: joint %r %s %+.6g in the map, %+.6g from the plant", backend.plant_path, j,
                    what, old, new)
    return out


def calibrate(robot, plant, plant_map) -> PlantMap:
    """The map with each mapped joint's sign and offset determined from the plant (see :func:`calibrate_report`).

    Disagreements with the given map are logged as warnings.
    """
    return calibrate_report(robot, plant, plant_map).plant_map
