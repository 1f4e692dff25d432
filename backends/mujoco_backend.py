"""MuJoCo backend: loads the robot's generated MJCF (loops, springs, armature, motors, floor).

Engine facts used here (MuJoCo 4):

* ``qpos`` = ``[x y z qw qx qy qz, joints]``; the free joint's ``qvel[:3]`` is the world-frame
  linear velocity of the pelvis origin, ``qvel[3:6]`` the angular velocity in the pelvis frame.
* Motors: ``ctrl = tau / gear`` (``ctrlrange`` is the motor limit, so MuJoCo clips as we do).
* Springs (``stiffness``), joint damping and armature come from the MJCF; damping is
  integrated implicitly (``implicitfast``).
* The pelvis force goes through ``xfrc_applied``, which acts at the body's centre of mass.
* Slope and fixed base are made with :class:`mujoco.MjSpec` edits before compiling.
"""

from __future__ import annotations

import logging

import mujoco
import numpy as np

from .base import Backend, FloorContact, SimConfig, quat_to_matrix

log = logging.getLogger(__name__)


class MujocoBackend(Backend):
    """Cassie (or any :class:`robots.RobotModel`) in MuJoCo. See :class:`backends.Backend`.

    Attributes:
        model: the compiled ``mujoco.MjModel`` (edit with care: it is the simulated one).
        data: its ``mujoco.MjData``.
    """

    name = "mujoco"

    def __init__(self, robot, config: SimConfig) -> None:
        super().__init__(robot, config)
        spec = mujoco.MjSpec.from_file(robot.mjcf_path)
        q_floor = config.floor_quat_xyzw
        spec.geom("floor").quat = [q_floor[3], q_floor[0], q_floor[1], q_floor[2]]
        base_body = spec.body(robot.base_frame)
        if config.fixed_base:
            free = base_body.first_joint()
            if free is None or free.type != mujoco.mjtJoint.mjJNT_FREE:
                raise ValueError(f"fixed_base: {robot.base_frame!r} has no free joint in {robot.mjcf_path}")
            spec.delete(free)
            for key in list(spec.keys):  # keyframes have the floating-base qpos size
                spec.delete(key)
        m = spec.compile()
        m.opt.timestep = config.sim_dt
        m.opt.gravity[:] = config.gravity_vector
        m.geom_friction[:, 0] = config.friction  # MuJoCo takes the max over the pair
        self.model = m
        self.data = mujoco.MjData(m)
        self._base_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.base_frame)
        self._floor_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        if self._base_id < 0 or self._floor_id < 0:
            raise ValueError(f"{robot.mjcf_path}: needs a body {robot.base_frame!r} and a geom 'floor'")

        # Pinocchio <-> MuJoCo index maps, by joint name
        model = robot.model
        pin_q, pin_v, mj_q, mj_v = [], [], [], []
        for jid in range(2, model.njoints):  # 0: universe, 1: root free flyer
            jname = model.names[jid]
            mid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jname)
            if mid < 0:
                raise ValueError(f"joint {jname!r} of the Pinocchio model is not in {robot.mjcf_path}")
            pin_q.append(model.joints[jid].idx_q)
            pin_v.append(model.joints[jid].idx_v)
            mj_q.append(m.jnt_qposadr[mid])
            mj_v.append(m.jnt_dofadr[mid])
        self._pin_q, self._pin_v = np.array(pin_q), np.array(pin_v)
        self._mj_q, self._mj_v = np.array(mj_q), np.array(mj_v)
        self._root_id = int(m.body_rootid[self._base_id])  # the tree the robot's base belongs to
        self._free_q = None if config.fixed_base else int(m.jnt_qposadr[m.body_jntadr[self._base_id]])
        self._free_v = None if config.fixed_base else int(m.jnt_dofadr[m.body_jntadr[self._base_id]])

        act_ids = []
        for a in robot.description.actuators:
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a.name)
            if aid < 0:
                raise ValueError(f"actuator {a.name!r} not in {robot.mjcf_path}")
            act_ids.append(aid)
        self._act_ids = np.array(act_ids)
        self._inv_gear = 1.0 / np.asarray(robot.gear, dtype=float)

        self._contact_geom = {}
        for c in robot.contacts:
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, c.name)
            if gid < 0:
                raise ValueError(f"contact geom {c.name!r} not in {robot.mjcf_path}")
            self._contact_geom[gid] = c.name
        self._geom_body = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)) or "world" for b in m.geom_bodyid]
        self._f6 = np.zeros(6)
        self._f6_rows = np.zeros((16, 6))  # mj_contactForce output of each floor contact (grown on demand)
        self._base_pose = np.array(robot.q_stand[:7], dtype=float)
        log.info("mujoco backend: %s, nq %d, nv %d, dt %g s x %d, slope %g rad about %s, fixed base %s",
                 robot.name, m.nq, m.nv, config.sim_dt, self._substeps, config.slope, config.slope_axis,
                 config.fixed_base)
        self.reset()

    def com(self) -> np.ndarray:
        """(3,) the simulated model's centre of mass (m): MuJoCo's own, over the bodies under
        the robot's base, at the current state (see :meth:`Backend.com`)."""
        self._check_open()
        if self._com_data is None:  # a scratch MjData: the simulated one is never touched
            self._com_data = mujoco.MjData(self.model)
        scratch = self._com_data
        scratch.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(self.model, scratch)
        mujoco.mj_comPos(self.model, scratch)
        return scratch.subtree_com[self._root_id].copy()

    # ------------------------------------------------------------------ hooks
    def _engine_reset(self, q: np.ndarray, v: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)  # clears warm starts, ctrl, applied forces
        if self._free_q is None:
            m.body_pos[self._base_id] = q[:3]
            m.body_quat[self._base_id] = [q[6], q[3], q[4], q[5]]
        else:
            a = self._free_q
            d.qpos[a:a + 3] = q[:3]
            d.qpos[a + 3:a + 7] = [q[6], q[3], q[4], q[5]]
            b = self._free_v
            rot = quat_to_matrix(q[3:7])
            d.qvel[b:b + 3] = rot @ v[:3]
            d.qvel[b + 3:b + 6] = v[3:6]
        self._base_pose = q[:7].copy()
        d.qpos[self._mj_q] = q[self._pin_q]
        d.qvel[self._mj_v] = v[self._pin_v]
        mujoco.mj_forward(m, d)

    def _engine_substep(self, tau: np.ndarray, force: np.ndarray) -> None:
        d = self.data
        d.ctrl[self._act_ids] = tau * self._inv_gear
        d.xfrc_applied[self._base_id, :3] = force
        mujoco.mj_step(self.model, d)

    def _engine_state(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        if self._free_q is None:
            q[:7] = self._base_pose
            v[:6] = 0.0
        qpos, qvel = d.qpos, d.qvel  # (each MjData access makes a new array view)
        if self._free_q is not None:
            a, b = self._free_q, self._free_v
            q[:3] = qpos[a:a + 3]
            w, x, y, z = qpos[a + 3:a + 7].tolist()
            q[3:7] = (x, y, z, w)
            v[:3] = quat_to_matrix(q[3:7]).T @ qvel[b:b + 3]
            v[3:6] = qvel[b + 3:b + 6]
        q[self._pin_q] = qpos[self._mj_q]
        v[self._pin_v] = qvel[self._mj_v]
        return q, v

    def _engine_floor_contacts(self) -> list[FloorContact]:
        m, d = self.model, self.data
        if d.ncon == 0:
            return []
        con = d.contact  # one wrapper: its fields are (ncon, ...) arrays (an element access costs a wrapper each)
        g1, g2 = con.geom1, con.geom2
        floor = self._floor_id
        hits = np.flatnonzero((g1 == floor) | (g2 == floor)).tolist()
        if not hits:
            return []
        k = len(hits)
        rows = getattr(self, "_f6_rows", None)  # (a subclass may build its own state without it)
        if rows is None or len(rows) < k:
            rows = self._f6_rows = np.zeros((max(k, 16), 6))
        f6 = rows[:k]
        for r, i in enumerate(hits):
            mujoco.mj_contactForce(m, d, i, f6[r])   # in the contact frame, on geom2
        idx = np.array(hits)
        on_floor = g1[idx] == floor                  # the frame normal points from geom1 (floor) to geom2
        geoms = np.where(on_floor, g2[idx], g1[idx]).tolist()
        sign = np.where(on_floor, 1.0, -1.0)[:, None]
        frames = con.frame[idx].reshape(k, 3, 3)
        normals = sign * frames[:, 0]
        forces = sign * np.matmul(frames.transpose(0, 2, 1), f6[:, :3, None])[:, :, 0]
        positions = con.pos[idx]
        normal_forces = f6[:, 0].tolist()
        body, point = self._geom_body, self._contact_geom
        return [FloorContact(body[g], point.get(g), positions[r], normals[r], normal_forces[r], forces[r])
                for r, g in enumerate(geoms)]

    def foot_normal_forces(self, feet: dict) -> dict[str, float]:
        """See :meth:`Backend.foot_normal_forces`: the same sums (in the same order, so the same
        figures), from the normal force of each floor contact alone (no contact frames, no
        :class:`FloorContact` records)."""
        if type(self)._engine_floor_contacts is not MujocoBackend._engine_floor_contacts:
            return super().foot_normal_forces(feet)  # a subclass reads its contacts its own way
        self._check_open()
        point_force = dict.fromkeys(self.contact_names, 0.0)
        m, d = self.model, self.data
        if d.ncon:
            con = d.contact
            floor, point, f6 = self._floor_id, self._contact_geom, self._f6
            for i, (g1, g2) in enumerate(zip(con.geom1.tolist(), con.geom2.tolist())):
                name = point.get(g2 if g1 == floor else g1) if floor in (g1, g2) else None
                if name is not None:  # a foot's contact point on the floor (body shells do not count)
                    mujoco.mj_contactForce(m, d, i, f6)
                    point_force[name] += float(f6[0])
        return {f: sum(point_force[c] for c in names) for f, names in feet.items()}

    def _engine_close(self) -> None:
        self.model = None
        self.data = None
