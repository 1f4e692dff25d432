"""Unitree G1 humanoid from example-robot-data's ``g1_29dof_rev_1_0.urdf`` and meshes.

Variant: the 29-DOF G1 (rev 1.0) without the dexterous hands. Of the two URDFs shipped in
``g1_description`` it is the one fit for standing and walking control: 12 leg, 3 waist and
14 arm joints, all motor-driven, with a rubber hand fixed to each wrist (the ``with_hand``
variant adds 14 finger joints that do nothing for balance). nq = 36, nv = 35, nu = 29.

What stepwise adds to the URDF:

* massless sensor links (``imu_in_pelvis``, ``imu_in_torso``, ``d435_link``,
  ``mid360_link``) are merged into their parent body (see :func:`sensor_frames`); the
  0.001 kg ``pelvis_contour_link``/``logo_link`` and the head and rubber hands stay fixed
  bodies, so the total mass is exactly the URDF's;
* one motor per revolute joint, gear 1, torque limit = URDF ``effort`` (5 to 139 N m; the
  ankles and waist roll/pitch keep the URDF's 35 N m, mjlab uses 2 x 25 N m);
* armature (reflected rotor inertia) per joint from Unitree's rotor inertias and gear
  ratios as published in mjlab (``mujocolab/mjlab``,
  ``asset_zoo/robots/unitree_g1/g1_constants.py``): ``J = Jm (N1 N2)^2 + J1 N2^2 + J2``
  of each two-stage planetary drive; the ankles and waist roll/pitch are driven by two
  5020 motors through a linkage, hence twice the 5020 value. The URDF has no damping, so
  joint damping stays 0;
* flat feet: 4 contact points per foot at the corners of the sole, taken from the four
  r = 5 mm collision spheres of each ``*_ankle_roll_link`` in the URDF (sphere bottoms at
  x = -0.05 (heel, y = +-0.025) and x = 0.12 (toe, y = +-0.03), z = -0.035 in the ankle
  roll frame). The ankle-roll mesh agrees: its lowest vertices lie at z = -0.0354 over
  x in [-0.066, 0.142], y in [-0.038, 0.038], so the points sit 1-2 cm inside the sole
  outline. Only these spheres touch the floor; the URDF collision meshes are dropped and
  its primitive shells (the four shoulder cylinders) are kept;
* a standing keyframe with slightly bent knees (hip pitch -0.2, knee 0.4) and relaxed arms
  (mjlab's "knees bent" arm pose); the ankle pitch angles and the base height are solved so
  that all 8 sole points are on the floor.
"""

from __future__ import annotations

import os

import numpy as np

from .description import RobotDescription
from .spec import FootSpec, GaitSpec, RobotSpec, StandSpec
from .urdf_reader import UrdfModel, massless_frames, read_urdf

SIDES = ("left", "right")
URDF_NAME = "g1_29dof_rev_1_0.urdf"


def _two_stage_planetary(rotors: tuple[float, float, float], gears: tuple[float, float]) -> float:
    """Reflected inertia (kg m^2) at the output of a two-stage planetary gearbox."""
    (jm, j1, j2), (n1, n2) = rotors, gears
    return jm * (n1 * n2) ** 2 + j1 * n2**2 + j2


#: Reflected inertia of the G1 drive units (Unitree rotor inertias, kg m^2, and stage ratios).
ARMATURE_5020 = _two_stage_planetary((0.139e-4, 0.017e-4, 0.169e-4), (1 + 46 / 18, 1 + 56 / 16))
ARMATURE_7520_14 = _two_stage_planetary((0.489e-4, 0.098e-4, 0.533e-4), (4.5, 1 + 48 / 22))
ARMATURE_7520_22 = _two_stage_planetary((0.489e-4, 0.109e-4, 0.738e-4), (4.5, 5.0))
ARMATURE_4010 = _two_stage_planetary((0.068e-4, 0.0, 0.0), (5.0, 5.0))

#: Joint-name suffix -> armature (kg m^2).
ARMATURE = {
    "hip_pitch_joint": ARMATURE_7520_14,
    "hip_roll_joint": ARMATURE_7520_22,
    "hip_yaw_joint": ARMATURE_7520_14,
    "knee_joint": ARMATURE_7520_22,
    "ankle_pitch_joint": 2 * ARMATURE_5020,
    "ankle_roll_joint": 2 * ARMATURE_5020,
    "waist_yaw_joint": ARMATURE_7520_14,
    "waist_roll_joint": 2 * ARMATURE_5020,
    "waist_pitch_joint": 2 * ARMATURE_5020,
    "shoulder_pitch_joint": ARMATURE_5020,
    "shoulder_roll_joint": ARMATURE_5020,
    "shoulder_yaw_joint": ARMATURE_5020,
    "elbow_joint": ARMATURE_5020,
    "wrist_roll_joint": ARMATURE_5020,
    "wrist_pitch_joint": ARMATURE_4010,
    "wrist_yaw_joint": ARMATURE_4010,
}

#: Standing pose before the stance solve (rad); the ankle pitch is solved (sole flat).
STAND_ANGLES = {
    "left_hip_pitch_joint": -0.2, "right_hip_pitch_joint": -0.2,
    "left_knee_joint": 0.4, "right_knee_joint": 0.4,
    "left_ankle_pitch_joint": -0.2, "right_ankle_pitch_joint": -0.2,
    "left_shoulder_pitch_joint": 0.2, "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.2, "right_shoulder_roll_joint": -0.2,
    "left_elbow_joint": 0.6, "right_elbow_joint": 0.6,
}
STAND_HEIGHT = 0.76
STAND_FREE_JOINTS = ["left_ankle_pitch_joint", "right_ankle_pitch_joint"]
#: Leg links scaled by ``leg_mass_scale``: everything from the hip pitch link down.
LEG_SCALE_PATTERNS = ("*_hip_*_link", "*_knee_link", "*_ankle_*_link")


#: How the G1 walks (walking.gaits builds its controller from this; README "Your robot" for the
#: fields). Gait numbers as the paper's first author publishes them for the G1: COM height
#: 0.65 m, step width 0.2 m, single support 0.3 s, no double support (the 30 ms load transfer
#: is inside the step). The whole body is in the QP, with an orientation task on the 8.6 kg
#: torso_link above the waist (roll, pitch 0, yaw the heading; gains and weight of the pelvis
#: task) and the URDF's torque limits as bounds. Measured on MuJoCo, seed 1, adaptive-state,
#: the profile below (plateau errors in place / 0.2 / 0.4 / 0.6 m/s, m/s):
#:
#: * 4951a4b (T 0.4 s, z0 0.66 m, step width 0.24 m): fell at 4.2 s;
#: * these numbers, waist and arms left to the posture task: no fall, +0.062 / -0.006 /
#:   -0.014 / -0.015, torso pitch max 7.5 deg; with the torso task: +0.053 / -0.007 / -0.008 /
#:   -0.020, torso pitch max 0.43 deg (this gait);
#: * waist and arms held by a PD outside the QP instead (:data:`HELD_JOINTS`, route (a) of
#:   issue 37): fell at 10.0 s (their PD torques known to the QP) and 13.9 s (their
#:   accelerations prescribed), swing foot dragged at 0.4 m/s;
#: * flat-foot options, each left out once from this gait: see the commit that set them.
GAIT = GaitSpec(T=0.3, z0=0.65, step_width=0.2, swing_height=0.1, profile="0:0:4,0.2:0:6,0.4:0:8,0.6:0:8",
                fall_height=0.45, torso_frame="torso_link", pivot_weight=100.0, transfer_time=0.03, cop_scale=0.45)

#: Waist and arms held by a stiff joint PD outside the QP (route (a) of issue 37, measured and
#: not the default: see :data:`GAIT`): kp (N m/rad), kd (N m s/rad) as published for the G1
#: (waist yaw / roll / pitch 1000 / 600 / 1000, arms 700, kd 15), but the wrists at 200 / 2:
#: with kd 15 their 0.004-0.009 kg m^2 (armature included) give kd dt / I = 1.7-3.8 at the
#: 1 ms control tick, beyond the discrete PD's stability, and they chattered at their limits
#: on 70-99 % of the ticks (kd 2: 0.2-0.5).
HELD_JOINTS = {"waist_yaw_joint": (1000.0, 15.0), "waist_roll_joint": (600.0, 15.0),
               "waist_pitch_joint": (1000.0, 15.0), "*_wrist_*": (200.0, 2.0), "*_shoulder_*": (700.0, 15.0),
               "*_elbow_joint": (700.0, 15.0)}


def description_dir() -> str:
    """Folder ``g1_description`` of the installed example-robot-data."""
    from ._erd import erd_robot_dir

    return erd_robot_dir("g1_description")


def urdf_path() -> str:
    return os.path.join(description_dir(), "urdf", URDF_NAME)


def read_source() -> UrdfModel:
    """The parsed G1 URDF (visual meshes resolved in ``g1_description/meshes``)."""
    return read_urdf(urdf_path(), os.path.join(description_dir(), "meshes"))


def sensor_frames() -> dict[str, tuple[str, np.ndarray]]:
    """Massless URDF frames (IMUs, cameras): name -> (body, placement (4, 4) in that body)."""
    return massless_frames(read_source())


def _foot(urdf: UrdfModel, side: str) -> FootSpec:
    """The four sole corners of a foot, from the URDF collision spheres of its ankle roll link."""
    link = f"{side}_ankle_roll_link"
    spheres = [g for g in urdf.links[link].collisions if g.kind == "sphere"]
    if len(spheres) != 4:
        raise ValueError(f"{link}: expected 4 sole spheres in the URDF, found {len(spheres)}")
    corners = []
    for g in spheres:
        centre, radius = g.placement[:3, 3], float(g.size[0])
        end = "toe" if centre[0] > 0 else "heel"
        lateral = "out" if (centre[1] > 0) == (side == "left") else "in"
        corners.append((f"{side}_{end}_{lateral}", tuple(float(x) for x in centre - [0.0, 0.0, radius]), radius))
    if len({c[0] for c in corners}) != 4 or len({c[2] for c in corners}) != 1:
        raise ValueError(f"{link}: the sole spheres are not four equal spheres at distinct corners")
    corners.sort()
    return FootSpec(side, link, points=[c[1] for c in corners], point_names=[c[0] for c in corners],
                    radius=corners[0][2], drop_collision_spheres=True)


def spec() -> RobotSpec:
    """The G1's :class:`robots.RobotSpec` (all it adds to the URDF; see the module docstring)."""
    urdf = read_source()
    return RobotSpec(
        name="g1", base="pelvis", feet=[_foot(urdf, side) for side in SIDES],
        stand=StandSpec(STAND_HEIGHT, dict(STAND_ANGLES), list(STAND_FREE_JOINTS)),
        armature={f"*{suffix}": value for suffix, value in ARMATURE.items()},
        leg_links=list(LEG_SCALE_PATTERNS), mesh_dirs=[os.path.join(description_dir(), "meshes")])


def build_description() -> RobotDescription:
    """The G1 :class:`RobotDescription` (ankle pitch and height not yet solved)."""
    from .custom import description_from_urdf

    desc = description_from_urdf(urdf_path(), spec())
    for joint in desc.joints:
        if not any(joint.name.endswith(s) for s in ARMATURE):
            raise ValueError(f"G1 joint {joint.name!r}: no armature known")
    return desc


def load(**variant):
    """The G1 :class:`robots.RobotModel`, loaded through the public :func:`robots.from_urdf`."""
    from .custom import from_urdf

    return from_urdf(urdf_path(), spec(), **variant)
