"""A whole-body controller assembled from a robot model: tasks, contacts, loops, QP.

Nothing here is specific to one robot: the :class:`robots.RobotModel` supplies the names
(actuators, springs, loops, feet and their contact points, base frame). Feet with two
contact points become line contacts (front point first), feet with one point become point
contacts, feet with more become flat (wrench) contacts at their ``<foot>-sole`` frame,
sized by the points' extent in the foot frame (sole assumed parallel to its x-y plane).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from robots import RobotModel

from .constraints import JointLock, JointServo, LoopClosure
from .contacts import Contact, FlatContact, LineContact, PointContact
from .held import HeldJoints, check_gains
from .kinematics import KinematicsCache
from .qp import QPResult, QPWeights, TaskSpaceQP
from .tasks import ComTask, FrameOrientationTask, FramePositionTask, JointTask

log = logging.getLogger(__name__)


#: the per-foot minimum normal force is at most this fraction of the foot's share of the weight
MIN_FORCE_WEIGHT_FRACTION = 0.25


@dataclass
class Gains:
    kp: float | tuple
    kd: float | tuple
    weight: float | tuple = 1.0


@dataclass
class WbcConfig:
    """Gains and weights of the whole-body controller (SI units, per task)."""

    com: Gains = field(default_factory=lambda: Gains(100.0, 20.0, 10.0))
    base_orientation: Gains = field(default_factory=lambda: Gains(200.0, 30.0, 5.0))
    swing_foot: Gains = field(default_factory=lambda: Gains(400.0, 40.0, 10.0))
    swing_foot_orientation: Gains = field(default_factory=lambda: Gains(200.0, 20.0, (0.05, 1.0, 0.05)))
    posture: Gains = field(default_factory=lambda: Gains(50.0, 10.0, 0.01))
    # Hip-yaw outputs (the leg joint nearest the base with a vertical axis, one per foot): off
    # (weight 0) unless a caller sets their references, as the walking controller does.
    leg_yaw: Gains = field(default_factory=lambda: Gains(200.0, 25.0, 0.0))
    mu: float = 0.8
    # N per stance foot: a foot the QP unloads lifts off in the simulator. Capped at a quarter
    # of the foot's share of the weight (m g / number of feet / 4), so a light robot's stance
    # stays feasible (Bolt weighs 12 N); the cap is above 20 N for Cassie and the G1.
    contact_min_force: float = 20.0
    contact_kd: float = 0.0
    # The centre-of-pressure rectangle of a flat foot, as a fraction of its contact points' extent
    # (1: the CoP may reach the outermost points, where the plant's sole starts to tip).
    cop_scale: float = 1.0
    # Baumgarte gains of the loop closures. Zero: the QP keeps the measured loop as it is
    # (J vdot + Jdot v = 0) instead of closing its error. A plant's loop stretches under load
    # (a soft achilles rod: 3-8 mm); closing that measured error asks the model for an
    # acceleration the plant never makes, and with 400 / 40 a randomized plant with soft
    # loops (robots.draw_plant(4, factors="loop_compliance")) pitched its pelvis 14.8 deg while
    # standing (2.4 deg with 0 / 0).
    loop_kp: float = 0.0
    loop_kd: float = 0.0
    spring_kd: float = 120.0  # QP-side damping of spring rates: removes the leg-spring bounce
    rigid_springs: bool = True
    # The joint damping the QP's dynamics assume, x the model's (``-D v``). A plant's damping is
    # known only within a range (the randomized plants': x 0.5-1.5); a QP that counts on more
    # damping than the plant has drives the joints with a dissipation that is not there.
    model_damping_scale: float = 1.0
    weights: QPWeights = field(default_factory=QPWeights)
    # An orientation task on a second body (a humanoid's torso above its waist): its frame (None:
    # no task) and gains; its reference is the base's, times the body's standing orientation
    # relative to the base (WholeBodyController.set_torso_reference).
    torso_frame: str | None = None
    torso_orientation: Gains = field(default_factory=lambda: Gains(300.0, 35.0, 5.0))
    # Joints held by a stiff joint PD outside the QP (wbc.held.HeldJoints): actuated-joint glob
    # -> (kp N m/rad, kd N m s/rad), first match wins; empty: the QP drives every motor.
    held_joints: dict = field(default_factory=dict)
    # How the QP sees them (wbc.held): "torque", their PD torques as known torques in its
    # dynamics; "acceleration", their accelerations prescribed (held_acceleration: kp 1/s^2,
    # kd 1/s), their torques its own unbounded constraint forces (not sent: the PD's are).
    held_mode: str = "torque"
    held_acceleration: tuple = (0.0, 0.0)

    def __post_init__(self) -> None:
        """Every gain, weight and limit finite and in range (one ValueError naming it)."""
        def numbers(value) -> list:
            items = list(value) if isinstance(value, (tuple, list, np.ndarray)) else [value]
            if not items or not all(isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)
                                    and np.isfinite(x) for x in items):
                return []
            return items

        if self.torso_frame is not None and (not isinstance(self.torso_frame, str) or not self.torso_frame):
            raise ValueError(f"torso_frame must be a frame name or None, got {self.torso_frame!r}")
        for name in ("com", "base_orientation", "swing_foot", "swing_foot_orientation", "posture", "leg_yaw",
                     "torso_orientation"):
            gains = getattr(self, name)
            if not isinstance(gains, Gains):
                raise ValueError(f"{name} must be Gains(kp, kd, weight), got {gains!r}")
            for part in ("kp", "kd", "weight"):
                values = numbers(getattr(gains, part))
                if not values or min(values) < 0:
                    raise ValueError(f"{name}.{part} must be finite numbers >= 0, got {getattr(gains, part)!r}")
        if not (isinstance(self.cop_scale, (int, float)) and 0 < self.cop_scale <= 1):
            raise ValueError(f"cop_scale must be in (0, 1], got {self.cop_scale!r}")
        for name in ("mu", "contact_min_force", "contact_kd", "loop_kp", "loop_kd", "spring_kd", "model_damping_scale"):
            values = numbers(getattr(self, name))
            if len(values) != 1 or values[0] < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not self.mu > 0:
            raise ValueError(f"mu must be > 0, got {self.mu!r}")
        if not isinstance(self.held_joints, dict):
            raise ValueError(f"held_joints must be a table joint glob -> (kp, kd), got {self.held_joints!r}")
        for pat, value in self.held_joints.items():
            check_gains(pat, value)
        if self.held_mode not in ("torque", "acceleration"):
            raise ValueError(f"held_mode must be 'torque' or 'acceleration', got {self.held_mode!r}")
        check_gains("held_acceleration", self.held_acceleration)
        if not isinstance(self.weights, QPWeights):
            raise ValueError(f"weights must be a QPWeights, got {self.weights!r}")
        self.weights.check()


def leg_chain(robot: RobotModel, foot: str) -> list[int]:
    """Pinocchio joint ids from ``foot``'s body up to (not including) the root, nearest first."""
    model = robot.model
    body = next(c.body for c in robot.contacts if c.foot == foot)
    joint = model.frames[model.getFrameId(body)].parentJoint
    chain = []
    while joint > 0:
        chain.append(joint)
        joint = model.parents[joint]
    return chain


def joint_axis(model: pin.Model, data: pin.Data, joint: int) -> np.ndarray:
    """(3,) world axis of the 1-DOF ``joint`` (its Jacobian column, after a Jacobian pass)."""
    return pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[3:, model.joints[joint].idx_v]


def leg_yaw_joints(robot: RobotModel, cache: KinematicsCache) -> dict[str, tuple[str, float]]:
    """foot -> (joint, sign): each leg's yaw joint and the sign of its axis along world z.

    The yaw joint of a leg is the actuated 1-DOF joint nearest the base, on the chain from
    the base to the foot, whose axis is vertical (``|axis . z| > 0.9``) in the pose of
    ``cache`` (call it at the standing pose). Turning it by ``dq`` turns the foot relative to
    the base by ``sign * dq`` about z. Feet without one are left out.
    """
    model = robot.model
    actuated = set(robot.actuated_joints)
    out: dict[str, tuple[str, float]] = {}
    for foot in robot.feet:
        for joint in reversed(leg_chain(robot, foot)):  # from the base down
            if model.names[joint] in actuated and model.joints[joint].nv == 1:
                axis = joint_axis(model, cache.data, joint)
                if abs(axis[2]) > 0.9 * np.linalg.norm(axis) > 0:
                    out[foot] = (model.names[joint], float(np.sign(axis[2])))
                    break
    return out


class WholeBodyController:
    """TSC-QP controller of one robot. Call :meth:`compute` once per control tick.

    Attributes:
        cache: the tick's Pinocchio terms.
        qp: the :class:`~wbc.qp.TaskSpaceQP`.
        com, base_orientation, posture: tasks (references set by the caller).
        swing_position, swing_orientation: per-foot tasks, active only while that foot swings.
        held: the joints held by a PD outside the QP (:class:`wbc.held.HeldJoints`; empty
            without ``config.held_joints``): zero-torque motors of the QP whose PD torques
            enter its dynamics as known torques and are added to its torques; their posture
            rows have weight 0.
    """

    def __init__(self, robot: RobotModel, config: WbcConfig | None = None) -> None:
        self.robot = robot
        self.config = cfg = config or WbcConfig()
        model = robot.model
        self.cache = KinematicsCache(model)
        self.cache.update(robot.q_stand, np.zeros(model.nv))
        constraints = [LoopClosure(lc.name, f"{lc.name}-a", f"{lc.name}-b", cfg.loop_kp, cfg.loop_kd)
                       .with_basis_from(self.cache) for lc in robot.loops]
        self.springs: JointLock | None = None
        if cfg.rigid_springs and robot.spring_joints:
            self.springs = JointLock(model, robot.spring_joints, kd=cfg.spring_kd, name="springs")
            constraints.append(self.springs)
        self.contacts: dict[str, Contact] = {}
        weight_share = robot.total_mass * 9.81 / max(len(robot.feet), 1)
        foot_min_force = min(cfg.contact_min_force, MIN_FORCE_WEIGHT_FRACTION * weight_share)
        for foot, points in robot.feet.items():
            fmin = foot_min_force / max(len(points), 1)
            if len(points) == 2:
                self.contacts[foot] = LineContact(points[0], points[1], cfg.mu, cfg.contact_kd, name=foot,
                                                  f_min=fmin)
            elif len(points) == 1:
                self.contacts[foot] = PointContact(points[0], cfg.mu, cfg.contact_kd, name=foot, f_min=fmin)
            else:  # a flat sole: wrench at the sole centre, CoP inside the points' rectangle
                pts = np.array([c.point for c in robot.contacts if c.foot == foot])
                half = cfg.cop_scale * (pts.max(axis=0) - pts.min(axis=0)) / 2
                self.contacts[foot] = FlatContact(f"{foot}-sole", half[0], half[1], cfg.mu, cfg.contact_kd, name=foot,
                                                  f_min=foot_min_force)
        self.com = ComTask(cfg.com.kp, cfg.com.kd, cfg.com.weight)
        self.base_orientation = FrameOrientationTask(robot.base_frame, cfg.base_orientation.kp,
                                                     cfg.base_orientation.kd, cfg.base_orientation.weight,
                                                     name="base-orientation")
        self.posture = JointTask(model, robot.actuated_joints, cfg.posture.kp, cfg.posture.kd, cfg.posture.weight)
        self.held = HeldJoints(robot.actuated_joints, [robot.joint_q_index(j) for j in robot.actuated_joints],
                               robot.actuated_v_indices, robot.torque_limit, cfg.held_joints)
        self.posture.weight[self.held.motors] = 0.0  # (the posture task's rows are the motors, in order)
        self._zero_mask = np.zeros(robot.nu, dtype=bool)
        self.swing_position = {f: FramePositionTask(f"{f}-sole", cfg.swing_foot.kp, cfg.swing_foot.kd,
                                                    cfg.swing_foot.weight, name=f"{f}-swing")
                               for f in robot.feet}
        body_of = {c.foot: c.body for c in robot.contacts}
        self.swing_orientation = {f: FrameOrientationTask(body_of[f], cfg.swing_foot_orientation.kp,
                                                          cfg.swing_foot_orientation.kd,
                                                          cfg.swing_foot_orientation.weight,
                                                          name=f"{f}-swing-orientation")
                                  for f in robot.feet}
        #: foot -> (yaw joint, axis sign); the ``leg_yaw`` task has one row per entry, in this order
        self.leg_yaw_joints = leg_yaw_joints(robot, self.cache)
        tasks = [self.com, self.base_orientation, self.posture, *self.swing_position.values(),
                 *self.swing_orientation.values()]
        #: orientation task of ``config.torso_frame`` (None without one)
        self.torso_orientation: FrameOrientationTask | None = None
        if cfg.torso_frame is not None:
            if not model.existFrame(cfg.torso_frame):
                raise ValueError(f"torso_frame: no frame {cfg.torso_frame!r} in the model")
            g = cfg.torso_orientation
            self.torso_orientation = FrameOrientationTask(cfg.torso_frame, g.kp, g.kd, g.weight, name="torso-orientation")
            base0 = self.cache.placement(self.cache.frame_id(robot.base_frame)).rotation
            torso0 = self.cache.placement(self.cache.frame_id(cfg.torso_frame)).rotation
            self._torso_in_base = base0.T @ torso0  # (3, 3) standing orientation relative to the base
            tasks.append(self.torso_orientation)
        self.leg_yaw: JointTask | None = None
        if self.leg_yaw_joints:
            self.leg_yaw = JointTask(model, [j for j, _ in self.leg_yaw_joints.values()], cfg.leg_yaw.kp,
                                     cfg.leg_yaw.kd, cfg.leg_yaw.weight, name="leg-yaw")
            self.leg_yaw.active = bool(np.any(self.leg_yaw.weight > 0))
            tasks.append(self.leg_yaw)
        if len(self.held) and cfg.held_mode == "acceleration":
            constraints.append(JointServo(model, self.held.iq, self.held.iv, self.held.q_ref,
                                          *cfg.held_acceleration, name="held-joints"))
        self.qp = TaskSpaceQP(model.nv, robot.actuated_v_indices, robot.torque_limit, tasks,
                              list(self.contacts.values()), constraints,
                              damping=model.damping * cfg.model_damping_scale,
                              weights=cfg.weights)
        self.reset_references(robot.q_stand)
        self.set_zero_torque(np.zeros(robot.nu, dtype=bool))
        self.set_stance(set(robot.feet))
        self.timings: dict[str, float] = {}

    def reset_references(self, q: np.ndarray) -> None:
        """Hold the pose q: COM, base orientation and posture references from q (nq,)."""
        self.cache.update(q, np.zeros(self.robot.model.nv))
        self.com.set_reference(self.cache.com.copy(), np.zeros(3), np.zeros(3))
        fid = self.cache.frame_id(self.robot.base_frame)
        self.base_orientation.set_reference(self.cache.placement(fid).rotation.copy(), np.zeros(3), np.zeros(3))
        self.posture.set_reference(q[self.posture.iq].copy())
        self.held.set_reference(q)
        if self.torso_orientation is not None:
            self.set_torso_reference(self.cache.placement(fid).rotation, np.zeros(3))
        if self.leg_yaw is not None:
            self.leg_yaw.set_reference(q[self.leg_yaw.iq].copy())
        self.qp.tau_prev[:] = 0.0

    def equilibrium_configuration(self, q: np.ndarray, iterations: int = 6) -> np.ndarray:
        """q (nq,) with the springs deflected as they are at rest under this controller.

        The controller holds the springs rigid; a robot started with unloaded springs sags
        and bounces until they carry the load. This deflects each spring by the torque the
        QP asks of it (``q_s = q_ref - lambda_s / K``) and puts the feet back on the floor,
        a few times over. Call before :meth:`reset_references` and the simulator reset.
        """
        if self.springs is None:
            return q.copy()
        stiffness = self.robot.spring_stiffness
        idx = [self.robot.joint_q_index(j) for j in self.robot.spring_joints]
        ref = np.array([j.spring_ref for j in self.robot.description.springs])
        q = q.copy()
        for _ in range(iterations):
            self.reset_references(q)
            self.cache.update(q, np.zeros(self.robot.model.nv))
            res = self.qp.solve(self.cache, self._known_torque(None, None)[0])
            if not res.solved:
                raise RuntimeError(f"equilibrium: QP failed ({res.status})")
            q[idx] = ref - res.constraint_forces[self.springs.name] / stiffness  # lambda = -K (q - ref)
            q = self.robot.stand_on_floor(q)
        self.qp.tau_prev[:] = 0.0
        return q

    def set_stance(self, stance: set[str]) -> None:
        """Feet in contact; the others get their swing tasks."""
        unknown = stance - set(self.contacts)
        if unknown:
            raise ValueError(f"unknown feet {sorted(unknown)}; feet: {sorted(self.contacts)}")
        for foot, c in self.contacts.items():
            c.active = foot in stance
            self.swing_position[foot].active = foot not in stance
            self.swing_orientation[foot].active = foot not in stance

    @property
    def qp_failures(self) -> int:
        """QP solves that failed so far (the fallback torques were used)."""
        return self.qp.failures

    @property
    def qp_relaxed(self) -> int:
        """QP solves that failed and were solved relaxed (see :mod:`wbc.qp`) so far."""
        return self.qp.relaxed

    def qp_diagnostics(self) -> dict:
        """The QP's relaxed solves and failures, with the rows they named
        (:meth:`wbc.relaxation.QPDiagnostics.to_dict`)."""
        return self.qp.diagnostics.to_dict()

    def set_zero_torque(self, motors: np.ndarray) -> None:
        """Motors (nu,) bool whose torque the QP holds at zero (e.g. a passive stance ankle); the
        held motors (:attr:`held`) stay zero-torque motors of the QP whatever the mask."""
        motors = np.asarray(motors, dtype=bool)
        if motors.shape != (self.robot.nu,):
            raise ValueError(f"zero-torque mask must be ({self.robot.nu},), got shape {motors.shape}")
        np.logical_or(motors, self.held.mask, out=self._zero_mask)
        self.qp.set_zero_torque(self._zero_mask)

    def set_com_weight(self, weight, axes: slice | tuple[int, ...] = slice(None)) -> None:
        """Weight of the COM task on ``axes`` (world x, y, z; default all): a number or one per axis."""
        self.com.weight[axes] = weight

    def set_orientation_weights(self, base=None, swing=None) -> None:
        """Weights (3,) per world axis (roll, pitch, yaw rows) of the base orientation task
        (``base``) and of every swing foot's orientation task (``swing``); None leaves one as it is."""
        if base is not None:
            self.base_orientation.weight[:] = base
        if swing is not None:
            for task in self.swing_orientation.values():
                task.weight[:] = swing

    def set_torso_reference(self, base_rotation: np.ndarray, omega: np.ndarray) -> None:
        """The torso task's reference from the base's: ``R_ref = R_base_ref R_0`` ((3, 3); ``R_0`` the
        torso's standing orientation relative to the base) and angular velocity ``omega`` (3,);
        no-op without a torso task."""
        if self.torso_orientation is not None:
            self.torso_orientation.set_reference(base_rotation @ self._torso_in_base, omega, np.zeros(3))

    def set_leg_yaw(self, targets: np.ndarray, weights: np.ndarray) -> None:
        """References (k,) rad and weights (k,) of the hip-yaw task (one entry per
        :attr:`leg_yaw_joints` item, in its order); no-op without a hip-yaw task."""
        if self.leg_yaw is None:
            return
        self.leg_yaw.target[:] = targets
        self.leg_yaw.weight[:] = weights

    def solve(self, q: np.ndarray | None = None, v: np.ndarray | None = None) -> QPResult:
        """The QP at the state the cache holds (``cache.update`` it first).

        ``q`` (nq,), ``v`` (nv,): that state, for the passive spring torques of a controller
        model with compliant springs (without them the QP gets none).
        """
        known, tau_h = self._known_torque(q, v)
        return self._with_held(self.qp.solve(self.cache, known), tau_h)

    def _known_torque(self, q: np.ndarray | None, v: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        """((nv,) generalised torques the QP is told, or None; (k,) held PD torques, or None): the
        passive spring torques (with ``q``, ``v``) and the held joints' PD torques at the cache's state."""
        known = None if q is None else self.passive_torque(q, v)
        if not len(self.held):
            return known, None
        tau_h = self.held.torque(self.cache.q, self.cache.v)
        if self.config.held_mode == "acceleration":
            return known, tau_h
        held = self.held.generalized(tau_h, self.robot.model.nv)
        return (held if known is None else known + held), tau_h

    def _with_held(self, res: QPResult, tau_h: np.ndarray | None) -> QPResult:
        """``res`` with the held joints' PD torques in its torque vector (the QP's are 0 there)."""
        if tau_h is not None:
            res.tau = res.tau + self.held.motor_torques(tau_h)
        return res

    def passive_torque(self, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """(nv,) spring torques when the springs are compliant in the controller's model, else None."""
        if self.config.rigid_springs or not self.robot.spring_joints:
            return None
        return self.robot.spring_torques(q, v)

    def compute(self, q: np.ndarray, v: np.ndarray) -> QPResult:
        """Torques (nu,) for the state ``q`` (nq,), ``v`` (nv,) (in the result, with forces)."""
        t0 = time.perf_counter()
        self.cache.update(q, v)
        t1 = time.perf_counter()
        known, tau_h = self._known_torque(q, v)
        res = self._with_held(self.qp.solve(self.cache, known), tau_h)
        res.timings["pinocchio"] = t1 - t0
        self.timings = res.timings
        return res
