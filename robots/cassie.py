"""Cassie (Agility Robotics) from example-robot-data's ``cassie_v2.sdf`` and meshes.

Fixes applied to the SDF (see ``shared/docs/cassie.md``):

* the achilles rod's revolute joint at the heel spring becomes a universal joint (v2
  over-constrains the loop: mobility 18 instead of 20);
* the knee leaf springs (0.186 kg each, present in ``cassie.sdf`` but not in v2) are added
  as bodies fixed to the knees: total mass 33.31 kg, the published 33.3 kg;
* motors (gear, torque limit, armature; Agility/MuJoCo Menagerie values), line feet made of
  a toe and a heel contact point at the two ends of the SDF foot cylinder, and a standing
  keyframe with loops closed and both feet flat.
"""

from __future__ import annotations

import os

import numpy as np

from . import spatial
from .description import Actuator, Body, ContactPoint, Joint, RobotDescription
from .sdf import insert_universal, read_sdf, to_description

SIDES = ("left", "right")

#: (joint suffix, gear, motor torque limit N m, armature kg m^2), Menagerie agility_cassie.
MOTORS = (
    ("roll-op", "hip-roll", 25.0, 4.5, 0.038125),
    ("yaw-op", "hip-yaw", 25.0, 4.5, 0.038125),
    ("pitch-op", "hip-pitch", 16.0, 12.2, 0.09344),
    ("knee-op", "knee", 16.0, 12.2, 0.09344),
    ("foot-op", "foot", 50.0, 0.9, 0.01225),
)
SPRING_JOINTS = ("knee-shin-joint", "tarsus-spring-joint")
KNEE_SPRING_STIFFNESS = 1500.0
HEEL_SPRING_STIFFNESS = 1250.0
#: Foot collision cylinder of the SDF (in the foot link frame): centre, rpy, length, radius.
FOOT_CYLINDER = (np.array([0.01, 0.045, 0.0]), np.array([0.0, 1.57, -0.695]), 0.18, 0.0168)
#: Standing pose (before loop closure refinement): joint suffix -> angle (rad).
STAND_ANGLES = {"pitch-op": 0.562, "knee-op": -0.6, "shin-tarsus-joint": 0.600, "tarsus-crank-joint": -1.665,
                "crank-rod-joint": 1.665, "foot-op": -1.665}
STAND_HEIGHT = 0.951
#: Leg links scaled by the "modified mass/inertia" experiment. The paper does not list them;
#: this set (hip yaw and everything from the knee down, rods included, the knee leaf spring
#: not) takes the total mass from 33.31 kg to 45.20 kg at a factor 2.5, the published figure.
LEG_SCALE_PATTERNS = ("*-hip-yaw", "*-knee", "*-shin", "*-tarsus", "*-heel-spring", "*-achilles-rod",
                      "*-foot-crank", "*-plantar-rod", "*-foot")


def description_dir() -> str:
    """Folder ``cassie_description`` of the installed example-robot-data."""
    from ._erd import erd_robot_dir

    return erd_robot_dir("cassie_description")


def build_description() -> RobotDescription:
    """The Cassie :class:`RobotDescription` (keyframe angles not yet loop-refined)."""
    base = description_dir()
    mesh_dir = os.path.join(base, "meshes")
    sdf = read_sdf(os.path.join(base, "robots", "cassie_v2.sdf"), mesh_dir)
    full = read_sdf(os.path.join(base, "robots", "cassie.sdf"), mesh_dir)
    loops = tuple(f"{s}-{n}" for s in SIDES for n in ("pitch-rod-joint", "plantar-foot-joint"))
    desc = to_description(sdf, "pelvis", loops)
    desc.name = "cassie"
    placements = desc.world_placements()
    for side in SIDES:
        # Universal joint at the heel end of the achilles rod: second hinge perpendicular to
        # the first and to the rod (whose own frame origin lies at the hip end).
        rod = desc.body(f"{side}-achilles-rod")
        t_rod_link = spatial.inverse(placements[rod.name]) @ sdf.links[rod.name].pose
        rod_dir = t_rod_link[:3, 3] / np.linalg.norm(t_rod_link[:3, 3])
        insert_universal(desc, rod.name, np.cross(rod.joint.axis, rod_dir))
        # Knee leaf spring (only in cassie.sdf) as a body fixed to the knee.
        knee = desc.body(f"{side}-knee")
        ks = full.links[f"{side}-knee-spring"]
        t_knee_ks = spatial.inverse(placements[knee.name]) @ ks.pose
        desc.bodies.insert(desc.bodies.index(knee) + 1, Body(
            ks.name, knee.name, t_knee_ks, Joint(f"{side}-knee-spring-fixed", "fixed"), ks.inertial,
            visuals=ks.visuals))
        for suffix, short, gear, limit, armature in MOTORS:
            joint = desc.body_of_joint(f"{side}-{suffix}").joint
            joint.armature = armature
            desc.actuators.append(Actuator(f"{side}-{short}", joint.name, gear, limit))
        desc.body_of_joint(f"{side}-knee-shin-joint").joint.stiffness = KNEE_SPRING_STIFFNESS
        desc.body_of_joint(f"{side}-tarsus-spring-joint").joint.stiffness = HEEL_SPRING_STIFFNESS
        # Line foot: toe and heel at the ends of the SDF foot cylinder, on its sole side.
        foot = desc.body(f"{side}-foot")
        centre, rpy, length, radius = FOOT_CYLINDER
        t_foot_link = spatial.inverse(placements[foot.name]) @ sdf.links[foot.name].pose
        t_cyl = t_foot_link @ spatial.make_transform(spatial.rpy_to_matrix(rpy), centre)
        axis = t_cyl[:3, 2]
        up = np.cross(axis, foot.joint.axis)
        up /= np.linalg.norm(up)
        for name, sign in (("toe", -1.0), ("heel", 1.0)):  # the cylinder axis points backwards
            centre_pt = t_cyl[:3, 3] + sign * length / 2 * axis
            desc.contacts.append(ContactPoint(f"{side}-{name}", foot.name, centre_pt - radius * up, up, radius,
                                              foot=side))
        foot.collisions = []  # the foot touches the ground at its toe and heel points only
        for name, angle in STAND_ANGLES.items():
            desc.keyframe[f"{side}-{name}"] = angle
    desc.base_pose = np.array([0.0, 0.0, STAND_HEIGHT, 0.0, 0.0, 0.0, 1.0])
    desc.validate()
    return desc
