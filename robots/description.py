"""An engine-neutral robot description: a kinematic tree plus loop closures.

Every engine model of stepwise (MJCF for MuJoCo and Pinocchio, URDF for PyBullet) is
emitted from one :class:`RobotDescription`, so a difference between engines is physics,
never a modelling slip.

Frames: each :class:`Body` frame sits on its parent joint (URDF convention). A body's
``placement`` is the pose of its frame in the parent body frame at zero joint angles;
joint axes, inertials, visuals, collisions, loop-closure points and contact points are
expressed in the body frame. Units are SI.
"""

from __future__ import annotations

import copy
import fnmatch
from dataclasses import dataclass, field

import numpy as np

from . import spatial

JOINT_TYPES = ("free", "revolute", "fixed")


@dataclass
class Inertial:
    """Mass properties of a body.

    Attributes:
        mass: kg.
        com: (3,) centre of mass in the body frame, m.
        inertia: (3, 3) rotational inertia about the COM, in body-frame axes, kg m^2.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def merged(self, other: "Inertial", t_self_other: np.ndarray) -> "Inertial":
        """Sum of this inertial and ``other`` (given in a frame at ``t_self_other`` (4, 4))."""
        rot = t_self_other[:3, :3]
        com_o = spatial.transform_point(t_self_other, other.com)
        mass = self.mass + other.mass
        com = (self.mass * self.com + other.mass * com_o) / mass

        def shifted(inertia: np.ndarray, m: float, c: np.ndarray) -> np.ndarray:
            d = c - com
            return inertia + m * (d @ d * np.eye(3) - np.outer(d, d))

        inertia = shifted(self.inertia, self.mass, self.com) + shifted(
            rot @ other.inertia @ rot.T, other.mass, com_o
        )
        return Inertial(mass, com, inertia)


@dataclass
class Geometry:
    """A visual or collision shape attached to a body.

    Attributes:
        kind: ``"mesh"``, ``"sphere"``, ``"box"`` or ``"cylinder"``.
        placement: (4, 4) pose of the shape in the body frame.
        mesh: absolute path of the mesh file (``kind == "mesh"``).
        size: sphere ``[r]``, box ``[sx, sy, sz]`` (full lengths), cylinder ``[r, length]``.
        rgba: (4,) colour.
    """

    kind: str
    placement: np.ndarray
    mesh: str | None = None
    size: np.ndarray | None = None
    rgba: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.6, 0.6, 1.0]))


@dataclass
class Joint:
    """The joint that connects a body to its parent.

    Attributes:
        name: unique joint name.
        kind: ``"free"`` (floating base), ``"revolute"`` or ``"fixed"``.
        axis: (3,) unit axis in the body frame (revolute).
        lower, upper: position limits in rad (``None``: unlimited).
        damping: viscous damping, N m s/rad.
        armature: reflected rotor inertia, kg m^2.
        stiffness: spring stiffness, N m/rad (0: no spring); rest angle ``spring_ref``.
        frictionloss: Coulomb (dry) friction torque, N m (0: none).
    """

    name: str
    kind: str = "revolute"
    axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    lower: float | None = None
    upper: float | None = None
    damping: float = 0.0
    armature: float = 0.0
    stiffness: float = 0.0
    spring_ref: float = 0.0
    frictionloss: float = 0.0


@dataclass
class Body:
    """A rigid body of the tree (see the module docstring for its frame)."""

    name: str
    parent: str | None
    placement: np.ndarray
    joint: Joint
    inertial: Inertial
    visuals: list[Geometry] = field(default_factory=list)
    collisions: list[Geometry] = field(default_factory=list)


@dataclass
class LoopClosure:
    """A point-to-point (ball) constraint closing a kinematic loop.

    ``point1`` (3,) in ``body1``'s frame coincides with ``point2`` (3,) in ``body2``'s frame.
    """

    name: str
    body1: str
    point1: np.ndarray
    body2: str
    point2: np.ndarray


@dataclass
class Actuator:
    """A motor driving one joint. Torques at the joint are ``gear * motor torque``.

    Attributes:
        joint: driven joint name.
        gear: gear ratio.
        motor_limit: motor torque limit, N m (before the gear).
    """

    name: str
    joint: str
    gear: float
    motor_limit: float

    @property
    def joint_limit(self) -> float:
        """Torque limit at the joint, N m."""
        return self.gear * self.motor_limit


@dataclass
class ContactPoint:
    """A foot contact point: ``point`` (3,) in ``body``'s frame, on the sole.

    ``radius`` is the collision sphere radius used by the simulators; the sphere centre is
    ``point + radius * up`` where ``up`` (3,) is the sole normal in the body frame.
    """

    name: str
    body: str
    point: np.ndarray
    up: np.ndarray
    radius: float
    foot: str


@dataclass
class RobotDescription:
    """A complete robot: tree, loops, motors, contacts and a standing keyframe.

    Attributes:
        name: robot name.
        bodies: bodies in depth-first order, the root (floating base) first.
        loops: loop closures.
        actuators: motors, in the order of the torque vector.
        contacts: foot contact points.
        keyframe: joint name -> angle of the standing pose; ``base_pose`` (7,) is
            ``[x, y, z, qx, qy, qz, qw]`` of the root body.
        base_frame: name of the body whose pose is the robot's base (pelvis/torso).
        friction: sliding friction coefficient with the floor.
    """

    name: str
    bodies: list[Body]
    loops: list[LoopClosure] = field(default_factory=list)
    actuators: list[Actuator] = field(default_factory=list)
    contacts: list[ContactPoint] = field(default_factory=list)
    keyframe: dict[str, float] = field(default_factory=dict)
    base_pose: np.ndarray = field(default_factory=lambda: np.array([0, 0, 1.0, 0, 0, 0, 1.0]))
    base_frame: str = ""
    friction: float = 1.0

    # ------------------------------------------------------------------ queries
    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(f"no body named {name!r} in robot {self.name!r}")

    def body_of_joint(self, joint: str) -> Body:
        for b in self.bodies:
            if b.joint.name == joint:
                return b
        raise KeyError(f"no joint named {joint!r} in robot {self.name!r}")

    def children(self, name: str) -> list[Body]:
        return [b for b in self.bodies if b.parent == name]

    @property
    def root(self) -> Body:
        return self.bodies[0]

    @property
    def total_mass(self) -> float:
        return float(sum(b.inertial.mass for b in self.bodies))

    @property
    def joints(self) -> list[Joint]:
        """Moving (revolute) joints in tree order: the order of q after the floating base."""
        return [b.joint for b in self.bodies if b.joint.kind == "revolute"]

    @property
    def springs(self) -> list[Joint]:
        return [j for j in self.joints if j.stiffness > 0]

    def world_placements(self) -> dict[str, np.ndarray]:
        """Pose (4, 4) of every body frame in the root frame at zero joint angles."""
        out: dict[str, np.ndarray] = {}
        for b in self.bodies:
            out[b.name] = b.placement.copy() if b.parent is None else out[b.parent] @ b.placement
        return out

    def validate(self) -> None:
        """Check names, tree order and references; raise ValueError naming the problem."""
        seen: set[str] = set()
        jnames: set[str] = set()
        for i, b in enumerate(self.bodies):
            if b.name in seen:
                raise ValueError(f"duplicate body name {b.name!r}")
            if (b.parent is None) != (i == 0):
                raise ValueError(f"body {b.name!r}: only the first body may have no parent")
            if b.parent is not None and b.parent not in seen:
                raise ValueError(f"body {b.name!r} comes before its parent {b.parent!r}")
            if b.joint.kind not in JOINT_TYPES:
                raise ValueError(f"joint {b.joint.name!r}: unknown kind {b.joint.kind!r}")
            if b.joint.name in jnames:
                raise ValueError(f"duplicate joint name {b.joint.name!r}")
            if b.inertial.mass <= 0:
                raise ValueError(f"body {b.name!r}: mass must be positive, got {b.inertial.mass}")
            seen.add(b.name)
            jnames.add(b.joint.name)
        for lc in self.loops:
            for n in (lc.body1, lc.body2):
                if n not in seen:
                    raise ValueError(f"loop {lc.name!r} names unknown body {n!r}")
        for a in self.actuators:
            if a.joint not in jnames:
                raise ValueError(f"actuator {a.name!r} drives unknown joint {a.joint!r}")
        for c in self.contacts:
            if c.body not in seen:
                raise ValueError(f"contact {c.name!r} on unknown body {c.body!r}")

    # ------------------------------------------------------------------ variants
    def with_payload(self, mass: float, offset: np.ndarray | None = None, body: str | None = None,
                     size: float = 0.2) -> "RobotDescription":
        """Copy with a rigid box payload of ``mass`` kg fixed to ``body`` (default: base).

        Args:
            mass: payload mass, kg (> 0).
            offset: (3,) payload centre in the body frame, m (default: on top, 0.15 m up).
            body: carrier body name.
            size: edge length of the (uniform, cubic) box, m.
        """
        if mass <= 0:
            raise ValueError(f"payload mass must be positive, got {mass}")
        out = copy.deepcopy(self)
        carrier = out.body(body or out.base_frame)
        offset = np.array([0.0, 0.0, 0.15]) if offset is None else np.asarray(offset, float)
        if offset.shape != (3,):
            raise ValueError(f"payload offset must have shape (3,), got {offset.shape}")
        box = Inertial(mass, offset.copy(), np.eye(3) * mass * size**2 / 6.0)
        carrier.inertial = carrier.inertial.merged(box, np.eye(4))
        carrier.visuals.append(Geometry("box", spatial.make_transform(pos=offset), size=np.full(3, size),
                                        rgba=np.array([0.8, 0.5, 0.2, 1.0])))
        out.name = f"{self.name}+payload{mass:g}"
        return out

    def with_scaled_masses(self, factor: float, patterns: tuple[str, ...]) -> "RobotDescription":
        """Copy with the mass and inertia of every body matching a glob in ``patterns`` scaled.

        Args:
            factor: scale (> 0) applied to mass and rotational inertia (COM unchanged).
            patterns: ``fnmatch`` globs over body names.
        """
        if factor <= 0:
            raise ValueError(f"mass scale factor must be positive, got {factor}")
        out = copy.deepcopy(self)
        hit = [b for b in out.bodies if any(fnmatch.fnmatch(b.name, p) for p in patterns)]
        if not hit:
            raise ValueError(f"no body matches {patterns!r}")
        for b in hit:
            b.inertial = Inertial(b.inertial.mass * factor, b.inertial.com, b.inertial.inertia * factor)
        out.name = f"{self.name}+legs{factor:g}"
        return out
