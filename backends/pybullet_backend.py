"""PyBullet backend: the robot's generated URDF plus loop constraints, springs and damping.

Engine facts used here (PyBullet 3.2.7):

* A link's (and the base's) frame is its principal inertial frame: the base pose and
  velocity PyBullet reports are those of the pelvis centre of mass (world linear and world
  angular velocity). They are converted to the pelvis frame (Pinocchio conventions).
* URDF has no loop closures: each robot loop becomes a ``JOINT_POINT2POINT`` user
  constraint (pivots expressed in the links' inertial frames) with a raised ``maxForce``.
* Default velocity motors are disabled (VELOCITY_CONTROL, force 0); every substep the
  backend applies, by TORQUE_CONTROL, motor torque + spring ``-K (q - q_ref)`` + joint
  damping ``-D qdot`` (PyBullet's own joint damping and link damping are set to 0).
* Armature (reflected rotor inertia, MuJoCo's ``armature``) has no PyBullet counterpart.
  With ``armature="rotors"`` (default) each motor gets a rotor disc on a separate fixed-base
  body (the rotor bank, no collision shapes) geared to its joint by a ``JOINT_GEAR``
  constraint, which adds exactly the armature to the joint's inertia and nothing else;
  ``armature="pairs"`` puts a counter-rotating pair of rotor links on the robot itself instead
  (the same to 4e-4 kg m^2, about three times the cost of a step; see :mod:`backends._rotors`);
  ``armature="none"`` leaves it out.
* Joints the robot leaves unlimited (bounded at +-pi in its URDF for Pinocchio only) are loaded
  without limits: Bullet solves two limit rows per limited joint at every step.
* No self-collision (a randomized plant may turn on leg-leg collisions); floor is a static
  plane tilted by the slope.
* :meth:`reset` restores a snapshot of the empty simulation (``restoreState``) before
  setting the state, so contact caches and solver warm starts never leak between runs.
"""

from __future__ import annotations

import logging

import os

import numpy as np
import pybullet as pb

import robots
from robots.mjcf import limb_of
from robots.spatial import cross3, matrix_to_quat, quat_mul_xyzw, quat_to_matrix

from ._rotors import Rotor, rotor_bank_urdf, urdf_with_rotors
from .base import Backend, FloorContact, SimConfig

log = logging.getLogger(__name__)

#: Ways of handling the model's armature (see the module docstring).
ARMATURE_MODES = ("rotors", "pairs", "none")
#: Force limit of the rotor gear constraints (N m, on the rotor side).
GEAR_MAX_FORCE = 1.0e4
#: Bullet clamps every generalised velocity at 100 by default; rotors spin ``gear`` times
#: faster than their joint, so the clamp is raised.
MAX_COORDINATE_VELOCITY = 1.0e4
#: Force limit of the loop-closure constraints, N (PyBullet's default of 500 N is too low:
#: Cassie's achilles rods carry about 400 N standing and far more on impacts).
LOOP_MAX_FORCE = 1.0e5


class PybulletBackend(Backend):
    """The robot in PyBullet (DIRECT mode, one physics client per backend).

    Attributes:
        client: PyBullet physics client id.
        body: the robot's body id.
        floor: the floor's body id.
        loop_constraints: user-constraint ids, one per ``robot.loops``.
        bank: the rotor bank's body id (``armature="rotors"``), else None.
    """

    name = "pybullet"

    def __init__(self, robot, config: SimConfig, solver_iterations: int = 50, armature: str = "rotors") -> None:
        if armature not in ARMATURE_MODES:
            raise ValueError(f"armature must be one of {ARMATURE_MODES}, got {armature!r}")
        if int(solver_iterations) < 1:
            raise ValueError(f"solver_iterations must be >= 1, got {solver_iterations}")
        super().__init__(robot, config)
        self.armature = armature
        self.bank: int | None = None
        drives = [] if armature == "none" else [
            (a.joint, a.gear, j.armature) for a in robot.description.actuators
            for j in robot.description.joints if j.name == a.joint]
        # joints the robot leaves unlimited (+-pi in the URDF only for Pinocchio): no limit rows
        unlimited = tuple(j.name for b in robot.description.bodies if (j := b.joint) is not None
                          and j.kind == "revolute" and j.lower is None and j.upper is None)
        out_dir = os.path.join(robots.cache_root(), "backends")
        urdf_path, self.rotors = urdf_with_rotors(robot.urdf_path, drives if armature == "pairs" else [], out_dir,
                                                  unlimited)
        self._bank_urdf = None
        if armature == "rotors":
            self._bank_urdf, self.rotors = rotor_bank_urdf(robot.name, drives, out_dir)
        self._js_key: tuple[int, int] | None = None  # (resets, sim steps) of the joint states in _js
        self._js: tuple[np.ndarray, np.ndarray] | None = None
        self.client = pb.connect(pb.DIRECT)
        try:
            self._build(robot, config, urdf_path, int(solver_iterations))
        except Exception:
            pb.disconnect(physicsClientId=self.client)
            self._closed = True
            raise
        self.reset()

    def _build_world(self, config: SimConfig, solver_iterations: int) -> None:
        """Time step, gravity, solver settings and the (possibly tilted) floor of the client."""
        cid = self.client
        pb.setTimeStep(config.sim_dt, physicsClientId=cid)
        pb.setGravity(*config.gravity_vector, physicsClientId=cid)
        pb.setPhysicsEngineParameter(numSubSteps=0, numSolverIterations=solver_iterations,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self.floor = pb.createMultiBody(0.0, plane, basePosition=[0, 0, 0],
                                        baseOrientation=list(config.floor_quat_xyzw), physicsClientId=cid)
        pb.changeDynamics(self.floor, -1, lateralFriction=config.friction, restitution=0.0, rollingFriction=0.0,
                          spinningFriction=0.0, physicsClientId=cid)

    def _init_links(self, body: int, n: int) -> None:
        """Links of ``body`` (base and ``n`` links): unit friction (robot-floor friction is the
        product of the two coefficients in Bullet), no restitution or damping; their inertial
        frames (pose of the PyBullet link frame in the URDF link frame) and the base's."""
        cid = self.client
        for i in range(-1, n):
            pb.changeDynamics(body, i, lateralFriction=1.0, restitution=0.0, rollingFriction=0.0, spinningFriction=0.0,
                              linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
            if i >= 0:
                pb.changeDynamics(body, i, jointDamping=0.0, physicsClientId=cid)
        self._inertial = {i: pb.getDynamicsInfo(body, i, physicsClientId=cid)[3:5] for i in range(-1, n)}
        ipos, iorn = self._inertial[-1]
        self._base_ipos = np.asarray(ipos, dtype=float)
        self._base_irot = quat_to_matrix(np.asarray(iorn, dtype=float))

    def _build(self, robot, config: SimConfig, urdf_path: str, solver_iterations: int) -> None:
        """Populate the physics client: floor, robot, motors off, rotors, loops, snapshot."""
        cid = self.client
        plant = self.plant
        self._build_world(config, solver_iterations)
        q0 = robot.q_stand
        self.body = pb.loadURDF(urdf_path, basePosition=list(q0[:3]), baseOrientation=list(q0[3:7]),
                                useFixedBase=bool(config.fixed_base),
                                flags=pb.URDF_USE_INERTIA_FROM_FILE | (pb.URDF_USE_SELF_COLLISION
                                                                       if plant is not None and plant.self_collision else 0),
                                physicsClientId=cid)
        body = self.body
        n = pb.getNumJoints(body, physicsClientId=cid)
        link_of: dict[str, int] = {robot.base_frame: -1}
        joint_of: dict[str, int] = {}
        for i in range(n):
            info = pb.getJointInfo(body, i, physicsClientId=cid)
            link_of[info[12].decode()] = i
            if info[2] == pb.JOINT_REVOLUTE:
                joint_of[info[1].decode()] = i
        self._link_of = link_of
        self._link_name = {i: name for name, i in link_of.items()}
        self._init_links(body, n)

        # joints: Pinocchio index <-> PyBullet index, by name
        model = robot.model
        names = [model.names[j] for j in range(2, model.njoints)]
        missing = [j for j in names if j not in joint_of]
        if missing:
            raise ValueError(f"joints {missing} of the Pinocchio model are not revolute joints of {robot.urdf_path}")
        self._pb_joints = [joint_of[j] for j in names]
        self._pin_q = np.array([model.joints[model.getJointId(j)].idx_q for j in names])
        self._pin_v = np.array([model.joints[model.getJointId(j)].idx_v for j in names])
        pos = {j: k for k, j in enumerate(names)}  # position in the PyBullet joint list
        self._act_pos = np.array([pos[j] for j in robot.actuated_joints])
        # springs and joint damping (torques applied by this backend)
        self._stiffness = np.zeros(len(names))
        self._spring_ref = np.zeros(len(names))
        self._damping = np.zeros(len(names))
        for j in robot.description.joints:
            if j.name in pos:
                k = pos[j.name]
                self._stiffness[k], self._spring_ref[k], self._damping[k] = j.stiffness, j.spring_ref, j.damping
        self.armature_ignored = {} if self.armature != "none" else {
            j.name: j.armature for j in robot.description.joints if j.armature}
        if self.armature_ignored:
            log.info("pybullet without armature: ignoring %s", self.armature_ignored)
        moving = sorted(joint_of.values())  # robot joints and rotors (fixed joints have no motor)
        # velocity motors off, except as Coulomb friction (a zero-velocity motor of force limit
        # frictionloss) where the plant has joint friction
        friction = {joint_of[j.name]: j.frictionloss for j in robot.description.joints if j.name in joint_of}
        pb.setJointMotorControlArray(body, moving, pb.VELOCITY_CONTROL, targetVelocities=[0.0] * len(moving),
                                     forces=[float(friction.get(i, 0.0)) for i in moving], physicsClientId=cid)
        # rotors: qdot_rotor = ratio * qdot_joint (Bullet's gear row is qdot_a + gearRatio * qdot_b = 0),
        # on the robot itself (pairs) or on the rotor bank
        rotor_body, rotor_joint_of = body, joint_of
        if self._bank_urdf is not None:
            rotor_body = self.bank = self._load_bank()
            rotor_joint_of = {pb.getJointInfo(rotor_body, i, physicsClientId=cid)[1].decode(): i
                              for i in range(pb.getNumJoints(rotor_body, physicsClientId=cid))}
        self._rotor_body = rotor_body
        self._rotor_joints = [rotor_joint_of[r.joint] for r in self.rotors]
        self._rotor_driven = np.array([pos[r.driven] for r in self.rotors], dtype=int)
        self._rotor_ratio = np.array([r.ratio for r in self.rotors])
        self.gear_constraints = []
        for r, j in zip(self.rotors, self._rotor_joints):  # (a link's index is its joint's)
            c = pb.createConstraint(rotor_body, j, body, link_of[self.robot.description.body_of_joint(r.driven).name],
                                    pb.JOINT_GEAR, [1, 0, 0], [0, 0, 0], [0, 0, 0], physicsClientId=cid)
            pb.changeConstraint(c, gearRatio=-r.ratio, maxForce=GEAR_MAX_FORCE, physicsClientId=cid)
            self.gear_constraints.append(c)

        # loop closures
        self.loop_constraints = []
        for lc in robot.loops:
            l1, l2 = link_of[lc.body1], link_of[lc.body2]
            p1 = self._urdf_to_inertial(l1, lc.point1)
            p2 = self._urdf_to_inertial(l2, lc.point2)
            c = pb.createConstraint(body, l1, body, l2, pb.JOINT_POINT2POINT, [0, 0, 0], list(p1), list(p2),
                                    physicsClientId=cid)
            pb.changeConstraint(c, maxForce=LOOP_MAX_FORCE, physicsClientId=cid)
            if plant is not None and plant.pybullet_loop_erp is not None:  # loop compliance
                pb.changeConstraint(c, erp=plant.pybullet_loop_erp, physicsClientId=cid)
            self.loop_constraints.append(c)

        # contact spheres: link -> [(name, centre in the link's inertial frame)]
        self._spheres: dict[int, list[tuple[str, np.ndarray]]] = {}
        for c in robot.contacts:
            link = link_of[c.body]
            centre = self._urdf_to_inertial(link, np.asarray(c.point) + c.radius * np.asarray(c.up))
            self._spheres.setdefault(link, []).append((c.name, centre))

        if plant is not None and plant.pybullet_contact is not None:  # soft contacts
            k, dmp = plant.pybullet_contact
            for link in self._spheres:
                pb.changeDynamics(body, link, contactStiffness=k, contactDamping=dmp, physicsClientId=cid)
        if plant is not None and plant.self_collision:  # leg-leg collisions only
            limb = limb_of(robot.description)
            names = sorted(link_of, key=link_of.get)
            pairs = 0
            for ia, a in enumerate(names):
                for b in names[ia + 1:]:
                    other_limb = a in limb and b in limb and limb[a] != limb[b]
                    pb.setCollisionFilterPair(body, body, link_of[a], link_of[b], int(other_limb), physicsClientId=cid)
                    pairs += other_limb
            log.info("pybullet: self collision on between %d link pairs of different limbs", pairs)

        # one call on one link sets the whole multibody's clamp; combined with other
        # changeDynamics arguments on every link it destabilised the robot in tests
        pb.changeDynamics(body, -1, maxJointVelocity=MAX_COORDINATE_VELOCITY, physicsClientId=cid)
        self._quat_ref = np.array(q0[3:7], dtype=float)
        self._snapshot = pb.saveState(physicsClientId=cid)
        log.info("pybullet backend: %s, %d joints, dt %g s x %d, slope %g rad about %s, fixed base %s, "
                 "%d solver iterations", robot.name, len(names), config.sim_dt, self._substeps, config.slope,
                 config.slope_axis, config.fixed_base, solver_iterations)

    def _load_bank(self) -> int:
        """The rotor bank (fixed base, no collision shapes, no damping, motors off); its body id."""
        cid = self.client
        bank = pb.loadURDF(self._bank_urdf, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        n = pb.getNumJoints(bank, physicsClientId=cid)
        for i in range(-1, n):
            pb.changeDynamics(bank, i, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
            if i >= 0:
                pb.changeDynamics(bank, i, jointDamping=0.0, physicsClientId=cid)
        pb.setJointMotorControlArray(bank, list(range(n)), pb.VELOCITY_CONTROL, targetVelocities=[0.0] * n,
                                     forces=[0.0] * n, physicsClientId=cid)
        pb.changeDynamics(bank, -1, maxJointVelocity=MAX_COORDINATE_VELOCITY, physicsClientId=cid)
        return bank

    # ------------------------------------------------------------------ frames
    def _urdf_to_inertial(self, link: int, p: np.ndarray) -> np.ndarray:
        """A point (3,) in the URDF frame of ``link`` -> in its PyBullet (inertial) frame."""
        ipos, iorn = self._inertial[link]
        rot = quat_to_matrix(np.asarray(iorn, dtype=float))
        return rot.T @ (np.asarray(p, dtype=float) - np.asarray(ipos, dtype=float))

    # ------------------------------------------------------------------ hooks
    def _engine_reset(self, q: np.ndarray, v: np.ndarray) -> None:
        cid, body = self.client, self.body
        self._js_key = None
        pb.restoreState(self._snapshot, physicsClientId=cid)
        rot = quat_to_matrix(q[3:7])
        com_offset = rot @ self._base_ipos                     # pelvis origin -> pelvis COM, world
        pos = q[:3] + com_offset
        orn = quat_mul_xyzw(q[3:7], self._inertial[-1][1])
        pb.resetBasePositionAndOrientation(body, list(pos), list(orn), physicsClientId=cid)
        w = rot @ v[3:6]
        lin = rot @ v[:3] + cross3(w, com_offset)
        pb.resetBaseVelocity(body, list(lin), list(w), physicsClientId=cid)
        qj, vj = q[self._pin_q], v[self._pin_v]
        for k, j in enumerate(self._pb_joints):
            pb.resetJointState(body, j, float(qj[k]), float(vj[k]), physicsClientId=cid)
        for k, j in enumerate(self._rotor_joints):
            d = self._rotor_driven[k]
            g = self._rotor_ratio[k]
            pb.resetJointState(self._rotor_body, j, float(g * qj[d]), float(g * vj[d]), physicsClientId=cid)
        self._quat_ref = q[3:7].copy()

    def _joint_states(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions, rates) of the robot joints (PyBullet order), read once per physics step:
        the read of a tick's state and the next tick's first substep share one ``getJointStates``
        (read-only arrays)."""
        key = (self._n_resets, self._n_sim_steps)
        if self._js_key != key:
            st = pb.getJointStates(self.body, self._pb_joints, physicsClientId=self.client)
            qj, vj = np.array([s[0] for s in st]), np.array([s[1] for s in st])
            qj.flags.writeable = vj.flags.writeable = False
            self._js, self._js_key = (qj, vj), key
        return self._js

    def _engine_substep(self, tau: np.ndarray, force: np.ndarray) -> None:
        cid, body = self.client, self.body
        qj, vj = self._joint_states()
        torque = -self._stiffness * (qj - self._spring_ref) - self._damping * vj
        torque[self._act_pos] += tau
        pb.setJointMotorControlArray(body, self._pb_joints, pb.TORQUE_CONTROL, forces=torque.tolist(),
                                     physicsClientId=cid)
        if np.any(force):
            com = pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
            pb.applyExternalForce(body, -1, force.tolist(), com, pb.WORLD_FRAME, physicsClientId=cid)
        pb.stepSimulation(physicsClientId=cid)

    def _engine_state(self) -> tuple[np.ndarray, np.ndarray]:
        cid, body = self.client, self.body
        pos_c, orn_c = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        rot_c = quat_to_matrix(np.asarray(orn_c, dtype=float))
        rot = rot_c @ self._base_irot.T                         # pelvis frame orientation
        com_offset = rot @ self._base_ipos
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        q[:3] = np.asarray(pos_c) - com_offset
        q[3:7] = matrix_to_quat(rot, self._quat_ref)  # the hemisphere of the quaternion given to reset()
        if self.config.fixed_base:
            v[:6] = 0.0
        else:
            lin_c, ang = pb.getBaseVelocity(body, physicsClientId=cid)
            ang = np.asarray(ang, dtype=float)
            lin = np.asarray(lin_c, dtype=float) - cross3(ang, com_offset)
            v[:3] = rot.T @ lin
            v[3:6] = rot.T @ ang
        qj, vj = self._joint_states()
        q[self._pin_q] = qj
        v[self._pin_v] = vj
        return q, v

    def _engine_floor_contacts(self) -> list[FloorContact]:
        points = pb.getContactPoints(bodyA=self.body, bodyB=self.floor, physicsClientId=self.client)
        out = []
        link_poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for p in points:
            # p: flag, bodyA, bodyB, linkA, linkB, posOnA, posOnB, normalOnB (B -> A), distance,
            #    normalForce, friction1, frictionDir1, friction2, frictionDir2
            link = p[3]
            on_a = np.asarray(p[5], dtype=float)
            spheres = self._spheres.get(link, [])
            name = None
            if len(spheres) == 1:
                name = spheres[0][0]
            elif spheres:  # several spheres on one link (toe and heel): the nearest centre
                if link not in link_poses:
                    st = pb.getLinkState(self.body, link, computeForwardKinematics=True, physicsClientId=self.client)
                    link_poses[link] = (np.asarray(st[0]), quat_to_matrix(np.asarray(st[1], dtype=float)))
                pos, rot = link_poses[link]
                name = min(spheres, key=lambda s: float(np.linalg.norm(pos + rot @ s[1] - on_a)))[0]
            normal = np.asarray(p[7], dtype=float)
            force = p[9] * normal + p[10] * np.asarray(p[11]) + p[12] * np.asarray(p[13])
            out.append(FloorContact(self._link_name[link], name, on_a, normal, float(p[9]), force))
        return out

    def _engine_close(self) -> None:
        try:
            pb.disconnect(physicsClientId=self.client)
        except pb.error:  # already disconnected
            pass
