"""The robot model object shared by the controller (Pinocchio) and the simulators.

:class:`RobotModel` bundles the generated engine files (MJCF, URDF), the Pinocchio model
with its loop-closure constraint models, and the names a controller or backend needs:
actuators, springs, passive joints, contact points, the base frame and a standing pose.

Index conventions (Pinocchio, free-flyer root): ``q = [x y z qx qy qz qw, joints]`` (nq,),
``v = [v_lin v_ang (base frame), joint rates]`` (nv,).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import kinematics
from .description import ContactPoint, LoopClosure, RobotDescription

log = logging.getLogger(__name__)


@dataclass
class RobotModel:
    """Everything stepwise knows about one robot (one variant).

    Attributes:
        name: robot name (with the variant, e.g. ``cassie+payload10``).
        description: the engine-neutral source description.
        mjcf_path: generated MJCF (MuJoCo; also loadable by Pinocchio).
        urdf_path: generated URDF (PyBullet); loops are in ``loops``.
        model: Pinocchio model (from the MJCF), with frames added for loop and contact points.
        loop_constraints: Pinocchio ``PointAnchorConstraintModel`` per loop closure.
        q_stand: (nq,) standing configuration, loops closed, feet flat on the floor.
    """

    name: str
    description: RobotDescription
    mjcf_path: str
    urdf_path: str
    model: pin.Model
    loop_constraints: list
    q_stand: np.ndarray
    cache_dir: str = ""
    stand_free_joints: list[str] = field(default_factory=list)
    #: the randomized plant this model simulates (a :class:`robots.PlantDraw`), None if nominal
    plant: object = None
    _data: pin.Data | None = field(default=None, repr=False)

    # ---------------------------------------------------------------- names
    @property
    def loops(self) -> list[LoopClosure]:
        return self.description.loops

    @property
    def contacts(self) -> list[ContactPoint]:
        return self.description.contacts

    @property
    def base_frame(self) -> str:
        return self.description.base_frame

    @property
    def actuated_joints(self) -> list[str]:
        """Joint names in the order of the torque vector (nu,)."""
        return [a.joint for a in self.description.actuators]

    @property
    def nu(self) -> int:
        return len(self.description.actuators)

    @property
    def gear(self) -> np.ndarray:
        """(nu,) gear ratios."""
        return np.array([a.gear for a in self.description.actuators])

    @property
    def torque_limit(self) -> np.ndarray:
        """(nu,) joint-side torque limits, N m."""
        return np.array([a.joint_limit for a in self.description.actuators])

    @property
    def spring_joints(self) -> list[str]:
        return [j.name for j in self.description.springs]

    @property
    def spring_stiffness(self) -> np.ndarray:
        return np.array([j.stiffness for j in self.description.springs])

    @property
    def spring_damping(self) -> np.ndarray:
        return np.array([j.damping for j in self.description.springs])

    @property
    def passive_joints(self) -> list[str]:
        act = set(self.actuated_joints)
        return [j.name for j in self.description.joints if j.name not in act]

    @property
    def feet(self) -> dict[str, list[str]]:
        """Foot name -> names of its contact-point frames (e.g. ``{"left": ["left-toe", "left-heel"]}``).

        Each foot also has a frame ``<foot>-sole`` at the mean of its contact points.
        """
        out: dict[str, list[str]] = {}
        for c in self.contacts:
            out.setdefault(c.foot, []).append(c.name)
        return out

    @property
    def total_mass(self) -> float:
        return float(pin.computeTotalMass(self.model))

    def _joint(self, joint: str):
        jid = self.model.getJointId(joint)
        if jid >= self.model.njoints:
            raise KeyError(f"robot {self.name!r} has no moving joint {joint!r}")
        return self.model.joints[jid]

    def joint_q_index(self, joint: str) -> int:
        """Index in q of a 1-DOF joint."""
        return int(self._joint(joint).idx_q)

    def joint_v_index(self, joint: str) -> int:
        """Index in v of a 1-DOF joint."""
        return int(self._joint(joint).idx_v)

    @property
    def actuated_v_indices(self) -> np.ndarray:
        """(nu,) v indices of the actuated joints; ``S = I[actuated_v_indices]`` selects them."""
        return np.array([self.joint_v_index(j) for j in self.actuated_joints])

    @property
    def spring_v_indices(self) -> np.ndarray:
        return np.array([self.joint_v_index(j) for j in self.spring_joints], dtype=int)

    # ---------------------------------------------------------------- kinematics
    @property
    def data(self) -> pin.Data:
        if self._data is None:
            self._data = self.model.createData()
        return self._data

    def loop_residual(self, q: np.ndarray) -> np.ndarray:
        """(3 * n_loops,) world-frame gaps of the loop closures at q, m."""
        m, d = self.model, self.data
        pin.framesForwardKinematics(m, d, q)
        return np.concatenate([
            kinematics.frame_position(m, d, f"{lc.name}-a") - kinematics.frame_position(m, d, f"{lc.name}-b")
            for lc in self.loops
        ]) if self.loops else np.zeros(0)

    def loop_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(3 * n_loops, nv) Jacobian of :meth:`loop_residual`."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        rows = []
        for lc in self.loops:
            ja = pin.getFrameJacobian(m, d, m.getFrameId(f"{lc.name}-a"), pin.LOCAL_WORLD_ALIGNED)[:3]
            jb = pin.getFrameJacobian(m, d, m.getFrameId(f"{lc.name}-b"), pin.LOCAL_WORLD_ALIGNED)[:3]
            rows.append(ja - jb)
        return np.vstack(rows) if rows else np.zeros((0, m.nv))

    def mobility(self, q: np.ndarray | None = None) -> int:
        """Independent DOF: nv minus the rank of the loop Jacobian at q (default: standing)."""
        jac = self.loop_jacobian(self.q_stand if q is None else q)
        # tolerance 1e-6: SDF rounding leaves a 1e-8 singular value in one planar plantar loop
        return int(self.model.nv - np.linalg.matrix_rank(jac, tol=1e-6))

    def close_loops(self, q: np.ndarray, fixed_joints: list[str] | None = None) -> tuple[np.ndarray, float]:
        """Project q (nq,) onto the loop manifold by moving passive joints only.

        Args:
            q: configuration guess.
            fixed_joints: joints held at their value (default: base, actuated joints, springs).

        Returns:
            The closed configuration and the remaining residual norm (m).
        """
        fixed = set(self.actuated_joints + self.spring_joints if fixed_joints is None else fixed_joints)
        free = [self.joint_v_index(j) for j in self.passive_joints if j not in fixed]
        return kinematics.solve_least_squares(self.model, q, self.loop_residual, free, self.loop_jacobian)

    def stand_on_floor(self, q: np.ndarray) -> np.ndarray:
        """q (nq,) with loops closed and every contact point on the floor (z = 0).

        Moves the base height, the passive joints other than springs, and the joints the
        standing pose is solved with (e.g. knees and ankles); keeps springs and the rest.
        """
        free = [j for j in self.passive_joints if j not in self.spring_joints] + self.stand_free_joints
        q_out, res = kinematics.solve_standing(self.model, self.description, free, q, self.loop_residual,
                                               self.loop_jacobian)
        if res > 1e-6:
            raise RuntimeError(f"{self.name}: could not put the feet on the floor (residual {res:.2e} m)")
        return q_out

    def random_configuration(self, rng: np.random.Generator, spread: float = 0.3) -> np.ndarray:
        """A loop-consistent random configuration near standing (nq,).

        Base pose, actuated joints and springs are drawn around the standing pose (within
        joint limits); the passive joints are then solved so every loop closes.
        """
        m = self.model
        for _ in range(20):
            q = self.q_stand.copy()
            q[:3] += rng.uniform(-0.5, 0.5, 3)
            quat = pin.Quaternion(pin.exp3(rng.uniform(-0.5, 0.5, 3)))
            q[3:7] = quat.coeffs()
            for j in self.actuated_joints + self.spring_joints:
                i = self.joint_q_index(j)
                width = spread if j in self.actuated_joints else 0.05
                q[i] = np.clip(q[i] + rng.uniform(-width, width), m.lowerPositionLimit[i] + 1e-3,
                               m.upperPositionLimit[i] - 1e-3)
            q_closed, res = self.close_loops(q)
            if res < 1e-7:  # the SDF right plantar loop is planar to ~2e-8 m only
                return q_closed
        raise RuntimeError(f"could not close the loops of {self.name!r} at a random configuration")

    def com(self, q: np.ndarray) -> np.ndarray:
        """Centre of mass (3,) at q."""
        return pin.centerOfMass(self.model, self.data, q).copy()

    def frame_position(self, q: np.ndarray, frame: str) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return kinematics.frame_position(self.model, self.data, frame)

    def spring_torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(nv,) generalised spring and damper torques ``-K (q - q_ref) - D v`` on the spring joints.

        Pinocchio parses stiffness but applies no springs: add this to the dynamics yourself.
        """
        tau = np.zeros(self.model.nv)
        for j in self.description.springs:
            iq, iv = self.joint_q_index(j.name), self.joint_v_index(j.name)
            tau[iv] = -j.stiffness * (q[iq] - j.spring_ref) - j.damping * v[iv]
        return tau

    def summary(self) -> str:
        """A few lines describing the model."""
        return "\n".join([
            f"robot {self.name}: mass {self.total_mass:.3f} kg, nq {self.model.nq}, nv {self.model.nv}, "
            f"{self.nu} motors, {len(self.spring_joints)} springs, {len(self.loops)} loop closures",
            f"  actuated: {', '.join(self.actuated_joints)}",
            f"  springs: {', '.join(self.spring_joints) or '-'}",
            f"  contacts: {', '.join(c.name for c in self.contacts)}",
            f"  mobility at standing: {self.mobility() if self.loops else self.model.nv}",
            f"  files: {self.mjcf_path}, {self.urdf_path}",
        ])


def add_frames(model: pin.Model, desc: RobotDescription) -> None:
    """Add OP frames for loop-closure points (``<loop>-a``/``-b``) and contact points (in place)."""

    def add(name: str, body: str, point: np.ndarray) -> None:
        parent = model.frames[model.getFrameId(body)]
        placement = parent.placement * pin.SE3(np.eye(3), np.asarray(point, float))
        model.addFrame(pin.Frame(name, parent.parentJoint, placement, pin.FrameType.OP_FRAME))

    for lc in desc.loops:
        add(f"{lc.name}-a", lc.body1, lc.point1)
        add(f"{lc.name}-b", lc.body2, lc.point2)
    for c in desc.contacts:
        add(c.name, c.body, c.point)
    feet: dict[str, list[ContactPoint]] = {}
    for c in desc.contacts:
        feet.setdefault(c.foot, []).append(c)
    for foot, points in feet.items():  # sole centre: mean of the foot's contact points
        add(f"{foot}-sole", points[0].body, np.mean([p.point for p in points], axis=0))


def loop_constraint_models(model: pin.Model, desc: RobotDescription) -> list:
    """Pinocchio ``PointAnchorConstraintModel`` per loop, built from the loop frames."""
    out = []
    for lc in desc.loops:
        fa = model.frames[model.getFrameId(f"{lc.name}-a")]
        fb = model.frames[model.getFrameId(f"{lc.name}-b")]
        c = pin.PointAnchorConstraintModel(model, fa.parentJoint, fa.placement, fb.parentJoint, fb.placement)
        c.name = lc.name
        out.append(c)
    return out


def pinocchio_from_urdf(urdf_path: str, desc: RobotDescription) -> tuple[pin.Model, list]:
    """Pinocchio model (free-flyer root) and loop constraints built from the generated URDF."""
    model = pin.buildModelFromUrdf(urdf_path, pin.JointModelFreeFlyer())
    add_frames(model, desc)
    return model, loop_constraint_models(model, desc)
